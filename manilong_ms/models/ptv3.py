"""A compact Point Transformer V3 in plain PyTorch (no spconv, torch-scatter, flash-attn or custom CUDA).

Clouds travel as flat batches: ``coord`` (N, 3), ``feat`` (N, C), ``batch`` (N,) cloud index, so clouds can
have any size. The backbone grid-samples to one point per voxel (so outputs do not depend on input order),
serializes the voxels along z-order and Hilbert curves, and stacks blocks of
sparse positional conv (xCPE, by voxel hashing) -> serialized patch attention (``scaled_dot_product_attention``)
-> MLP, with pooling/unpooling on the serialization codes (a parent voxel is ``code >> 3``).
On CPU, gathers use ``index_select``: backward through advanced indexing is several times slower.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from manilong_ms.models.features import FEATURE_DIM
from manilong_ms.models.serialization import ORDERS, decode, encode


@dataclass(frozen=True)
class BackboneConfig:
    in_channels: int = FEATURE_DIM
    grid_size: float = 0.01
    """voxel edge (m) of the input grid sampling"""
    channels: tuple[int, ...] = (16, 32, 64)
    depths: tuple[int, ...] = (1, 1, 1)
    heads: tuple[int, ...] = (1, 2, 4)
    dec_channels: tuple[int, ...] = (16, 32)
    dec_depths: tuple[int, ...] = (1, 1)
    patch_size: int = 64
    orders: tuple[str, ...] = ORDERS
    mlp_ratio: float = 2.0


BACKBONES = {
    "tiny": BackboneConfig(),
    "paper": BackboneConfig(
        channels=(32, 64, 128, 256),
        depths=(2, 2, 2, 2),
        heads=(2, 4, 8, 16),
        dec_channels=(64, 64, 128),
        dec_depths=(1, 1, 1),
        patch_size=128,
        mlp_ratio=4.0,
    ),
}


@dataclass
class PointBatch:
    """Variable-size clouds as one flat batch."""

    coord: torch.Tensor  # (N, 3) float
    feat: torch.Tensor  # (N, C) float
    batch: torch.Tensor  # (N,) int64, cloud index in [0, num_clouds)
    num_clouds: int

    def __post_init__(self) -> None:
        n = self.coord.shape[0]
        if self.coord.dim() != 2 or self.coord.shape[1] != 3 or self.feat.shape[0] != n or self.batch.shape != (n,):
            raise ValueError(
                f"PointBatch: coord (N, 3), feat (N, C) and batch (N,) must agree, got "
                f"{tuple(self.coord.shape)}, {tuple(self.feat.shape)}, {tuple(self.batch.shape)}"
            )
        if n == 0:
            raise ValueError("PointBatch: no points")

    @staticmethod
    def from_list(clouds: list[tuple[torch.Tensor, torch.Tensor]]) -> PointBatch:
        """One flat batch from a list of (coord (n, 3), feat (n, C)) clouds."""
        batch = torch.cat([c.new_full((len(c),), i, dtype=torch.long) for i, (c, _) in enumerate(clouds)])
        return PointBatch(torch.cat([c for c, _ in clouds]), torch.cat([f for _, f in clouds]), batch, len(clouds))

    def cat(self, other: PointBatch) -> PointBatch:
        """This batch's clouds followed by ``other``'s (its cloud indices shifted by ``num_clouds``)."""
        return PointBatch(
            torch.cat([self.coord, other.coord]),
            torch.cat([self.feat, other.feat]),
            torch.cat([self.batch, other.batch + self.num_clouds]),
            self.num_clouds + other.num_clouds,
        )


@dataclass
class PatchLayout:
    """Points sorted along one curve and cut into patches per cloud; the last patch borrows points, masked out."""

    gather: torch.Tensor  # (S,) point index of each patch slot
    scatter: torch.Tensor  # (N,) slot of each point
    key_mask: torch.Tensor  # (S // P, P) bool: slot holds its own point (not a borrowed one)


def patch_layout(code: torch.Tensor, batch: torch.Tensor, num_clouds: int, patch: int) -> PatchLayout:
    order = torch.argsort(code)  # codes carry the cloud index in their high bits: clouds stay contiguous
    counts = torch.bincount(batch, minlength=num_clouds)
    padded = (counts + patch - 1) // patch * patch
    start, pstart = torch.cumsum(counts, 0) - counts, torch.cumsum(padded, 0) - padded
    slot_cloud = torch.repeat_interleave(torch.arange(num_clouds, device=code.device), padded)
    local = torch.arange(len(slot_cloud), device=code.device) - pstart[slot_cloud]
    own = local < counts[slot_cloud]
    gather = order[start[slot_cloud] + torch.where(own, local, local % counts[slot_cloud].clamp(min=1))]
    sorted_cloud = batch[order]
    scatter = torch.empty_like(order)
    scatter[order] = pstart[sorted_cloud] + torch.arange(len(order), device=code.device) - start[sorted_cloud]
    return PatchLayout(gather, scatter, own.view(-1, patch))


def kernel_offsets(kernel: int) -> torch.Tensor:
    """(kernel**3, 3) voxel offsets, x slowest, matching ``conv3d`` weight order [.., dx, dy, dz]."""
    r = kernel // 2
    return torch.tensor(list(itertools.product(range(-r, r + 1), repeat=3)), dtype=torch.long)


def voxel_neighbours(grid: torch.Tensor, batch: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """(N, K) index of the occupied voxel at grid + offset in the same cloud, N where there is none (hashing)."""
    r = int(offsets.abs().max())
    side = int(grid.max()) + 2 * r + 1
    g = grid + r
    key = ((batch * side + g[:, 0]) * side + g[:, 1]) * side + g[:, 2]
    sorted_key, order = torch.sort(key)
    offsets = offsets.to(grid.device)
    query = key[:, None] + ((offsets[:, 0] * side + offsets[:, 1]) * side + offsets[:, 2])[None]
    pos = torch.searchsorted(sorted_key, query).clamp(max=len(key) - 1)
    found = sorted_key[pos] == query
    return torch.where(found, order[pos], torch.full_like(pos, len(key)))


class SparseConv(nn.Module):
    """Submanifold sparse 3-D convolution over occupied voxels: out[p] = sum_d W_d x[p + d] + b."""

    def __init__(self, in_channels: int, out_channels: int, kernel: int = 3):
        super().__init__()
        self.kernel = kernel
        self.weight = nn.Parameter(torch.randn(kernel**3, in_channels, out_channels) / (kernel**3 * in_channels) ** 0.5)
        self.bias = nn.Parameter(torch.zeros(out_channels))

    def forward(self, x: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
        n, c = x.shape
        padded = torch.cat([x, x.new_zeros(1, c)])
        cols = padded.index_select(0, neighbours.reshape(-1)).view(n, -1)
        return cols @ self.weight.view(-1, self.weight.shape[-1]) + self.bias


@dataclass
class Level:
    """The voxels of one resolution level and the index structures every block at that level reuses."""

    coord: torch.Tensor
    grid: torch.Tensor
    batch: torch.Tensor
    codes: torch.Tensor  # (len(orders), N)
    orders: tuple[str, ...]
    depth: int
    num_clouds: int
    neighbours: dict[int, torch.Tensor] = field(default_factory=dict)
    layouts: dict[tuple[int, int], PatchLayout] = field(default_factory=dict)

    def neighbours_for(self, kernel: int) -> torch.Tensor:
        if kernel not in self.neighbours:
            self.neighbours[kernel] = voxel_neighbours(self.grid, self.batch, kernel_offsets(kernel))
        return self.neighbours[kernel]

    def layout(self, order: int, patch: int) -> PatchLayout:
        if (order, patch) not in self.layouts:
            self.layouts[order, patch] = patch_layout(self.codes[order], self.batch, self.num_clouds, patch)
        return self.layouts[order, patch]


def _segment_mean(values: torch.Tensor, index: torch.Tensor, n: int) -> torch.Tensor:
    count = torch.bincount(index, minlength=n).clamp(min=1).to(values.dtype)
    return values.new_zeros(n, values.shape[1]).index_add_(0, index, values) / count[:, None]


GRID_DEPTH = 10
"""bits per axis of the input voxel grid (1024 voxels a side, 10.24 m at 1 cm). Each cloud's grid starts at its
own minimum and the depth is a constant, so a cloud's voxels, curve order and patches (and so its features) are
the same whatever other clouds share its batch."""


def grid_sample(
    points: PointBatch, grid_size: float, orders: tuple[str, ...], min_depth: int = 1
) -> tuple[Level, torch.Tensor, torch.Tensor]:
    """One voxel per occupied cell: (level, features averaged per voxel, inverse (N_in,) -> voxel).

    ``min_depth`` bits per axis at least, so that every pooling level keeps one bit."""
    index = points.batch[:, None].expand(-1, 3)
    origin = points.coord.new_full((points.num_clouds, 3), torch.inf).scatter_reduce(0, index, points.coord, "amin")
    grid = torch.floor((points.coord - origin[points.batch]) / grid_size).long()
    depth = max(GRID_DEPTH, min_depth)
    if int(grid.max()) >= 1 << depth:
        raise ValueError(
            f"grid_sample: a cloud spans {float(grid.max()) * grid_size:.2f} m, more than the grid's "
            f"{(1 << depth) * grid_size:.2f} m ({1 << depth} voxels of {grid_size} m a side, GRID_DEPTH)"
        )
    voxels, inverse = torch.unique(encode(grid, points.batch, "z", depth), return_inverse=True)
    vgrid, vbatch = decode(voxels, "z", depth)
    coord = _segment_mean(points.coord, inverse, len(voxels))
    feat = _segment_mean(points.feat, inverse, len(voxels))
    codes = torch.stack([encode(vgrid, vbatch, o, depth) for o in orders])
    return Level(coord, vgrid, vbatch, codes, orders, depth, points.num_clouds), feat, inverse


def _mlp(channels: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(channels, hidden), nn.GELU(), nn.Linear(hidden, channels))


class SerializedAttention(nn.Module):
    def __init__(self, channels: int, heads: int, patch: int):
        super().__init__()
        self.heads, self.patch = heads, patch
        self.qkv = nn.Linear(channels, 3 * channels)
        self.proj = nn.Linear(channels, channels)

    def forward(self, x: torch.Tensor, layout: PatchLayout) -> torch.Tensor:
        n, c = x.shape
        patches = layout.key_mask.shape[0]
        qkv = self.qkv(x).index_select(0, layout.gather)
        q, k, v = qkv.view(patches, self.patch, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=layout.key_mask[:, None, None, :])
        return self.proj(out.transpose(1, 2).reshape(-1, c).index_select(0, layout.scatter))


class Block(nn.Module):
    """xCPE (sparse conv -> linear -> LayerNorm) + pre-norm serialized patch attention + MLP, all residual."""

    def __init__(self, channels: int, heads: int, patch: int, mlp_ratio: float, order: int):
        super().__init__()
        self.order, self.patch = order, patch
        self.cpe_conv = SparseConv(channels, channels)
        self.cpe = nn.Sequential(nn.Linear(channels, channels), nn.LayerNorm(channels))
        self.norm1, self.norm2 = nn.LayerNorm(channels), nn.LayerNorm(channels)
        self.attn = SerializedAttention(channels, heads, patch)
        self.mlp = _mlp(channels, int(channels * mlp_ratio))

    def forward(self, x: torch.Tensor, level: Level) -> torch.Tensor:
        x = x + self.cpe(self.cpe_conv(x, level.neighbours_for(3)))
        x = x + self.attn(self.norm1(x), level.layout(self.order % len(level.codes), self.patch))
        return x + self.mlp(self.norm2(x))


class Pool(nn.Module):
    """Stride-2 pooling on the serialization codes: children of one parent voxel are max-pooled."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.proj = nn.Linear(in_channels, out_channels)
        self.post = nn.Sequential(nn.LayerNorm(out_channels), nn.GELU())

    def forward(self, x: torch.Tensor, level: Level) -> tuple[torch.Tensor, Level, torch.Tensor]:
        parents, inverse = torch.unique(level.codes[0] >> 3, return_inverse=True)
        n = len(parents)
        x = self.proj(x)
        pooled = x.new_zeros(n, x.shape[1]).scatter_reduce(
            0, inverse[:, None].expand(-1, x.shape[1]), x, reduce="amax", include_self=False
        )
        codes = level.codes.new_zeros(len(level.codes), n).scatter_(
            1, inverse[None].expand(len(level.codes), -1), level.codes >> 3
        )
        grid, batch = decode(codes[0], level.orders[0], level.depth - 1)
        coord = _segment_mean(level.coord, inverse, n)
        coarse = Level(coord, grid, batch, codes, level.orders, level.depth - 1, level.num_clouds)
        return self.post(pooled), coarse, inverse


