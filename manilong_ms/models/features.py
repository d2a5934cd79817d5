"""Per-point network input shared by training and inference, so both see exactly the same channels."""

from __future__ import annotations

import torch

# xyz (3), rgb (3), xyz in the current gripper frame (3), gripper_open (1), collision (1)
FEATURE_DIM = 11


def _flag(name: str, value: torch.Tensor | bool | float, batch_shape: torch.Size, device: torch.device) -> torch.Tensor:
    flag = torch.as_tensor(value, dtype=torch.float32, device=device)
    if flag.dim() == 0:
        return flag.expand(batch_shape)
    if flag.shape != batch_shape:
        raise ValueError(f"point_features: {name} must be a scalar or {tuple(batch_shape)}, got {tuple(flag.shape)}")
    return flag


def point_features(
    xyz: torch.Tensor,
    rgb: torch.Tensor,
    tcp_pose: torch.Tensor,
    gripper_open: torch.Tensor | bool | float,
    collision: torch.Tensor | bool | float,
) -> torch.Tensor:
    """Per-point network input, the one function both training and inference call.

    xyz (N, 3) float world frame, rgb (N, 3) uint8 or float in [0, 1], tcp_pose (4, 4) current gripper pose,
    gripper_open and collision scalars (0-dim tensors or python bool/float) -> (N, FEATURE_DIM) float32 =
    [xyz, rgb in [0, 1], xyz in the current gripper frame (T^-1 p), gripper_open, collision].
    Batched: xyz (B, N, 3), rgb (B, N, 3), tcp_pose (B, 4, 4), flags (B,) or scalars -> (B, N, FEATURE_DIM).
    """
    if xyz.dim() not in (2, 3) or xyz.shape[-1] != 3 or not xyz.dtype.is_floating_point:
        raise ValueError(f"point_features: xyz must be float (N, 3) or (B, N, 3), got {xyz.dtype} {tuple(xyz.shape)}")
    batch_shape = xyz.shape[:-2]
    if rgb.shape != xyz.shape:
        raise ValueError(f"point_features: rgb must match xyz {tuple(xyz.shape)}, got {tuple(rgb.shape)}")
    if tcp_pose.shape != (*batch_shape, 4, 4):
        raise ValueError(f"point_features: tcp_pose must be {(*batch_shape, 4, 4)}, got {tuple(tcp_pose.shape)}")
    if rgb.dtype == torch.uint8:
        color = rgb.float() / 255.0
    elif rgb.dtype.is_floating_point:
        # 0-255 floats would silently train on a different input distribution than uint8 frames
        if rgb.numel() and (rgb.min() < 0 or rgb.max() > 1):
            raise ValueError("point_features: float rgb must be in [0, 1]")
        color = rgb.float()
    else:
        raise ValueError(f"point_features: rgb must be uint8 or float, got {rgb.dtype}")
    pose = tcp_pose.to(xyz.dtype)
    # row vectors: (p - t) @ R == (R^T (p - t))^T == T^-1 p
    local = (xyz - pose[..., None, :3, 3]) @ pose[..., :3, :3]
    n = xyz.shape[-2]
    flags = [
        _flag(name, value, batch_shape, xyz.device)[..., None, None].expand(*batch_shape, n, 1)
        for name, value in (("gripper_open", gripper_open), ("collision", collision))
    ]
    return torch.cat([xyz.float(), color, local.float(), *flags], dim=-1)
