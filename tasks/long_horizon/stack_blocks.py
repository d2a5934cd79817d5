"""ManiLong-StackBlocks-v1: stack four target-coloured cubes on the target pad (RLBench ``stack_blocks``)."""

from __future__ import annotations

import math

import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.primitives import build_pad
from manilong_ms.tasks.base import NearMiss, np_pose
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import (
    boxes_overlap,
    grasp_yaw,
    sample_separated_xy,
    top_down_grasps,
    yaw_quat,
)
from manilong_ms.tasks.skills import lift, place_held, release_and_retreat, top_down_grasp
from manilong_ms.tasks.target_cubes import TargetCubesEnv

CUBE_HALF = 0.025
CUBE_MASS = 0.125
PAD_HALF = (0.0375, 0.0375, 0.005)
NUM_TARGETS = 4
NUM_DISTRACTORS = 4
COLUMN_HALF = 0.005  # RLBench's success column is 1 x 1 cm, 20 cm tall
COLUMN_HEIGHT = 0.20
SPAWN_LOW, SPAWN_HIGH = (-0.25, -0.28), (0.10, 0.28)


@register_task("ManiLong-StackBlocks-v1", max_episode_steps=2000)
class StackBlocksEnv(TargetCubesEnv):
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
    - at least 4 target cubes intersect the 1 x 1 x 20 cm column rising from the pad top's centre (the cube's
      box, as it is turned, overlaps the column's box: a cube leaning against the stack beside the column does
      not count), and
    - no cube is grasped.
    """

    level = "LH-3"
    num_interactions = 12
    in_slice = True
    symmetries = {"*_cube_*": 4, "target_pad": 4}
    num_targets, num_distractors, cube_half, cube_mass = NUM_TARGETS, NUM_DISTRACTORS, CUBE_HALF, CUBE_MASS

    def _load_task(self, options: dict):
        self.pad = build_pad(self.scene, "target_pad", PAD_HALF, (0.1, 0.7, 0.2))
        self._load_cubes()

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
        self._color_cubes(env_idx)

    def _in_column(self) -> torch.Tensor:
        """Whether each target cube's box, as it is turned, intersects the success column, (num_envs, 4)
        (``boxes_overlap``; the pad is never rotated). A cube leaning against the stack with its centre off the
        column does not count however its quaternion names its faces."""
        p = torch.stack([c.pose.p for c in self.targets], 1)  # (B, 4, 3)
        q = torch.stack([c.pose.q for c in self.targets], 1)
        center = self.pad.pose.p + torch.tensor([0.0, 0.0, PAD_HALF[2] + COLUMN_HEIGHT / 2], device=p.device)
        upright = torch.tensor([1.0, 0.0, 0.0, 0.0], device=p.device)
        column_half = torch.tensor([COLUMN_HALF, COLUMN_HALF, COLUMN_HEIGHT / 2], device=p.device)
        return boxes_overlap(p, q, CUBE_HALF, center[:, None], upright, column_half)

    def _num_in_column(self) -> torch.Tensor:
        """How many target cubes intersect the success column, (num_envs,)."""
        return self._in_column().sum(-1)

    def evaluate(self):
        stacked = self._num_in_column()
        success = self.unless_grasped(stacked >= NUM_TARGETS, lambda: self.agent.grasped(self.cubes).any(-1))
        return dict(success=success, num_stacked=stacked)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per target cube in the column and not held, plus, for the next one: 0 before a target cube off the
        stack is grasped (distance: the TCP to the nearest such cube), 1 one held (the cube to its slot on the
        stack), 2 held in the column or within 3 cm of the slot horizontally and above it; 12 success (0),
        11 at most otherwise."""
        grasped = self.agent.grasped(self.cubes)
        held = grasped[:, :NUM_TARGETS]
        in_column = self._in_column()
        placed = in_column & ~held
        n = placed.sum(-1)
        success = (n >= NUM_TARGETS) & ~grasped.any(-1)
        p = torch.stack([c.pose.p for c in self.targets], 1)
        carrying = held.any(-1)
        carried = p.gather(1, held.float().argmax(-1)[:, None, None].expand(-1, 1, 3))[:, 0]
        slot = self.pad.pose.p.clone()
        slot[:, 2] = slot[:, 2] + PAD_HALF[2] + CUBE_HALF + 2 * CUBE_HALF * n
        to_slot = torch.linalg.norm(carried - slot, dim=-1)
        over = (torch.linalg.norm(carried[:, :2] - slot[:, :2], dim=-1) < 0.03) & (carried[:, 2] > slot[:, 2] - 0.01)
        at_slot = carrying & ((in_column & held).any(-1) | over)
        reach = torch.linalg.norm(self.agent.tcp.pose.p[:, None] - p, dim=-1).masked_fill(placed, torch.inf)
        to_next = reach.min(-1).values.nan_to_num(posinf=0.0)  # 0 once every target is placed
        stage = 3 * n + torch.where(carrying, torch.where(at_slot, 2, 1), 0)
        stages = torch.where(success, 12.0, stage.clamp(max=11).float())
        return stages, torch.where(success, 0.0, torch.where(carrying, to_slot, to_next))

    def near_misses(self) -> list[NearMiss]:
        """The four target cubes stacked upright on the pad (each turned differently) or 4 mm off its centre by
        turns (True); the stack 2.5 cm clear of the column, three targets with a distractor on top, and the fourth
        target leaning 40 degrees against the base of a three-cube stack (one edge on the table, one on the bottom
        cube's side, its centre 6 cm off the column: the old footprint test counted it) (False). Each edit reads
        env 0's pad when it is made."""
        lean = math.radians(50)  # faces 40 and 50 degrees from vertical: this quaternion names the 50 degree one z
        corner = CUBE_HALF * (math.cos(lean) + math.sin(lean))  # from the centre down to the lowest edge and across

        def stack(names: list[str], dx: float = 0.0, turn: float = 0.3, wobble: float = 0.0, leaning: bool = False):
            """The cubes named of env 0 stacked upright on the pad, ``dx`` along x off its centre, the k-th turned
            by ``turn * k`` and shifted by (-1)^k ``wobble`` along y; with ``leaning`` the last one leans against
            the bottom one instead, from +x, one edge on the table."""

            def edit(env: StackBlocksEnv) -> None:
                px, py, pz = env.pad.pose.p[0].tolist()
                by_name = {c.name: c for c in env.cubes}
                for k, name in enumerate(names):
                    pose = [px + dx, py + (-1) ** k * wobble, pz + PAD_HALF[2] + CUBE_HALF + 2 * CUBE_HALF * k]
                    pose += [math.cos(turn * k / 2), 0.0, 0.0, math.sin(turn * k / 2)]
                    if leaning and k == len(names) - 1:
                        pose = [px + CUBE_HALF + corner, py, corner, math.cos(lean / 2), 0.0, math.sin(lean / 2), 0.0]
                    raw = by_name[name].pose.raw_pose.clone()
                    raw[0] = torch.tensor(pose)
                    by_name[name].set_pose(Pose.create(raw))

            return edit

        targets = [c.name for c in self.targets]
        clear = CUBE_HALF + COLUMN_HALF + 0.025
        return [
            NearMiss("four_targets_stacked", stack(targets), True),
            NearMiss("four_targets_stacked_4mm_off_centre_by_turns", stack(targets, wobble=0.004), True),
            NearMiss("stack_2.5cm_clear_of_the_column", stack(targets, dx=clear, turn=0.0), False),
            NearMiss("three_targets_and_a_distractor_on_top", stack(targets[:3] + [self.distractors[0].name]), False),
            NearMiss("fourth_target_leaning_40deg_against_the_stack", stack(targets, turn=0.0, leaning=True), False),
        ]

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        boxes = [Box("target_pad", PAD_HALF, np_pose(self.pad, env_index))]
        return super().planning_obstacles(env_index) + boxes + self.cube_boxes(env_index)

    def task_state(self) -> dict:
        return dict(
            targets=[np_pose(c) for c in self.targets],
            pad=np_pose(self.pad),
        )


