"""Interaction-aware region prediction: which points of demo state s_i form the invariant region of its action.

Both macro-step states (s_i, s_i+1) go through one shared PTv3 encoder in a single flat batch. At the coarsest
level, reasoning stages of cross-attention between the scenes and self-attention within each refine s_i's
features; every stage has a point-wise logit head (deep supervision). Pre-contact and grasping share one set of
heads; post-contact goes through the **positioning network** first (the points of s_i attend to s_i+1 with keys
gated by a learned held-object score, so the target region is found by where the grasped object ended up) and has
its own heads. The decoder brings s_i's refined features back to full resolution for the final logits.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from manilong_ms.models.attention import AttentionLayer, CrossSelfCross, Dense, PositionEmbedding
from manilong_ms.models.losses import region_loss
from manilong_ms.models.ptv3 import BACKBONES, Hierarchy, PointBatch, PTv3


@dataclass(frozen=True)
class RegionConfig:
    backbone: str = "tiny"
    """PTv3 size: tiny | paper"""
    stages: int = 4
    """cross-self-cross attention stages between the two scenes, each with its own logit head"""
    heads: int = 4
    """attention heads"""
    temperature: float = 0.25
    """logits are divided by it (IMOP: 0.25)"""
    positioning: bool = True
    """post-contact through the positioning network (False: the paper's ablation, one head for all phases)"""


@dataclass
class RegionOutput:
    logits: torch.Tensor  # (N_i,) final logits at the input points of s_i
    stage_logits: list[torch.Tensor]  # per stage, (n_coarse,) at s_i's coarsest voxels
    coarse_batch: torch.Tensor  # (n_coarse,) cloud index of s_i's coarsest voxels
    input_batch: torch.Tensor  # (N_i,)
    hierarchy: Hierarchy
    num_other: int  # input points of s_i+1 (after s_i's in the hierarchy)

    def probabilities(self) -> torch.Tensor:
        """Per input point of s_i, the probability of belonging to the invariant region."""
        return torch.sigmoid(self.logits)

    def loss(self, target: torch.Tensor) -> torch.Tensor:
        """Focal + Dice on every stage (targets averaged into the coarse voxels) and on the final logits."""
        if target.shape != self.logits.shape:
            raise ValueError(f"RegionOutput.loss: target must be {tuple(self.logits.shape)}, got {tuple(target.shape)}")
        target = target.to(self.logits.dtype)
        padded = torch.cat([target, target.new_zeros(self.num_other)])[:, None]
        top = len(self.hierarchy.levels) - 1
        coarse = self.hierarchy.from_input(padded, top)[: len(self.coarse_batch), 0]
        return region_loss(self.stage_logits, coarse, self.coarse_batch) + region_loss(
            [self.logits], target, self.input_batch
        )


class PositioningLayer(nn.Module):
    """Attention from s_i's points to s_i+1's, keys weighted by a learned held-object score of s_i+1's points."""

    def __init__(self, channels: int, heads: int):
        super().__init__()
        self.held = nn.Sequential(nn.Linear(channels, channels), nn.GELU(), nn.Linear(channels, 1))
        self.attn = AttentionLayer(channels, heads)

    def forward(self, cur: Dense, nxt: Dense, pos_cur: torch.Tensor, pos_nxt: torch.Tensor) -> torch.Tensor:
        bias = F.logsigmoid(self.held(nxt.x)).squeeze(-1)[:, None, :]
        return self.attn(cur, nxt, pos_cur, pos_nxt, bias=bias)


def _heads(coarse: int, fine: int, stages: int) -> nn.ModuleList:
    """One linear logit head per stage at the coarse level, then an MLP head at full resolution."""
    fine_head = nn.Sequential(nn.Linear(fine, fine), nn.GELU(), nn.Linear(fine, 1))
    return nn.ModuleList([*(nn.Linear(coarse, 1) for _ in range(stages)), fine_head])


class RegionPredictionNet(nn.Module):
    def __init__(self, cfg: RegionConfig = RegionConfig()):
        super().__init__()
        self.cfg = cfg
        self.backbone = PTv3(BACKBONES[cfg.backbone])
        c = self.backbone.coarse_channels
        fine = self.backbone.out_channels
        self.pos = PositionEmbedding(c)
        self.stages = nn.ModuleList(CrossSelfCross(c, cfg.heads, final_b=i < cfg.stages - 1) for i in range(cfg.stages))
        self.heads = nn.ModuleDict(dict(contact=_heads(c, fine, cfg.stages)))
        if cfg.positioning:
            self.positioning = PositioningLayer(c, cfg.heads)
            self.heads["positioning"] = _heads(c, fine, cfg.stages)

    def forward(self, cur: PointBatch, nxt: PointBatch, post_contact: torch.Tensor) -> RegionOutput:
        """cur = s_i, nxt = s_i+1 (the same number of clouds), post_contact (B,) bool: which phase each pair is in."""
        b = cur.num_clouds
        if nxt.num_clouds != b or post_contact.shape != (b,):
            raise ValueError(
                f"RegionPredictionNet: s_i has {b} clouds, s_i+1 {nxt.num_clouds}, "
                f"post_contact {tuple(post_contact.shape)}"
            )
        x, hierarchy = self.backbone.encode(cur.cat(nxt))
        top = hierarchy.levels[-1]
        a, o = Dense.pack_split(x, top.coord, top.batch, b, 2 * b)
        pos_a, pos_o = self.pos(a.coord), self.pos(o.coord)
        post = post_contact.to(x.device)[:, None, None]
        if self.cfg.positioning:
            a = a.with_x(torch.where(post, self.positioning(a, o, pos_a, pos_o), a.x))
        stage_logits = []
        for i, stage in enumerate(self.stages):
            a, o = stage(a, o, pos_a, pos_o)
            stage_logits.append(a.unpack(self._logits(a.x, post, i)))
        refined = torch.cat([a.unpack(a.x), o.unpack(o.x)])
        fine = self.backbone.decode(refined, hierarchy)
        n_cur = len(cur.coord)
        fine_post = torch.cat([post_contact, post_contact]).to(x.device).index_select(0, hierarchy.levels[0].batch)
        logits = hierarchy.to_input(self._logits(fine, fine_post[:, None], -1), 0)[:n_cur]
        coarse_batch = top.batch[: len(stage_logits[0])]
        return RegionOutput(
            logits.squeeze(-1),
            [s.squeeze(-1) for s in stage_logits],
            coarse_batch,
            cur.batch,
            hierarchy,
            len(nxt.coord),
        )

    def _logits(self, x: torch.Tensor, post: torch.Tensor, head: int) -> torch.Tensor:
        out = self.heads["contact"][head](x)
        if self.cfg.positioning:
            out = torch.where(post, self.heads["positioning"][head](x), out)
        return out / self.cfg.temperature
