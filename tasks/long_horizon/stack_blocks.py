"""ManiLong-StackBlocks-v1: stack four target-coloured cubes on the target pad (RLBench ``stack_blocks``)."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply, quaternion_invert
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import COLOR_NAMES, COLORS
from manilong_ms.assets.primitives import build_cube, build_pad, set_color
from manilong_ms.tasks.base import ManiLongEnv, np_pose
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import sample_separated_xy, top_down_grasps, yaw_of, yaw_quat

CUBE_HALF = 0.025
CUBE_MASS = 0.125
PAD_HALF = (0.0375, 0.0375, 0.005)
NUM_TARGETS = 4
NUM_DISTRACTORS = 4
COLUMN_HALF = 0.005  # RLBench's success column is 1 x 1 cm, 20 cm tall
COLUMN_HEIGHT = 0.20
SPAWN_LOW, SPAWN_HIGH = (-0.25, -0.28), (0.10, 0.28)


@register_task("ManiLong-StackBlocks-v1", max_episode_steps=2000)
class StackBlocksEnv(ManiLongEnv):
    """
    **Task Description:**
    Four cubes share the target colour and four distractors share another. Pick the four target cubes one by
    one and stack them on the green pad (12 physical interactions: 4 x pre-contact, grasp, post-contact).

    **Randomizations:**
    - variation v in 0..19: the target cubes get RLBench colour v, the distractors one other random colour;
    - the pad's position is uniform in a 10 x 10 cm square around the workspace centre;
    - all 8 cubes are placed uniformly in x in [-0.25, 0.10], y in [-0.28, 0.28] (RLBench's spawn planes
      shrunk to the xArm7's reach), at least 10 cm apart and 15 cm from the pad, yaw uniform in [0, pi/2).

    **Success Conditions:**
    - at least 4 target cubes intersect the 1 x 1 x 20 cm column rising from the pad centre (the column axis
      passes through the cube's footprint widened by half the column width, and the cube lies within the
      column's height), and
    - no cube is grasped.
    """

    level = "LH-3"
    num_interactions = 12
    variation_names = COLOR_NAMES

    def _load_task(self, options: dict):
        self.pad = build_pad(self.scene, "target_pad", PAD_HALF, (0.1, 0.7, 0.2))
        self.targets = [build_cube(self.scene, f"target_cube_{i}", CUBE_HALF, CUBE_MASS) for i in range(NUM_TARGETS)]
        self.distractors = [
            build_cube(self.scene, f"distractor_cube_{i}", CUBE_HALF, CUBE_MASS) for i in range(NUM_DISTRACTORS)
        ]

    @property
    def cubes(self):
        return self.targets + self.distractors

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        pad_xy = (torch.rand(b, 2) - 0.5) * 0.1
        pad_pose = torch.zeros(b, 7)
        pad_pose[:, :2], pad_pose[:, 2], pad_pose[:, 3] = pad_xy, PAD_HALF[2], 1.0
        self.pad.set_pose(_pose(pad_pose))
        xy = sample_separated_xy(b, len(self.cubes), SPAWN_LOW, SPAWN_HIGH, 0.10, keepout=pad_xy, keepout_radius=0.15)
        yaw = torch.rand(b, len(self.cubes)) * (math.pi / 2)
        for k, cube in enumerate(self.cubes):
            pose = torch.cat([xy[:, k], torch.full((b, 1), CUBE_HALF), yaw_quat(yaw[:, k])], -1)
            cube.set_pose(_pose(pose))
            cube.set_linear_velocity(torch.zeros(b, 3))
            cube.set_angular_velocity(torch.zeros(b, 3))
        palette = torch.tensor([rgb for _, rgb in COLORS])
        target = self.variation[env_idx]
        other = (target + torch.randint(1, len(COLORS), (b,))) % len(COLORS)
        for cube in self.targets:
            set_color(cube, env_idx, palette[target])
        for cube in self.distractors:
            set_color(cube, env_idx, palette[other])

    def _num_in_column(self) -> torch.Tensor:
        """How many target cubes intersect the success column, (num_envs,). The pad is never rotated."""
        p = torch.stack([c.pose.p for c in self.targets], 1)  # (B, 4, 3)
        q = torch.stack([c.pose.q for c in self.targets], 1)
        axis = quaternion_apply(quaternion_invert(q), self.pad.pose.p[:, None] - p)  # pad centre in cube frames
        footprint = (axis[..., :2].abs() <= CUBE_HALF + COLUMN_HALF).all(-1)
        z = p[..., 2] - self.pad.pose.p[:, None, 2]
        in_height = (z + CUBE_HALF > PAD_HALF[2]) & (z - CUBE_HALF < PAD_HALF[2] + COLUMN_HEIGHT)
        return (footprint & in_height).sum(-1)

    def evaluate(self):
        stacked = self._num_in_column()
        grasped = torch.zeros_like(stacked, dtype=torch.bool)
        if bool((stacked >= NUM_TARGETS).any()):  # contact queries are costly: only when they can matter
            grasped = self.agent.grasped(self.cubes).any(-1)
        return dict(success=(stacked >= NUM_TARGETS) & ~grasped, num_stacked=stacked)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        boxes = [Box("target_pad", PAD_HALF, np_pose(self.pad, env_index))]
        boxes += [Box(c.name, (CUBE_HALF,) * 3, np_pose(c, env_index)) for c in self.cubes]
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        return dict(
            targets=[np_pose(c) for c in self.targets],
            pad=np_pose(self.pad),
        )


def _pose(raw: torch.Tensor) -> Pose:
    return Pose.create_from_pq(raw[:, :3], raw[:, 3:])


def grasp_yaw(cube_pose: sapien.Pose, avoid_xy) -> float:
    """Yaw of a top-down grasp across two opposite faces of a cube. Of the two face pairs it picks the one
    that keeps the hand's long side (the fingers' closing axis, about 20 cm) from sweeping toward ``avoid_xy``."""
    yaw = (yaw_of(cube_pose.q) + math.pi / 4) % (math.pi / 2) - math.pi / 4
    dx, dy = avoid_xy[0] - cube_pose.p[0], avoid_xy[1] - cube_pose.p[1]

    def sweep(a: float) -> float:  # |cos| between the closing axis (sin a, -cos a) and the direction to avoid
        return abs(math.sin(a) * dx - math.cos(a) * dy)

    return min((yaw, yaw + math.pi / 2 if yaw < 0 else yaw - math.pi / 2), key=sweep)


@register_solver("ManiLong-StackBlocks-v1")
def solve_stack_blocks(env: StackBlocksEnv, ex) -> None:
    """RLBench's six waypoints per cube: above, grasp, lift, above the pad, lower and release, retreat."""
    pad = env.task_state()["pad"]
    pad_top = pad.p[2] + PAD_HALF[2]
    stack_xy = pad.p[:2]
    for k in range(NUM_TARGETS):
        cube = env.task_state()["targets"][k]
        name = env.targets[k].name
        yaw = grasp_yaw(cube, pad.p)
        # every horizontal move happens high enough for a carried cube to clear the stack built so far
        transit_z = pad_top + 0.05 * (k + 1) + 0.10
        place_z = pad_top + CUBE_HALF + 0.05 * k + 0.008
        ex.move(top_down_grasps([*cube.p[:2], transit_z], yaw), label=f"above_cube_{k}")
        ex.move(top_down_grasps(cube.p, yaw), linear=True, collision=False, label=f"grasp_cube_{k}")
        ex.close_gripper(label=f"close_{k}")
        ex.move(top_down_grasps([*cube.p[:2], transit_z], yaw), linear=True, collision=False, label=f"lift_{k}")
        # place the cube, not the TCP, on the stack: correct for where the cube sits between the fingers
        in_hand = env.task_state()["targets"][k].p[:2] - env.agent.tcp.pose.p[0, :2].cpu().numpy()
        target_xy = stack_xy - in_hand
        ex.move(top_down_grasps([*target_xy, transit_z], yaw), ignore=(name,), label=f"above_pad_{k}")
        ex.move(top_down_grasps([*target_xy, place_z], yaw), linear=True, collision=False, label=f"lower_{k}")
        ex.open_gripper(label=f"release_{k}")
        ex.move(top_down_grasps([*target_xy, place_z + 0.08], yaw), linear=True, collision=False, label=f"retreat_{k}")
        stack_xy = env.task_state()["targets"][k].p[:2]
