"""ManiLong-StackCupsBlocks-v1: nest the two other cups in the cup whose colour most of the block pile shows (the
GravMAD fork of RLBench, ``stack_cups_blocks``)."""

from __future__ import annotations

import math

import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import PALETTE
from manilong_ms.assets.primitives import build_cube, set_color
from manilong_ms.tasks.base import np_pose
from manilong_ms.tasks.cup_stacking import SPAWN_HIGH, SPAWN_LOW, CupStackingEnv, nest_cups
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import sample_separated_xy, yaw_quat

NUM_BLOCKS = 4
BLOCK_HALF, BLOCK_MASS = 0.025, 0.125  # RLBench's stack_blocks cubes: 5 cm, 0.125 kg
BLOCK_LOW, BLOCK_HIGH = (SPAWN_LOW[0] - 0.01, SPAWN_LOW[1]), (SPAWN_HIGH[0] + 0.05, SPAWN_HIGH[1])
"""The blocks' region: the cups' boundary as RLBench has it (its far side is not cut back: no block is grasped)"""
BLOCK_MIN_DIST = 0.10  # RLBench's
BLOCK_CUP_CLEARANCE = 0.10
"""a block's centre at least this far from every cup's axis: clear of the rim (4.65 cm) by its half diagonal
(3.5 cm) and 1.85 cm more; the open outer finger (10 cm out) passes over it at the rim's height"""


@register_task("ManiLong-StackCupsBlocks-v1", max_episode_steps=1200)
class StackCupsBlocksEnv(CupStackingEnv):
    """
    **Task Description:**
    StackCups with a colour clue (the GravMAD fork's ``stack_cups_blocks``): three tapered, thin-walled cups stand
    upright on the table beside a pile of four 5 cm blocks, three of one cup's colour and one of another's. Nest
    the two other cups in the cup of the blocks' most common colour, one at a time, picked by their rims (6 physical
    interactions: 2 x pre-contact, grasp, post-contact). The blocks are only a clue: nothing moves them.

    **Randomizations:**
    - the cups as in StackCups (``cup_stacking.CupStackingEnv``): variation v in 0..19 colours the base cup
      (cup 2) with RLBench colour v, cups 1 and 3 with random other colours; upright, unrotated, uniformly in
      x in [-0.15, 0.10], y in [-0.25, 0.25], at least 14 cm apart;
    - blocks 0-2 get the base cup's colour, block 3 cup 3's (as the fork colours them);
    - the blocks lie flat, yaw uniform in [0, pi/2), uniformly in x in [-0.16, 0.15], y in [-0.25, 0.25] (the
      cups' region, its far side not cut back), at least 10 cm apart (the fork's) and their centres at least
      10 cm from every cup's axis.

    **Success Conditions:**
    - as StackCups: cups 1 and 3 both overlap the cylinder inside cup 2 (RLBench's sensor: radius 2 cm, 10 cm
      tall, from 9 mm above cup 2's base), tested with points on each cup's bottom and outer wall, and
    - no cup is grasped.
    """

    symmetries = {"cup_*": 0, "block_*": 4}

    def _load_task(self, options: dict):
        super()._load_task(options)
        self.blocks = [build_cube(self.scene, f"block_{i}", BLOCK_HALF, BLOCK_MASS) for i in range(NUM_BLOCKS)]

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        cups_xy, colors = self._place_cups(env_idx)
        xy = sample_separated_xy(
            b, NUM_BLOCKS, BLOCK_LOW, BLOCK_HIGH, BLOCK_MIN_DIST, keepout=cups_xy, keepout_radius=BLOCK_CUP_CLEARANCE
        )
        yaw = torch.rand(b, NUM_BLOCKS) * (math.pi / 2)
        for k, block in enumerate(self.blocks):
            block.set_pose(
                Pose.create_from_pq(torch.cat([xy[:, k], torch.full((b, 1), BLOCK_HALF)], -1), yaw_quat(yaw[:, k]))
            )
            block.set_linear_velocity(torch.zeros(b, 3))
            block.set_angular_velocity(torch.zeros(b, 3))
            set_color(block, env_idx, PALETTE[colors[:, 1] if k < NUM_BLOCKS - 1 else colors[:, 2]])

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        blocks = [Box(c.name, (BLOCK_HALF,) * 3, np_pose(c, env_index)) for c in self.blocks]
        return super().planning_obstacles(env_index) + blocks

    def task_state(self) -> dict:
        return dict(super().task_state(), blocks=[np_pose(c) for c in self.blocks])


@register_solver("ManiLong-StackCupsBlocks-v1")
def solve_stack_cups_blocks(env: StackCupsBlocksEnv, ex) -> None:
    """StackCups' five waypoints per cup (``cup_stacking.nest_cups``); the blocks are obstacles."""
    nest_cups(env, ex)
