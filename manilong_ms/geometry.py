"""Batched geometry on torch tensors: voxel downsampling, farthest-point sampling, SE(3) helpers, and weighted
Procrustes (rigid) registration, including the live action pose from a soft demo-to-live correspondence."""

from __future__ import annotations

from dataclasses import dataclass

import fpsample
import numpy as np
import roma
import torch
import torch.nn.functional as F

HALF_TURN = np.diag([-1.0, -1.0, 1.0, 1.0])
"""a half turn about the TCP's approach (z) axis: an open parallel-jaw gripper is the same after it"""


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


# Weighted covariance eigenvalues below this fraction of the points' squared scale count as zero: float32 rounding of
# exactly collinear points gives ~1e-14, a 10 micrometre spread at 1 m gives 1e-10.
_RANK_TOL = 1e-10


@dataclass
class Registration:
    transform: torch.Tensor  # (B, 4, 4), dtype of the input, det(R) = +1; identity where not ok
    ok: torch.Tensor  # (B,) bool, False where the registration is degenerate
    reason: list[str]  # per batch element: "" when ok, else why not


def _covariance_rank(points: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Numerical rank (B,) of the weighted covariance of points (B, K, 3) under normalized weights (B, K)."""
    mean = torch.einsum("bk,bki->bi", weights, points)
    centered = points - mean[:, None]
    cov = torch.einsum("bk,bki,bkj->bij", weights, centered, centered)
    scale = torch.einsum("bk,bk->b", weights, (points**2).sum(-1)) + cov.diagonal(dim1=1, dim2=2).sum(-1)
    return (torch.linalg.eigvalsh(cov) > _RANK_TOL * scale[:, None]).sum(-1)


def weighted_procrustes(
    src: torch.Tensor, dst: torch.Tensor, weights: torch.Tensor | None = None, eps: float = 1e-8
) -> Registration:
    """Batched, differentiable weighted rigid registration (roma.rigid_points_registration, computed in float64):
    src, dst (B, K, 3) paired points, weights (B, K) >= 0 -> T with T @ src ~= dst. Never a reflection.

    Degenerate cases (all-zero weights, < 3 points with weight, collinear/coincident weighted points) are reported in
    `ok`/`reason` and get the identity transform instead of NaN/garbage; gradients stay finite.
    """
    if src.dim() != 3 or src.shape[-1] != 3 or dst.shape != src.shape:
        raise ValueError(f"weighted_procrustes: src and dst must both be (B, K, 3), got {src.shape} and {dst.shape}")
    if weights is not None and weights.shape != src.shape[:2]:
        raise ValueError(f"weighted_procrustes: weights must be {tuple(src.shape[:2])}, got {tuple(weights.shape)}")
    x, y = src.double(), dst.double()
    w = torch.ones(src.shape[:2], dtype=torch.float64, device=src.device) if weights is None else weights.double()
    # eps keeps all-zero weights from dividing 0 by 0 inside roma; such rows are flagged below and replaced
    R, t = roma.rigid_points_registration(x, y, w + eps)

    with torch.no_grad():
        w_sum = w.sum(-1)
        n_weighted = (w > eps).sum(-1)
        w_norm = w / w_sum.clamp_min(eps)[:, None]
        src_rank, dst_rank = _covariance_rank(x, w_norm), _covariance_rank(y, w_norm)
    checks = [
        (w_sum <= eps, "weights sum to zero"),
        (n_weighted < 3, "fewer than 3 weighted points"),
        (src_rank < 2, "src points collinear or coincident (rank < 2)"),
        (dst_rank < 2, "dst points collinear or coincident (rank < 2)"),
    ]
    bad = torch.stack([flag for flag, _ in checks], 1)
    ok = ~bad.any(1)
    reason = [next((why for (_, why), hit in zip(checks, row, strict=True) if hit), "") for row in bad.tolist()]

    T = roma.Rigid(R, t).to_homogeneous()
    T = torch.where(ok[:, None, None], T, torch.eye(4, dtype=torch.float64, device=src.device))
    return Registration(transform=T.to(src.dtype), ok=ok, reason=reason)


def pose_from_correspondence(
    demo_points: torch.Tensor,
    live_points: torch.Tensor,
    corr: torch.Tensor,
    demo_pose: torch.Tensor,
    top_k: int | None = None,
) -> Registration:
    """Live action pose T_j = Delta @ T_i from a soft demo-to-live correspondence (IMOP).

    demo_points (B, M, 3) region points of the demo state, live_points (B, N, 3), corr (B, M, N) soft correspondence
    weights (e.g. dual-softmax), demo_pose (B, 4, 4) = T_i. The top max(M, N) entries of corr (or top_k) become
    weighted pairs (demo point m, live point n, weight corr[m, n]); their registration is Delta. Returns the
    Registration with transform = Delta @ T_i and the registration's ok/reason.
    """
    B, M, _ = demo_points.shape
    N = live_points.shape[1]
    if live_points.shape != (B, N, 3) or corr.shape != (B, M, N) or demo_pose.shape != (B, 4, 4):
        raise ValueError(
            "pose_from_correspondence: expected demo_points (B, M, 3), live_points (B, N, 3), corr (B, M, N), "
            f"demo_pose (B, 4, 4), got {tuple(demo_points.shape)}, {tuple(live_points.shape)}, "
            f"{tuple(corr.shape)}, {tuple(demo_pose.shape)}"
        )
    k = min(max(M, N) if top_k is None else top_k, M * N)
    weight, flat = torch.topk(corr.reshape(B, M * N), k, dim=1)
    src = torch.gather(demo_points, 1, (flat // N)[..., None].expand(-1, -1, 3))
    dst = torch.gather(live_points, 1, (flat % N)[..., None].expand(-1, -1, 3))
    reg = weighted_procrustes(src, dst, weight)
    return Registration(transform=reg.transform.to(demo_pose.dtype) @ demo_pose, ok=reg.ok, reason=reg.reason)


def pose_matrix(pose7: torch.Tensor) -> torch.Tensor:
    """(..., 7) poses (x, y, z, qw, qx, qy, qz), ManiSkill's order -> (..., 4, 4) homogeneous matrices."""
    out = torch.zeros(*pose7.shape[:-1], 4, 4, dtype=pose7.dtype, device=pose7.device)
    out[..., :3, :3] = roma.unitquat_to_rotmat(F.normalize(pose7[..., [4, 5, 6, 3]], dim=-1))
    out[..., :3, 3] = pose7[..., :3]
    out[..., 3, 3] = 1
    return out


def pose_array_matrix(pose7: np.ndarray) -> np.ndarray:
    """``pose_matrix`` of numpy poses (..., 7), in float64."""
    return pose_matrix(torch.from_numpy(np.asarray(pose7, dtype=np.float64))).numpy()


def yaw_shift(yaw: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Rigid transforms (B, 4, 4): rotation by ``yaw`` (B,) radians about the world z axis, then an xy ``shift``
    (B, 2)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    out = torch.eye(4, dtype=yaw.dtype, device=yaw.device).repeat(len(yaw), 1, 1)
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    out[:, :2, 3] = shift
    return out


def yaw_about(yaw: float, pivot: np.ndarray, to: np.ndarray) -> np.ndarray:
    """(4, 4): the rigid transform turning by ``yaw`` about the vertical through ``pivot`` and moving ``pivot`` to
    ``to``."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = np.asarray(to) - T[:3, :3] @ np.asarray(pivot)
    return T


def transform_points(T: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
    """T (..., 4, 4) applied to points (..., N, 3)."""
    return xyz @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


def axis_turn(angle: float, axis: str = "z") -> np.ndarray:
    """(4, 4): the turn by ``angle`` about a frame's own ``axis`` ("x", "y" or "z") through its origin."""
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[j, j], T[j, k], T[k, j], T[k, k] = c, -s, s, c
    return T


def turn_angle(rotation: np.ndarray, axis: str = "z") -> float:
    """The angle of the turn about ``axis`` nearest the (3, 3) or (4, 4) ``rotation`` (``axis_turn``'s inverse)."""
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    return float(np.arctan2(rotation[k, j] - rotation[j, k], rotation[j, j] + rotation[k, k]))


def pose_gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Metres and degrees between two (4, 4) poses."""
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


def poses_near(a: np.ndarray, b: np.ndarray, distance: float = 0.003, degrees: float = 2.0) -> bool:
    """Whether two (4, 4) poses are within ``distance`` metres and ``degrees`` of rotation of each other."""
    metres, angle = pose_gap(a, b)
    return metres < distance and angle < degrees


def mutual_nearest(a: torch.Tensor, b: torch.Tensor, radius: float) -> torch.Tensor:
    """(K, 2) index pairs (i into a (N, 3), j into b (M, 3)) of points that are each other's nearest neighbour and
    closer than ``radius``; empty when either cloud is."""
    if len(a) == 0 or len(b) == 0:
        return torch.zeros(0, 2, dtype=torch.long)
    d = torch.cdist(a, b)
    nearest, back = d.argmin(1), d.argmin(0)
    mutual = (back[nearest] == torch.arange(len(a))) & (d.min(1).values < radius)
    return torch.stack([torch.nonzero(mutual)[:, 0], nearest[mutual]], 1)
