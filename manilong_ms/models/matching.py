"""Interaction-aware region matching: soft correspondences between a demo's invariant region and the live scene.

The demo region's points (cropped from s_i by the region network) and the full live cloud go through one shared
PTv3 in a single flat batch. At the backbone's output resolution, an initial self-attention step then
cross-self-cross stages exchange information between the two clouds; a dual softmax (Lepard) turns the final
features into a correspondence matrix C = softmax_row(S) * softmax_col(S), S = h_I h_s^T / tau.
With ``reregister`` (IMOP's positioning layers), after every stage but the last the region is registered onto the
live scene through the current C (weighted Procrustes) and its points are moved, so the next stage's positional
embeddings compare aligned coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from manilong_ms.geometry import pose_from_correspondence, transform_points
from manilong_ms.models.attention import AttentionLayer, CrossSelfCross, Dense, PositionEmbedding
from manilong_ms.models.losses import correspondence_loss
from manilong_ms.models.ptv3 import BACKBONES, PointBatch, PTv3

# masked logits: large but finite, so fully padded rows give a uniform softmax (no NaN in forward or backward)
_MASKED = -1e4


@dataclass(frozen=True)
class MatchingConfig:
    backbone: str = "tiny"
    """PTv3 size: tiny | paper"""
    width: int = 64
    """feature width of the attention stages"""
    level: int = 1
    """backbone level the clouds are matched at (0: the input grid; each level doubles the voxel edge)"""
    stages: int = 2
    """cross-self-cross attention stages"""
    heads: int = 4
    """attention heads"""
    temperature: float = 0.1
    """dual-softmax temperature tau"""
    normalize: bool = True
    """L2-normalise the match features before the dual softmax (Lepard; IMOP: False with temperature 1.0)"""
    reregister: bool = False
    """IMOP's in-network re-registration between stages"""


def dual_softmax(
    fa: torch.Tensor, fb: torch.Tensor, mask_a: torch.Tensor, mask_b: torch.Tensor, temperature: float
) -> torch.Tensor:
    """C = softmax over b of S times softmax over a of S, S = fa fb^T / temperature; padding entries are 0.

    fa (B, M, C), fb (B, N, C), masks (B, M) and (B, N) -> (B, M, N)."""
    valid = mask_a[:, :, None] & mask_b[:, None, :]
    scores = (fa @ fb.transpose(1, 2) / temperature).masked_fill(~valid, _MASKED)
    return torch.softmax(scores, 2) * torch.softmax(scores, 1) * valid


@dataclass
class MatchOutput:
    corr: torch.Tensor  # (B, M, N) correspondence matrix between region voxels and live voxels
    region_coord: torch.Tensor  # (B, M, 3) voxel coordinates of the demo region (as given, not re-registered)
    live_coord: torch.Tensor  # (B, N, 3)
    region_mask: torch.Tensor  # (B, M)
    live_mask: torch.Tensor  # (B, N)
    region_column: torch.Tensor  # (N_region_in,) column in corr of every input region point
    live_column: torch.Tensor  # (N_live_in,) row position in corr of every input live point
    region_batch: torch.Tensor  # (N_region_in,)

    def pose(self, demo_pose: torch.Tensor, top_k: int | None = None):
        """The live action pose T_j = Delta T_i (a ``Registration``: transform, ok, reason), Delta from ``corr``."""
        return pose_from_correspondence(self.region_coord, self.live_coord, self.corr, demo_pose, top_k)

    def loss(self, pairs: torch.Tensor) -> torch.Tensor:
        """Focal loss on ``corr`` against ground-truth pairs (K, 2) of flat input indices (region point, live point);
        both points of a pair are in the same cloud index. Pairs are moved to voxels and deduplicated."""
        if pairs.dim() != 2 or pairs.shape[1] != 2:
            raise ValueError(f"MatchOutput.loss: pairs must be (K, 2), got {tuple(pairs.shape)}")
        cloud = self.region_batch.index_select(0, pairs[:, 0])
        voxel = torch.stack(
            [self.region_column.index_select(0, pairs[:, 0]), self.live_column.index_select(0, pairs[:, 1])], 1
        )
        losses = [
            correspondence_loss(self.corr[b], torch.unique(voxel[cloud == b], dim=0)) for b in range(len(self.corr))
        ]
        return torch.stack(losses).mean()


class RegionMatchingNet(nn.Module):
    def __init__(self, cfg: MatchingConfig = MatchingConfig()):
        super().__init__()
        self.cfg = cfg
        self.backbone = PTv3(BACKBONES[cfg.backbone], out_level=cfg.level)
        w = cfg.width
        self.inp = nn.Sequential(nn.Linear(self.backbone.out_channels, w), nn.LayerNorm(w))
        self.pos = PositionEmbedding(w)
        self.initial = nn.ModuleList(AttentionLayer(w, cfg.heads) for _ in range(2))
        self.stages = nn.ModuleList(CrossSelfCross(w, cfg.heads) for _ in range(cfg.stages))
        self.out = nn.Linear(w, w)

    def _correspondence(self, a: Dense, b: Dense) -> torch.Tensor:
        fa, fb = self.out(a.x), self.out(b.x)
        if self.cfg.normalize:
            fa, fb = F.normalize(fa, dim=-1), F.normalize(fb, dim=-1)
        return dual_softmax(fa, fb, a.mask, b.mask, self.cfg.temperature)

    def forward(self, region: PointBatch, live: PointBatch) -> MatchOutput:
        """region: the demo's invariant-region points of each pair, live: the live clouds (same number of clouds)."""
        n = region.num_clouds
        if live.num_clouds != n:
            raise ValueError(f"RegionMatchingNet: {n} region clouds but {live.num_clouds} live clouds")
        x, hierarchy = self.backbone(region.cat(live))
        level = hierarchy.levels[self.cfg.level]
        a, b = Dense.pack_split(self.inp(x), level.coord, level.batch, n, 2 * n)
        pos_a, pos_b = self.pos(a.coord), self.pos(b.coord)
        a, b = a.with_x(self.initial[0](a, a, pos_a, pos_a)), b.with_x(self.initial[1](b, b, pos_b, pos_b))
        coord_a = a.coord
        for i, stage in enumerate(self.stages):
            a, b = stage(a, b, pos_a, pos_b)
            if self.cfg.reregister and i < len(self.stages) - 1:
                eye = torch.eye(4, dtype=coord_a.dtype, device=coord_a.device).expand(n, 4, 4)
                delta = pose_from_correspondence(coord_a, b.coord, self._correspondence(a, b), eye).transform
                coord_a = transform_points(delta, coord_a)
                pos_a = self.pos(coord_a)
        n_region, n_voxels = len(region.coord), len(a.columns())
        voxel = hierarchy.to_input(torch.arange(len(level.coord), device=x.device)[:, None], self.cfg.level)[:, 0]
        return MatchOutput(
            corr=self._correspondence(a, b),
            region_coord=a.coord,
            live_coord=b.coord,
            region_mask=a.mask,
            live_mask=b.mask,
            region_column=a.columns().index_select(0, voxel[:n_region]),
            live_column=b.columns().index_select(0, voxel[n_region:] - n_voxels),
            region_batch=region.batch,
        )