class Unpool(nn.Module):
    """Coarse features copied to their children and added to the projected skip features of the finer level."""

    def __init__(self, coarse_channels: int, skip_channels: int, out_channels: int):
        super().__init__()
        self.proj = nn.Sequential(nn.Linear(coarse_channels, out_channels), nn.LayerNorm(out_channels), nn.GELU())
        self.proj_skip = nn.Sequential(nn.Linear(skip_channels, out_channels), nn.LayerNorm(out_channels), nn.GELU())

    def forward(self, coarse: torch.Tensor, skip: torch.Tensor, inverse: torch.Tensor) -> torch.Tensor:
        return self.proj_skip(skip) + self.proj(coarse).index_select(0, inverse)


@dataclass
class Hierarchy:
    """What one backbone pass built: the levels, the maps between them, the encoder features per level."""

    levels: list[Level]
    input_inverse: torch.Tensor  # (N_in,) input point -> level-0 voxel
    inverses: list[torch.Tensor]  # inverses[s]: level-s voxel -> level-(s+1) voxel
    skips: list[torch.Tensor]  # encoder output features per level

    def to_input(self, values: torch.Tensor, level: int) -> torch.Tensor:
        """Per-voxel values at ``level`` copied to every input point inside."""
        index = self.input_inverse
        for inv in self.inverses[:level]:
            index = inv.index_select(0, index)
        return values.index_select(0, index)

    def from_input(self, values: torch.Tensor, level: int) -> torch.Tensor:
        """Per-input-point values (N_in, C) averaged into the voxels of ``level``."""
        out = _segment_mean(values, self.input_inverse, len(self.levels[0].coord))
        for s, inv in enumerate(self.inverses[:level]):
            out = _segment_mean(out, inv, len(self.levels[s + 1].coord))
        return out


