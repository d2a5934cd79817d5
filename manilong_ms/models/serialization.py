"""Point-cloud serialization for Point Transformer V3: space-filling-curve codes of integer voxel coordinates.

A code is `(batch << 3 * depth) | curve_index(grid)`, so sorting by code groups points by batch element and orders
them along the curve inside each. Both curves are built top-down (the index of a cell at depth d - 1 is the 3-bit
prefix of its children's indices), which is what lets the backbone pool by `code >> 3`.
"""

from __future__ import annotations

import torch

ORDERS = ("z", "z-trans", "hilbert", "hilbert-trans")
MAX_DEPTH = 16


def _check_order_depth(order: str, depth: int) -> None:
    if order not in ORDERS:
        raise ValueError(f"unknown order {order!r}, expected one of {ORDERS}")
    if not 1 <= depth <= MAX_DEPTH:
        raise ValueError(f"depth must be in 1..{MAX_DEPTH}, got {depth}")


def _check_integer(name: str, t: torch.Tensor) -> None:
    if t.dtype.is_floating_point or t.dtype.is_complex or t.dtype == torch.bool:
        raise ValueError(f"{name} must have an integer dtype, got {t.dtype}")


def _interleave(x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, depth: int) -> torch.Tensor:
    """Morton interleave: bit l of (x, y, z) goes to bits (3l + 2, 3l + 1, 3l) of the code."""
    code = torch.zeros_like(x)
    for level in range(depth):
        code |= ((x >> level) & 1) << (3 * level + 2)
        code |= ((y >> level) & 1) << (3 * level + 1)
        code |= ((z >> level) & 1) << (3 * level)
    return code


def _deinterleave(code: torch.Tensor, depth: int) -> list[torch.Tensor]:
    xyz = [torch.zeros_like(code) for _ in range(3)]
    for level in range(depth):
        for axis in range(3):
            xyz[axis] |= ((code >> (3 * level + 2 - axis)) & 1) << level
    return xyz


def _axes_to_transpose(xyz: list[torch.Tensor], depth: int) -> list[torch.Tensor]:
    """Skilling (2004) AxestoTranspose, vectorized over points: the Hilbert index in 'transpose' form."""
    x = list(xyz)
    q = 1 << (depth - 1)
    while q > 1:
        p = q - 1
        for i in range(3):
            invert = (x[i] & q) != 0
            swap = torch.where(invert, 0, (x[0] ^ x[i]) & p)
            x[0] = x[0] ^ torch.where(invert, p, swap)
            if i:
                x[i] = x[i] ^ swap
        q >>= 1
    for i in range(1, 3):
        x[i] = x[i] ^ x[i - 1]
    t = torch.zeros_like(x[2])
    q = 1 << (depth - 1)
    while q > 1:
        t = t ^ torch.where((x[2] & q) != 0, q - 1, 0)
        q >>= 1
    return [xi ^ t for xi in x]


def _transpose_to_axes(x: list[torch.Tensor], depth: int) -> list[torch.Tensor]:
    """Skilling (2004) TransposetoAxes, the inverse of `_axes_to_transpose`."""
    x = list(x)
    t = x[2] >> 1
    for i in range(2, 0, -1):
        x[i] = x[i] ^ x[i - 1]
    x[0] = x[0] ^ t
    q = 2
    while q != 1 << depth:
        p = q - 1
        for i in range(2, -1, -1):
            invert = (x[i] & q) != 0
            swap = torch.where(invert, 0, (x[0] ^ x[i]) & p)
            x[0] = x[0] ^ torch.where(invert, p, swap)
            if i:
                x[i] = x[i] ^ swap
        q <<= 1
    return x


def encode(grid: torch.Tensor, batch: torch.Tensor, order: str, depth: int) -> torch.Tensor:
    """grid (N, 3) int64 non-negative voxel coords < 2**depth, batch (N,) int64 -> codes (N,) int64.

    code = (batch << 3*depth) | curve_index(grid). "trans" orders swap x and y before encoding (as PTv3 does).
    Any integer dtype is accepted and cast to int64; the codes live on grid's device.
    """
    _check_order_depth(order, depth)
    _check_integer("grid", grid)
    _check_integer("batch", batch)
    if grid.dim() != 2 or grid.shape[1] != 3:
        raise ValueError(f"grid must have shape (N, 3), got {tuple(grid.shape)}")
    if batch.shape != grid.shape[:1]:
        raise ValueError(f"batch must have shape ({grid.shape[0]},) to match grid, got {tuple(batch.shape)}")
    grid, batch = grid.long(), batch.long()
    if grid.numel():
        lo, hi = int(grid.min()), int(grid.max())
        if lo < 0 or hi >= 1 << depth:
            raise ValueError(f"grid coords must be in [0, 2**{depth}), got values in [{lo}, {hi}]")
        if int(batch.min()) < 0:
            raise ValueError(f"batch indices must be non-negative, got {int(batch.min())}")
        max_batch = int(batch.max())
        if 3 * depth + max_batch.bit_length() > 63:
            raise ValueError(
                f"codes overflow int64: depth {depth} uses {3 * depth} bits and max batch {max_batch} "
                f"needs {max_batch.bit_length()}, more than 63 in all"
            )
    x, y, z = grid.unbind(1)
    if order.endswith("-trans"):
        x, y = y, x
    if order.startswith("hilbert"):
        x, y, z = _axes_to_transpose([x, y, z], depth)
    return (batch << (3 * depth)) | _interleave(x, y, z, depth)


def decode(code: torch.Tensor, order: str, depth: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact inverse of encode: codes -> (grid (N,3) int64, batch (N,) int64)."""
    _check_order_depth(order, depth)
    _check_integer("code", code)
    if code.dim() != 1:
        raise ValueError(f"code must have shape (N,), got {tuple(code.shape)}")
    code = code.long()
    if code.numel() and int(code.min()) < 0:
        raise ValueError(f"codes must be non-negative, got {int(code.min())}")
    xyz = _deinterleave(code, depth)
    if order.startswith("hilbert"):
        xyz = _transpose_to_axes(xyz, depth)
    x, y, z = xyz
    if order.endswith("-trans"):
        x, y = y, x
    return torch.stack([x, y, z], 1), code >> (3 * depth)
