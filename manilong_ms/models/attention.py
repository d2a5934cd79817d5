"""Attention between and within clouds of a flat batch, by padding each cloud to a dense row with a key mask."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class Dense:
    """Clouds of a flat batch padded into rows: ``x[b, i]`` is point ``index[b, i]`` where ``mask[b, i]``.

    ``pack_split`` packs the first ``n`` clouds and the rest separately, each with its own width."""

    x: torch.Tensor  # (B, L, C)
    coord: torch.Tensor  # (B, L, 3)
    mask: torch.Tensor  # (B, L) bool
    index: torch.Tensor  # (B, L) int64 flat point index (0 in padding)

    @staticmethod
    def pack(x: torch.Tensor, coord: torch.Tensor, batch: torch.Tensor, num_clouds: int) -> Dense:
        order = torch.argsort(batch, stable=True)
        counts = torch.bincount(batch, minlength=num_clouds)
        width = max(int(counts.max()), 1)
        start = torch.cumsum(counts, 0) - counts
        sorted_batch = batch.index_select(0, order)
        slot = sorted_batch * width + torch.arange(len(batch), device=batch.device) - start[sorted_batch]
        index = torch.zeros(num_clouds * width, dtype=torch.long, device=batch.device)
        mask = torch.zeros(num_clouds * width, dtype=torch.bool, device=batch.device)
        index[slot], mask[slot] = order, True
        index, mask = index.view(num_clouds, width), mask.view(num_clouds, width)
        flat = index.reshape(-1)
        xd = x.index_select(0, flat).view(num_clouds, width, -1) * mask[..., None]
        return Dense(xd, coord.index_select(0, flat).view(num_clouds, width, 3), mask, index)

    @staticmethod
    def pack_split(
        x: torch.Tensor, coord: torch.Tensor, batch: torch.Tensor, n: int, num_clouds: int
    ) -> tuple[Dense, Dense]:
        """Clouds [0, n) and [n, num_clouds) as two row sets; the points must be sorted by cloud (as the
        backbone's voxels are), and each set's ``index`` counts from its own first point."""
        split = int((batch < n).sum())
        first = Dense.pack(x[:split], coord[:split], batch[:split], n)
        return first, Dense.pack(x[split:], coord[split:], batch[split:] - n, num_clouds - n)

    def unpack(self, x: torch.Tensor) -> torch.Tensor:
        """Rows (B, L, C) back to the flat batch (N, C), in the original point order."""
        where = torch.nonzero(self.mask.reshape(-1)).squeeze(1)
        flat = x.reshape(-1, x.shape[-1]).index_select(0, where)
        index = self.index.reshape(-1).index_select(0, where)
        return flat.new_empty(flat.shape).index_copy(0, index, flat)

    def with_x(self, x: torch.Tensor) -> Dense:
        return Dense(x, self.coord, self.mask, self.index)

    def columns(self) -> torch.Tensor:
        """(N,) column of every flat point in its row (inverse of ``index``)."""
        cols = torch.arange(self.mask.shape[1], device=self.mask.device).expand_as(self.mask)
        out = torch.empty(int(self.mask.sum()), dtype=torch.long, device=self.mask.device)
        out[self.index[self.mask]] = cols[self.mask]
        return out


class PositionEmbedding(nn.Module):
    """MLP of xyz added to the features before queries and keys are formed."""

    def __init__(self, channels: int):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(3, channels), nn.GELU(), nn.Linear(channels, channels))

    def forward(self, coord: torch.Tensor) -> torch.Tensor:
        return self.mlp(coord)


class AttentionLayer(nn.Module):
    """Pre-norm multi-head attention (queries from ``q``, keys/values from ``kv``) + MLP, both residual.

    ``bias`` (B, Lq or 1, Lkv) is added to the attention logits (e.g. log of a key gate)."""

    def __init__(self, channels: int, heads: int, mlp_ratio: float = 2.0):
        super().__init__()
        self.heads = heads
        self.norm_q, self.norm_kv, self.norm_mlp = (nn.LayerNorm(channels) for _ in range(3))
        self.q, self.k, self.v = (nn.Linear(channels, channels) for _ in range(3))
        self.proj = nn.Linear(channels, channels)
        self.mlp = nn.Sequential(
            nn.Linear(channels, int(channels * mlp_ratio)), nn.GELU(), nn.Linear(int(channels * mlp_ratio), channels)
        )

    def forward(
        self,
        q: Dense,
        kv: Dense,
        pos_q: torch.Tensor,
        pos_kv: torch.Tensor,
        bias: torch.Tensor | None = None,
    ) -> torch.Tensor:
        b, lq, c = q.x.shape
        h = self.heads
        xq, xkv = self.norm_q(q.x), self.norm_kv(kv.x)
        query = self.q(xq + pos_q).view(b, lq, h, c // h).transpose(1, 2)
        key = self.k(xkv + pos_kv).view(b, -1, h, c // h).transpose(1, 2)
        value = self.v(xkv).view(b, -1, h, c // h).transpose(1, 2)
        mask = torch.zeros(kv.mask.shape, dtype=q.x.dtype, device=q.x.device).masked_fill(~kv.mask, float("-inf"))
        logits_bias = mask[:, None, None, :] if bias is None else (mask[:, None, :] + bias)[:, None]
        out = F.scaled_dot_product_attention(query, key, value, attn_mask=logits_bias)
        x = q.x + self.proj(out.transpose(1, 2).reshape(b, lq, c))
        x = x + self.mlp(self.norm_mlp(x))
        return x * q.mask[..., None]


class CrossSelfCross(nn.Module):
    """One reasoning stage between two clouds: cross (a <-> b), self (a, b), cross (a <-> b).

    ``final_b=False`` drops b's last update, for a last stage whose b output nothing reads."""

    def __init__(self, channels: int, heads: int, mlp_ratio: float = 2.0, final_b: bool = True):
        super().__init__()
        self.layers = nn.ModuleList(AttentionLayer(channels, heads, mlp_ratio) for _ in range(6 if final_b else 5))

    def forward(self, a: Dense, b: Dense, pos_a: torch.Tensor, pos_b: torch.Tensor) -> tuple[Dense, Dense]:
        cross_ab, cross_ba, self_a, self_b, cross2_ab, *cross2_ba = self.layers
        a, b = a.with_x(cross_ab(a, b, pos_a, pos_b)), b.with_x(cross_ba(b, a, pos_b, pos_a))
        a, b = a.with_x(self_a(a, a, pos_a, pos_a)), b.with_x(self_b(b, b, pos_b, pos_b))
        a_next = a.with_x(cross2_ab(a, b, pos_a, pos_b))
        return a_next, (b.with_x(cross2_ba[0](b, a, pos_b, pos_a)) if cross2_ba else b)