class PTv3(nn.Module):
    """Encoder (``encode``: features at the coarsest level) and decoder (``decode``: back to level ``out_level``;
    ``out_level=None`` builds no decoder)."""

    def __init__(self, cfg: BackboneConfig, out_level: int | None = 0):
        super().__init__()
        if not cfg.orders or not set(cfg.orders) <= set(ORDERS):
            raise ValueError(f"BackboneConfig.orders must be a non-empty subset of {ORDERS}, got {cfg.orders}")
        self.cfg = cfg
        c = cfg.channels
        self.embed_conv = SparseConv(cfg.in_channels, c[0], kernel=5)
        self.embed = nn.Sequential(nn.LayerNorm(c[0]), nn.GELU())
        self.pools = nn.ModuleList(Pool(c[s - 1], c[s]) for s in range(1, len(c)))
        self.enc = nn.ModuleList(self._blocks(c[s], cfg.depths[s], cfg.heads[s]) for s in range(len(c)))
        self.out_channels = c[-1]
        self.unpools = nn.ModuleList()
        self.dec = nn.ModuleList()
        if out_level is not None and not 0 <= out_level < len(c):
            raise ValueError(f"PTv3: out_level must be in [0, {len(c) - 1}] or None, got {out_level}")
        self.out_level = len(c) - 1 if out_level is None else out_level
        if out_level is not None:
            for s in reversed(range(out_level, len(c) - 1)):
                coarse = cfg.dec_channels[s + 1] if s + 1 < len(c) - 1 else c[-1]
                self.unpools.append(Unpool(coarse, c[s], cfg.dec_channels[s]))
                self.dec.append(self._blocks(cfg.dec_channels[s], cfg.dec_depths[s], cfg.heads[s]))
            self.out_channels = cfg.dec_channels[out_level] if out_level < len(c) - 1 else c[-1]

    def _blocks(self, channels: int, depth: int, heads: int) -> nn.ModuleList:
        cfg = self.cfg
        return nn.ModuleList(Block(channels, heads, cfg.patch_size, cfg.mlp_ratio, order=i) for i in range(depth))

    @property
    def coarse_channels(self) -> int:
        return self.cfg.channels[-1]

    def encode(self, points: PointBatch) -> tuple[torch.Tensor, Hierarchy]:
        level, x, input_inverse = grid_sample(points, self.cfg.grid_size, self.cfg.orders, len(self.cfg.channels))
        x = self.embed(self.embed_conv(x, level.neighbours_for(5)))
        levels, inverses, skips = [level], [], []
        for s, blocks in enumerate(self.enc):
            if s > 0:
                skips.append(x)
                x, level, inverse = self.pools[s - 1](x, level)
                levels.append(level)
                inverses.append(inverse)
            for block in blocks:
                x = block(x, level)
        skips.append(x)
        return x, Hierarchy(levels, input_inverse, inverses, skips)

    def decode(self, x: torch.Tensor, hierarchy: Hierarchy) -> torch.Tensor:
        """Coarsest-level features (possibly refined by a head) back to the voxels of level ``out_level``."""
        top = len(hierarchy.levels) - 1
        for i, (unpool, blocks) in enumerate(zip(self.unpools, self.dec, strict=True)):
            s = top - 1 - i
            x = unpool(x, hierarchy.skips[s], hierarchy.inverses[s])
            for block in blocks:
                x = block(x, hierarchy.levels[s])
        return x

    def forward(self, points: PointBatch) -> tuple[torch.Tensor, Hierarchy]:
        """Features of the voxels at level ``out_level``, and the hierarchy."""
        x, hierarchy = self.encode(points)
        return self.decode(x, hierarchy), hierarchy
