"""State routing: which demo macro-step the live state corresponds to.

Every demo macro-step and every live state becomes one token: scene-level features (mean and max over the
coarsest voxels of a PTv3 encoder) plus an embedding of the low-dimensional robot state (joint positions and
the time step). The demo tokens attend to each other (the demo's context), each live token attends over them, and
the scaled dot product of the refined live token with every demo token gives a distribution over demo steps.
Trained with a focal loss where the positive is the demo step at the same time step of another demo of the task.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from manilong_ms.models.attention import AttentionLayer, Dense
from manilong_ms.models.ptv3 import BACKBONES, PointBatch, PTv3

ROBOT_STATE_DIM = 10
"""9 joint positions (7 arm + 2 finger) and the time step"""
TIME_SCALE = 50.0
"""time steps are divided by it (the long-horizon episode limit in decisions)"""


def robot_state(qpos: torch.Tensor, step: torch.Tensor | int) -> torch.Tensor:
    """Routing input of the robot: qpos (..., 9) and the decision step (...) -> (..., ROBOT_STATE_DIM)."""
    if qpos.shape[-1] != ROBOT_STATE_DIM - 1:
        raise ValueError(f"robot_state: qpos must have {ROBOT_STATE_DIM - 1} joints, got {tuple(qpos.shape)}")
    step = torch.as_tensor(step, dtype=qpos.dtype, device=qpos.device).expand(qpos.shape[:-1])
    return torch.cat([qpos, (step / TIME_SCALE)[..., None]], -1)


@dataclass(frozen=True)
class RoutingConfig:
    backbone: str = "tiny"
    """PTv3 size: tiny | paper"""
    width: int = 64
    """feature width of the attention over the demo's steps"""
    heads: int = 4
    """attention heads"""
    layers: int = 2
    """attention layers over the demo's steps"""


class StateRoutingNet(nn.Module):
    def __init__(self, cfg: RoutingConfig = RoutingConfig()):
        super().__init__()
        self.cfg = cfg
        self.backbone = PTv3(BACKBONES[cfg.backbone], out_level=None)
        c, w = self.backbone.coarse_channels, cfg.width
        self.scene = nn.Sequential(nn.Linear(2 * c, w), nn.GELU(), nn.Linear(w, w))
        self.robot = nn.Sequential(nn.Linear(ROBOT_STATE_DIM, w), nn.GELU(), nn.Linear(w, w))
        self.demo_context = AttentionLayer(w, cfg.heads)
        self.cross = nn.ModuleList(AttentionLayer(w, cfg.heads) for _ in range(cfg.layers))
        self.query, self.key = nn.Linear(w, w), nn.Linear(w, w)

    def _tokens(self, clouds: PointBatch, state: torch.Tensor) -> torch.Tensor:
        x, hierarchy = self.backbone(clouds)
        batch = hierarchy.levels[-1].batch
        n, c = clouds.num_clouds, x.shape[1]
        count = torch.bincount(batch, minlength=n).clamp(min=1).to(x.dtype)
        mean = x.new_zeros(n, c).index_add(0, batch, x) / count[:, None]
        peak = x.new_zeros(n, c).scatter_reduce(0, batch[:, None].expand(-1, c), x, reduce="amax", include_self=False)
        return self.scene(torch.cat([mean, peak], 1)) + self.robot(state)

    def demo_steps(self, demo: PointBatch, demo_state: torch.Tensor) -> torch.Tensor:
        """The K macro-step clouds of one demo and their states (K, ROBOT_STATE_DIM) -> the demo's step tokens in
        their context (K, width). A policy computes them once per demonstration: every cloud goes through the
        backbone on its own (patches never span two clouds, norms are per point), so this equals ``forward``'s."""
        k = demo.num_clouds
        if demo_state.shape != (k, ROBOT_STATE_DIM):
            raise ValueError(
                f"StateRoutingNet: the demo's states must be ({k}, {ROBOT_STATE_DIM}), got {tuple(demo_state.shape)}"
            )
        steps = _tokens_as_rows(self._tokens(demo, demo_state)[None])
        zeros = steps.x.new_zeros(1, 1, steps.x.shape[2])
        return self.demo_context(steps, steps, zeros, zeros)[0]

    def score(self, steps: torch.Tensor, live: PointBatch, live_state: torch.Tensor) -> torch.Tensor:
        """The demo's step tokens (K, width, from ``demo_steps``); live: B clouds, live_state (B, ROBOT_STATE_DIM)
        -> logits (B, K) over the demo's steps."""
        b, (k, w) = live.num_clouds, steps.shape
        if live_state.shape != (b, ROBOT_STATE_DIM):
            raise ValueError(
                f"StateRoutingNet: the live states must be ({b}, {ROBOT_STATE_DIM}), got {tuple(live_state.shape)}"
            )
        zeros = steps.new_zeros(1, 1, w)
        rows = _tokens_as_rows(steps[None].expand(b, k, w))
        query = _tokens_as_rows(self._tokens(live, live_state)[:, None])
        for layer in self.cross:
            query = query.with_x(layer(query, rows, zeros, zeros))
        return (self.query(query.x) @ self.key(rows.x).transpose(1, 2)).squeeze(1) / w**0.5

    def forward(
        self, demo: PointBatch, demo_state: torch.Tensor, live: PointBatch, live_state: torch.Tensor
    ) -> torch.Tensor:
        """demo: the K macro-step clouds of one demo, demo_state (K, ROBOT_STATE_DIM); live: B clouds, live_state
        (B, ROBOT_STATE_DIM) -> logits (B, K) over the demo's steps."""
        return self.score(self.demo_steps(demo, demo_state), live, live_state)


def _tokens_as_rows(x: torch.Tensor) -> Dense:
    """Tokens (B, L, C), all valid, as attention rows."""
    b, length, _ = x.shape
    mask = torch.ones(b, length, dtype=torch.bool, device=x.device)
    return Dense(x, x.new_zeros(b, length, 3), mask, torch.zeros(b, length, dtype=torch.long, device=x.device))