def _pose(raw: torch.Tensor) -> Pose:
    return Pose.create_from_pq(raw[:, :3], raw[:, 3:])


@register_solver("ManiLong-StackBlocks-v1")
def solve_stack_blocks(env: StackBlocksEnv, ex) -> None:
    """RLBench's six waypoints per cube: above, grasp, lift, above the pad, lower and release, retreat."""
    pad = env.task_state()["pad"]
    pad_top = pad.p[2] + PAD_HALF[2]
    stack_xy = pad.p[:2]
    for k in range(NUM_TARGETS):
        cube = env.task_state()["targets"][k]
        yaw = grasp_yaw(cube, pad.p)
        # every horizontal move happens high enough for a carried cube to clear the stack built so far
        transit_z = pad_top + 0.05 * (k + 1) + 0.10
        place_z = pad_top + CUBE_HALF + 0.05 * k + 0.008
        top_down_grasp(ex, cube.p, yaw, transit_z, f"cube_{k}")
        lift(ex, top_down_grasps([*cube.p[:2], transit_z], yaw), f"cube_{k}")
        place_held(ex, env.targets[k], [*stack_xy, place_z], yaw, transit_z, f"pad_{k}", xy_only=True)
        release_and_retreat(ex, [0.0, 0.0, 0.08], str(k), release=False)
        stack_xy = env.task_state()["targets"][k].p[:2]
