"""Batched placement sampling and placement geometry shared by the tasks (works on CPU and GPU tensors)."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply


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
    ``keepout_radius`` from each point of ``keepout`` ((b, 2) or (b, m, 2)). Greedy rejection over ``candidates``
    draws per object, as RLBench's SpawnBoundary does; raises if the region is too crowded to place every object."""
    lo, hi = torch.tensor(low), torch.tensor(high)
    if keepout is not None and keepout.dim() == 2:
        keepout = keepout[:, None]
    cand = lo + (hi - lo) * torch.rand(b, n, candidates, 2)
    placed = torch.zeros(b, n, 2)
    for k in range(n):
        ok = torch.ones(b, candidates, dtype=torch.bool)
        if keepout is not None:
            ok &= (torch.linalg.norm(cand[:, k, :, None] - keepout[:, None], dim=-1) >= keepout_radius).all(-1)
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


def grasp_yaw(cube_pose: sapien.Pose, avoid_xy) -> float:
    """Yaw of a top-down grasp across two opposite faces of a cube. Of the two face pairs it picks the one
    that keeps the hand's long side (the fingers' closing axis, about 20 cm) from sweeping toward ``avoid_xy``."""
    yaw = (yaw_of(cube_pose.q) + math.pi / 4) % (math.pi / 2) - math.pi / 4
    dx, dy = avoid_xy[0] - cube_pose.p[0], avoid_xy[1] - cube_pose.p[1]

    def sweep(a: float) -> float:  # |cos| between the closing axis (sin a, -cos a) and the direction to avoid
        return abs(math.sin(a) * dx - math.cos(a) * dy)

    return min((yaw, yaw + math.pi / 2 if yaw < 0 else yaw - math.pi / 2), key=sweep)


def _box_axes(q: torch.Tensor) -> torch.Tensor:
    """The local x, y, z axes in the world of boxes turned by the wxyz quaternions ``q`` (..., 4), as rows
    (..., 3, 3)."""
    eye = torch.eye(3, dtype=q.dtype, device=q.device)
    return quaternion_apply(q[..., None, :].expand(*q.shape[:-1], 3, 4), eye.expand(*q.shape[:-1], 3, 3))


def boxes_overlap(p, q, half, center, q_region, half_region) -> torch.Tensor:
    """Whether boxes intersect (touching counts): boxes at ``p`` (..., 3) turned by wxyz quaternions ``q``
    (..., 4) with half sizes ``half`` ((3,) or (..., 3)) against regions at ``center`` turned by ``q_region``
    with half sizes ``half_region`` (the same shapes, broadcast), (...,). The separating-axis test of two boxes:
    the 3 axes of each and their 9 cross products. A proximity sensor's volume test (RLBench's success
    detectors): a cube counts as soon as any part of it, as it is turned, is inside the region, not only its
    centre."""
    shape = torch.broadcast_shapes(p.shape[:-1], q.shape[:-1], center.shape[:-1], q_region.shape[:-1])
    a = _box_axes(q.expand(*shape, 4))
    b = _box_axes(q_region.expand(*shape, 4))
    cross = torch.linalg.cross(b[..., :, None, :], a[..., None, :, :], dim=-1).flatten(-3, -2)
    tests = torch.cat([b, a, cross], -2)  # (..., 15, 3): the candidate separating axes
    gap = torch.einsum("...j,...ij->...i", (center - p).expand(*shape, 3), tests).abs()
    half = torch.as_tensor(half, dtype=p.dtype, device=p.device).expand(*shape, 3)[..., None, :]
    half_region = torch.as_tensor(half_region, dtype=p.dtype, device=p.device).expand(*shape, 3)[..., None, :]
    reach = (torch.einsum("...ij,...lj->...il", tests, a).abs() * half).sum(-1)
    reach = reach + (torch.einsum("...ij,...lj->...il", tests, b).abs() * half_region).sum(-1)
    return (gap <= reach + 1e-6).all(-1)
