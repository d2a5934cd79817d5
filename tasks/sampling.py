"""Batched placement sampling shared by the tasks (works on CPU and GPU tensors)."""

from __future__ import annotations

import math

import sapien
import torch


def sample_separated_xy(
    b: int,
    n: int,
    low: tuple[float, float],
    high: tuple[float, float],
    min_dist: float,
    keepout: torch.Tensor | None = None,
    keepout_radius: float = 0.0,
    candidates: int = 256,
) -> torch.Tensor:
    """(b, n, 2) positions uniform in the box [low, high], pairwise at least ``min_dist`` apart and at least
    ``keepout_radius`` from ``keepout`` (b, 2). Greedy rejection over ``candidates`` draws per object, as
    RLBench's SpawnBoundary does; raises if the region is too crowded to place every object."""
    lo, hi = torch.tensor(low), torch.tensor(high)
    cand = lo + (hi - lo) * torch.rand(b, n, candidates, 2)
    placed = torch.zeros(b, n, 2)
    for k in range(n):
        ok = torch.ones(b, candidates, dtype=torch.bool)
        if keepout is not None:
            ok &= torch.linalg.norm(cand[:, k] - keepout[:, None], dim=-1) >= keepout_radius
        if k:
            ok &= (torch.cdist(cand[:, k], placed[:, :k]) >= min_dist).all(-1)
        if not bool(ok.any(1).all()):
            raise RuntimeError(f"could not place object {k} of {n}: spawn region too crowded")
        first = ok.to(torch.uint8).argmax(1)
        placed[:, k] = cand[torch.arange(b), k, first]
    return placed


def yaw_quat(yaw: torch.Tensor) -> torch.Tensor:
    """Quaternions (wxyz) of rotations about +z by ``yaw`` (...,) -> (..., 4)."""
    zeros = torch.zeros_like(yaw)
    return torch.stack([torch.cos(yaw / 2), zeros, zeros, torch.sin(yaw / 2)], -1)


def yaw_of(q) -> float:
    """The rotation about +z (rad) of a wxyz quaternion, for objects standing upright."""
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def top_down_quat(yaw: float) -> list[float]:
    """TCP quaternion (wxyz) pointing straight down, the TCP frame turned by ``yaw`` about +z: the fingers
    close along that frame's y axis, (sin yaw, -cos yaw, 0) in the world."""
    c, s = math.cos(yaw / 2), math.sin(yaw / 2)
    # q_z(yaw) * q_x(pi) with q_x(pi) = (0, 1, 0, 0)
    return [0.0, c, s, 0.0]


def top_down_grasps(xyz, yaw: float) -> list[sapien.Pose]:
    """A top-down parallel-jaw TCP pose at ``xyz`` and its 180-degree flip about z (the same grasp)."""
    return [sapien.Pose(list(xyz), top_down_quat(yaw)), sapien.Pose(list(xyz), top_down_quat(yaw + math.pi))]
