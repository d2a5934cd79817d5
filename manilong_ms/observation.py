"""What a policy sees (``Observation``) and what is carried beside it for labels only (``Segmentation``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch


@dataclass
class PointCloud:
    """A batch of fused, cropped, self-filtered, downsampled point clouds in the world frame."""

    xyz: torch.Tensor  # (B, N, 3) float32
    rgb: torch.Tensor  # (B, N, 3) uint8
    seg: torch.Tensor  # (B, N) int16 per-point instance id (never shown to a policy)
    id_map: dict[int, tuple[str, str]]  # id -> (object name, object class)
    empty: torch.Tensor | None = None
    """(B,) bool: the env's workspace held no point (its rows are filler); None: none empty"""

    def index(self, i: int) -> PointCloud:
        empty = None if self.empty is None else self.empty[i : i + 1]
        return PointCloud(self.xyz[i : i + 1], self.rgb[i : i + 1], self.seg[i : i + 1], self.id_map, empty)


@dataclass
class Observation:
    """One env's decision-point observation as the method consumes it: no object segmentation."""

    xyz: np.ndarray  # (N, 3) float32, world frame
    rgb: np.ndarray  # (N, 3) uint8
    qpos: np.ndarray  # (9,) arm joints then finger joints
    tcp_pose: np.ndarray  # (4, 4)
    gripper_opening: float  # metres between the fingers


@dataclass
class Segmentation:
    """Per-point instance ids for an ``Observation``, the map id -> (name, class), and the simulator's pose of
    every segmented object (name -> x, y, z, qw, qx, qy, qz)."""

    ids: np.ndarray  # (N,) int16
    id_map: dict[int, tuple[str, str]]
    poses: dict[str, np.ndarray] = field(default_factory=dict)
