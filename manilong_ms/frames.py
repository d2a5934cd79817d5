"""A demonstration's decision frames as table rows, and the network inputs built from them.

The decision frames (one before every waypoint) are a demo's macro-steps: point clouds exist only there, and a
policy acts there. Training tables (``manilong_ms.train.data``) and policies (``manilong_ms.policy``) read the same
rows, so a policy sees a demo as the networks saw it in training.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from manilong_ms.decompose import STAGES, Phase, decompose_rules
from manilong_ms.demos import Demo, DemoError
from manilong_ms.geometry import pose_matrix, transform_points
from manilong_ms.models.features import point_features
from manilong_ms.models.ptv3 import PointBatch

GRIPPER_OPEN_ABOVE = 0.0
"""gripper commands above this are 'open' (the controller's action is normalised to [-1, 1])"""


def demo_signals(demo: Demo) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The decomposers' inputs: gripper command, gripper opening and arm joint velocities per control step."""
    robot = demo.robot
    return robot["gripper_command"], robot["gripper_opening"][:, 0], robot["qvel"][:, :7]


def _phase_of_steps(phases: list[Phase], steps: list[int]) -> list[int]:
    out = []
    for s in steps:
        phase = next((p for p in phases if p.start <= s <= p.end), phases[-1])
        out.append(STAGES.index(phase.stage))
    return out


def demo_frames(
    demo: Demo, demo_index: int, task_index: int, validation: bool, phases: list[Phase] | None = None
) -> dict[str, np.ndarray]:
    """One row per decision frame of ``demo``: cloud, robot state, poses and flags (numpy, stacked); the phase of
    each frame from ``phases`` (default: the rule decomposer's)."""
    if "xyz" not in demo.decisions[0]:
        raise DemoError(f"{demo.task_id} seed {demo.seed}: the demo was generated without point clouds")
    steps = [f["step"] for f in demo.decisions]
    tcp = pose_matrix(torch.from_numpy(demo.robot["tcp_pose"][steps]).double()).numpy()
    action = np.concatenate([tcp[1:], tcp[-1:]])
    commands = demo.robot["gripper_command"]
    before = [commands[s - 1] if s > 0 else 1.0 for s in steps]
    after = [commands[min(s, len(commands)) - 1] if s > 0 else 1.0 for s in steps[1:]] + [before[-1]]
    k = len(steps)
    return dict(
        xyz=np.stack([f["xyz"] for f in demo.decisions]).astype(np.float16),
        rgb=np.stack([f["rgb"] for f in demo.decisions]).astype(np.uint8),
        tcp=tcp.astype(np.float32),
        action=action.astype(np.float32),
        qpos=demo.robot["qpos"][steps].astype(np.float32),
        gripper_open=(np.asarray(before) > GRIPPER_OPEN_ABOVE).astype(np.float32),
        action_gripper_open=(np.asarray(after) > GRIPPER_OPEN_ABOVE).astype(np.float32),
        action_gripper_command=np.asarray(after, dtype=np.float32),
        collision=np.asarray([f["collision"] for f in demo.decisions], dtype=bool),
        step=np.arange(k, dtype=np.int64),
        num_steps=np.full(k, k, dtype=np.int64),
        phase=np.asarray(_phase_of_steps(phases or decompose_rules(*demo_signals(demo)).phases, steps), np.int64),
        demo=np.full(k, demo_index, dtype=np.int64),
        task=np.full(k, task_index, dtype=np.int64),
        validation=np.full(k, validation, dtype=bool),
    )


@dataclass
class Clouds:
    """Network input for a set of frames, moved by per-frame rigid motions."""

    points: PointBatch
    xyz: list[torch.Tensor]  # per cloud, the (moved) points actually used
    tcp: torch.Tensor  # (B, 4, 4) moved TCP poses
    action: torch.Tensor  # (B, 4, 4) moved action poses


def frame_clouds(
    rows: TensorDict,
    previous_collision: torch.Tensor,
    motion: torch.Tensor,
    points: int,
    device: torch.device,
    masks: torch.Tensor | None = None,
) -> Clouds:
    """Clouds of ``rows`` of ``frames`` (first ``points`` points: the stored order is farthest-point order),
    moved by ``motion`` (B, 4, 4); with ``masks`` (B, points) only the masked points of each."""
    xyz = transform_points(motion, rows["xyz"][:, :points].double())
    tcp = motion @ rows["tcp"].double()
    action = motion @ rows["action"].double()
    rgb = rows["rgb"][:, :points]
    feats = point_features(xyz.float(), rgb, tcp.float(), rows["gripper_open"], previous_collision.float())
    clouds, kept = [], []
    for b in range(len(xyz)):
        keep = slice(None) if masks is None else masks[b]
        kept.append(xyz[b, keep].float())
        clouds.append((kept[-1].to(device), feats[b, keep].to(device)))
    return Clouds(PointBatch.from_list(clouds), kept, tcp, action)


def previous_collision(frames: TensorDict, index: torch.Tensor) -> torch.Tensor:
    """The collision flag the robot last moved with at each of ``frames``' rows ``index`` (True before the first
    action of a demo)."""
    step = frames["step"][index]
    earlier = frames["collision"][(index - 1).clamp(min=0)]
    return torch.where(step > 0, earlier, torch.ones_like(earlier))
