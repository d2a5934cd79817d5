"""Batched point-set helpers on torch tensors: voxel downsampling and farthest-point sampling."""

from __future__ import annotations

import fpsample
import numpy as np
import torch


def voxel_downsample_mask(xyz: torch.Tensor, valid: torch.Tensor, voxel_size: float) -> torch.Tensor:
    """Keeps the first valid point of every occupied voxel. xyz (B, M, 3), valid (B, M) -> mask (B, M)."""
    B, M, _ = xyz.shape
    cell = torch.floor(xyz / voxel_size).long()
    cell = cell - cell.amin(dim=(0, 1), keepdim=True)
    span = int(cell.max().item()) + 1
    key = ((torch.arange(B, device=xyz.device)[:, None] * span + cell[..., 0]) * span + cell[..., 1]) * span + cell[
        ..., 2
    ]
    key = torch.where(valid, key, torch.full_like(key, -1))
    uniq, inverse = torch.unique(key.flatten(), return_inverse=True)
    first = torch.full((uniq.numel(),), B * M, dtype=torch.long, device=xyz.device)
    first.scatter_reduce_(0, inverse, torch.arange(B * M, device=xyz.device), reduce="amin")
    keep = torch.zeros(B * M, dtype=torch.bool, device=xyz.device)
    keep[first] = True
    return keep.view(B, M) & valid


def compact(valid: torch.Tensor, *tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Moves the valid entries of each (B, M, ...) tensor to the front and trims to the largest count."""
    order = torch.argsort((~valid).to(torch.uint8), dim=1, stable=True)
    width = max(int(valid.sum(1).max().item()), 1)
    order = order[:, :width]
    out = [torch.gather(valid, 1, order)]
    for t in tensors:
        idx = order.view(*order.shape, *([1] * (t.dim() - 2))).expand(-1, -1, *t.shape[2:])
        out.append(torch.gather(t, 1, idx))
    return tuple(out)


def farthest_point_sample(xyz: torch.Tensor, valid: torch.Tensor, n: int) -> torch.Tensor:
    """Indices (B, n) of farthest-point samples among the valid points, starting from the first valid one.

    An env with fewer than ``n`` valid points gets all of them, repeated cyclically, so every row has ``n``.
    On CPU this runs fpsample's compiled FPS per env; on GPU a batched torch loop (same algorithm).
    """
    counts = valid.sum(1)
    if not bool((counts > 0).all()):
        raise ValueError("farthest_point_sample: an env has no valid point to sample")
    if xyz.is_cuda:
        return _fps_torch(xyz, valid, n)
    rows = []
    for b in range(xyz.shape[0]):
        where = torch.nonzero(valid[b]).squeeze(1)
        m = min(n, len(where))
        pick = torch.from_numpy(fpsample.fps_sampling(xyz[b, where].double().numpy(), m, start_idx=0).astype(np.int64))
        rows.append(where[pick[torch.arange(n) % m]])
    return torch.stack(rows)


def _fps_torch(xyz: torch.Tensor, valid: torch.Tensor, n: int) -> torch.Tensor:
    B, M, _ = xyz.shape
    # invalid points keep distance -1 (min with a distance >= 0 never raises it), so argmax never picks them
    dist = torch.where(
        valid, torch.full((B, M), float("inf"), device=xyz.device), torch.full((B, M), -1.0, device=xyz.device)
    )
    idx = torch.empty(B, n, dtype=torch.long, device=xyz.device)
    cur = valid.to(torch.uint8).argmax(1)
    rows = torch.arange(B, device=xyz.device)
    counts = valid.sum(1)
    for i in range(n):
        idx[:, i] = cur
        torch.minimum(dist, ((xyz - xyz[rows, cur][:, None]) ** 2).sum(-1), out=dist)
        cur = dist.argmax(1)
    # rows with fewer valid points than n: all of them in FPS order, repeated cyclically
    short = counts < n
    if bool(short.any()):
        k = torch.arange(n, device=xyz.device)[None] % counts[:, None]
        idx = torch.where(short[:, None], torch.gather(idx, 1, k), idx)
    return idx
