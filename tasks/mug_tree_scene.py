"""The mug-tree scene shared by PlaceTwoCups and RemoveTwoCups: the tree and four mugs (``MugTreeEnv``: a mug hung
on a spoke, whether a spoke threads a mug's handle, planning boxes), the rim grasp both solvers hold a mug by, and
their moves onto and off a spoke."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply, quaternion_invert, quaternion_multiply
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.mug_tree import (
    BASE_HEIGHT,
    BASE_RADIUS,
    HANDLE_OPENING,
    HANDLE_OPENING_CENTER,
    HANDLE_REACH,
    HANDLE_SPAN,
    HANDLE_WIDTH,
    MUG_HEIGHT,
    MUG_RADIUS,
    MUG_WALL,
    POLE_HEIGHT,
    POLE_RADIUS,
    SPOKE_LENGTH,
    SPOKE_RADIUS,
    build_mug,
    build_mug_tree,
    hanging_pose,
    spoke_pose,
)
from manilong_ms.tasks.base import ManiLongEnv, np_pose
from manilong_ms.tasks.skills import side_grasp_quat

NUM_MUGS = 4
NUM_SPOKES = 4
GRASP_DEPTH = 0.015  # the TCP this far in from the rim: the finger pads (19 mm) close on the top of the wall
PRE_GRASP = 0.08  # the approach and the retreat along the hand's axis
SLIDE_OFF = 0.09  # along the spoke from where a mug hangs: its handle clears the spoke's tip
UNLOAD = 0.01  # a held mug is raised this far off the spoke before it slides (and let go this far above it)


RIM_ANGLES = tuple(math.radians(a) for a in (180, 135, 225, 90, 270))
"""where round the rim (from the handle, about the mug's axis) the solvers may pinch it, the far side first"""


def rim_grasp(angle: float = math.pi) -> sapien.Pose:
    """The TCP's pose in the mug frame pinching the rim ``angle`` round from the handle (pi: opposite it), the hand
    along the mug's axis (into its mouth), the fingers closing radially across the wall."""
    r = MUG_RADIUS - MUG_WALL / 2
    u = np.array([math.cos(angle), math.sin(angle), 0.0])
    q = side_grasp_quat(np.array([0.0, 0.0, -1.0]), u)
    return sapien.Pose(p=[*(r * u[:2]), MUG_HEIGHT - GRASP_DEPTH], q=q)


class MugTreeEnv(ManiLongEnv):
    """RLBench's mug tree (``mug_tree``) and four mugs ``mug0..3``; subclasses place them."""

    level = "LH-1"
    num_interactions = 6

    def _load_mug_tree(self) -> None:
        self.tree = build_mug_tree(self.scene, "mug_tree")
        self.mugs = [build_mug(self.scene, f"mug{k}") for k in range(NUM_MUGS)]
        self.hanging = hanging_pose()
        local = [[*spoke_pose(k).p, *spoke_pose(k).q] for k in range(NUM_SPOKES)]
        self.spoke_local = torch.tensor(local, dtype=torch.float32, device=self.device)  # (NUM_SPOKES, 7)

    def _hang(self, mug: Actor, spoke: int, tree_p: torch.Tensor, tree_q: torch.Tensor) -> None:
        """Hangs ``mug`` at rest on ``spoke`` of trees at ``tree_p`` (b, 3), turned by ``tree_q`` (b, 4)."""
        local = spoke_pose(spoke) * self.hanging
        b = len(tree_p)
        frame = Pose.create_from_pq(tree_p, tree_q)
        offset = Pose.create_from_pq(
            torch.tensor(local.p, dtype=torch.float32).expand(b, -1),
            torch.tensor(local.q, dtype=torch.float32).expand(b, -1),
        )
        mug.set_pose(frame * offset)
        mug.set_linear_velocity(torch.zeros(b, 3))
        mug.set_angular_velocity(torch.zeros(b, 3))

    def spoke_frames(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Every env's spoke frames in the world: positions (num_envs, NUM_SPOKES, 3) and wxyz quaternions
        (num_envs, NUM_SPOKES, 4), in one batched product (``evaluate`` reads them every step)."""
        tree = self.tree.pose
        q = tree.q[:, None].expand(-1, NUM_SPOKES, -1)
        p = tree.p[:, None] + quaternion_apply(q, self.spoke_local[:, :3].expand(len(q), -1, -1))
        return p, quaternion_multiply(q, self.spoke_local[:, 3:].expand(len(q), -1, -1))

    def threaded(self, mugs: list[Actor]) -> torch.Tensor:
        """(num_envs, len(mugs), NUM_SPOKES): whether each spoke threads each mug's handle: the spoke's axis,
        between its ends, crosses the handle's plane inside the opening between the handle's bars and the wall."""
        p, q = self.spoke_frames()
        axis = quaternion_apply(q, torch.tensor([SPOKE_LENGTH / 2, 0.0, 0.0], device=self.device).expand_as(p))
        mug_p = torch.stack([m.pose.p for m in mugs], 1)[:, :, None]  # (n, m, 1, 3)
        into_mug = quaternion_invert(torch.stack([m.pose.q for m in mugs], 1))[:, :, None].expand(
            -1, -1, NUM_SPOKES, -1
        )
        a = quaternion_apply(into_mug, (p - axis)[:, None] - mug_p)  # the spokes' ends in each mug's frame
        b = quaternion_apply(into_mug, (p + axis)[:, None] - mug_p)
        crosses = a[..., 1] * b[..., 1] <= 0
        t = a[..., 1] / (a[..., 1] - b[..., 1]).masked_fill(~crosses, 1.0)
        c = a + t[..., None] * (b - a)
        center = torch.tensor(HANDLE_OPENING_CENTER, device=self.device)
        inside = ((c[..., 0] - center[0]).abs() < HANDLE_OPENING[0] / 2) & (
            (c[..., 2] - center[2]).abs() < HANDLE_OPENING[1] / 2
        )
        return crosses & inside

    def tree_boxes(self, env_index: int = 0) -> list[Box]:
        """The tree's planning boxes: base, pole and spokes."""
        tree = np_pose(self.tree, env_index)
        base = sapien.Pose(p=[0.0, 0.0, BASE_HEIGHT / 2])
        pole = sapien.Pose(p=[0.0, 0.0, POLE_HEIGHT / 2])
        spoke_half = (SPOKE_LENGTH / 2, SPOKE_RADIUS, SPOKE_RADIUS)
        return [
            Box("mug_tree_base", (BASE_RADIUS, BASE_RADIUS, BASE_HEIGHT / 2), tree * base),
            Box("mug_tree_pole", (POLE_RADIUS, POLE_RADIUS, POLE_HEIGHT / 2), tree * pole),
            *(Box(f"mug_tree_spoke{k}", spoke_half, tree * spoke_pose(k)) for k in range(NUM_SPOKES)),
        ]

    def mug_boxes(self, env_index: int = 0) -> list[Box]:
        """Every mug's planning boxes: its body and its handle (``part_of`` the mug)."""
        half = (MUG_RADIUS, MUG_RADIUS, MUG_HEIGHT / 2)
        center = sapien.Pose(p=[0.0, 0.0, MUG_HEIGHT / 2])
        handle_half = (HANDLE_REACH / 2, HANDLE_WIDTH / 2, (HANDLE_SPAN[1] - HANDLE_SPAN[0]) / 2)
        handle = sapien.Pose(p=[MUG_RADIUS + HANDLE_REACH / 2, 0.0, sum(HANDLE_SPAN) / 2])
        boxes = []
        for m in self.mugs:
            pose = np_pose(m, env_index)
            boxes.append(Box(m.name, half, pose * center))
            boxes.append(Box(f"{m.name}_handle", handle_half, pose * handle, part_of=m.name))
        return boxes

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        return super().planning_obstacles(env_index) + self.tree_boxes(env_index) + self.mug_boxes(env_index)

    def spokes(self) -> list[sapien.Pose]:
        """Env 0's spoke frames in the world."""
        return [np_pose(self.tree) * spoke_pose(k) for k in range(NUM_SPOKES)]
