"""ManiLong-OpenDrawer-v1: pull the chosen drawer of a chest of drawers open (RLBench ``open_drawer``)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box, MotionPlanner
from manilong_ms.assets.drawer_chest import (
    DRAWER_NAMES,
    HANDLE_IN_DRAWER,
    LEG_LENGTH,
    LEG_RADIUS,
    build_drawer_chest,
    drawer_boxes,
    handle_box,
    leg_positions,
    shell_boxes,
)
from manilong_ms.tasks.base import ManiLongEnv, np_pose
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_quat

CHEST_XY = (0.305, 0.0)
CHEST_XY_RANGE = (0.01, 0.12)  # half widths of the uniform chest position
CHEST_YAW = math.pi / 2  # turns RLBench's +y-facing drawer fronts to face -x, the robot
CHEST_YAW_RANGE = math.pi / 8  # RLBench's base_rotation_bounds
SUCCESS_OPENING = 0.15  # RLBench: JointCondition(drawer joint, 0.15)
PRE_GRASP_OFFSET = 0.087  # RLBench waypoint0, in front of the handle
PULL_DISTANCE = 0.237  # RLBench waypoint2


@register_task("ManiLong-OpenDrawer-v1", max_episode_steps=500)
class OpenDrawerEnv(ManiLongEnv):
    """
    **Task Description:**
    A chest of three drawers stands on the table with its drawer fronts facing the robot. Grasp the handle of
    the chosen drawer and pull the drawer open (3 physical interactions: pre-grasp, grasp, pull).

    **Randomizations:**
    - variation v in {bottom, middle, top} chooses the drawer;
    - the chest's yaw is uniform in pi/2 +- pi/8 (RLBench's base rotation bounds) and its centre uniform in
      x in [0.295, 0.315], y in [-0.12, 0.12]. RLBench centres the chest on the workspace with the drawer
      fronts facing +y, so its Panda pulls sideways; the xArm7 (base at (-0.45, 0, 0), about 0.65 m of reach)
      reaches the handle, the pre-grasp and the end of that 0.237 m sideways pull with a horizontal gripper in
      only about half of such placements clear of its rest pose, so the chest is turned by pi/2 to face the
      robot, which then pulls towards itself. It stands as far out as the table allows (the legs stay on it)
      because a pull that ends closer than about 0.3 m to the base folds the arm into itself;
    - all drawers start closed and at rest.

    **Success Conditions:**
    - the chosen drawer's prismatic joint is pulled out more than 0.15 m (RLBench's
      ``JointCondition(drawer_joint, 0.15)``; the joints start at 0).
    """

    level = "SH"
    num_interactions = 3
    variation_names = DRAWER_NAMES

    def _load_task(self, options: dict):
        nominal = sapien.Pose(p=[*CHEST_XY, 0.0], q=yaw_quat(torch.tensor(CHEST_YAW)).tolist())
        self.chest = build_drawer_chest(self.scene, "drawer_chest", nominal)
        self.drawers = [self.chest.links_map[f"drawer_{name}"] for name in DRAWER_NAMES]
        joint_names = [joint.name for joint in self.chest.active_joints]
        self.drawer_dofs = [joint_names.index(f"drawer_joint_{name}") for name in DRAWER_NAMES]

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(CHEST_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(CHEST_XY_RANGE)
        yaw = CHEST_YAW + (2 * torch.rand(b) - 1) * CHEST_YAW_RANGE
        self.chest.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw)))
        self.chest.set_qpos(torch.zeros(b, len(DRAWER_NAMES)))
        self.chest.set_qvel(torch.zeros(b, len(DRAWER_NAMES)))

    def drawer_openings(self) -> torch.Tensor:
        """How far each drawer is pulled out, (num_envs, 3) in metres: bottom, middle, top."""
        return self.chest.get_qpos()[:, self.drawer_dofs]

    def evaluate(self):
        opening = self.drawer_openings().gather(1, self.variation[:, None])[:, 0]
        return dict(success=opening > SUCCESS_OPENING, opening=opening)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        chest = np_pose(self.chest, env_index)
        boxes = [Box(f"shell_{i}", half, chest * sapien.Pose(p=c)) for i, (half, c) in enumerate(shell_boxes())]
        leg_half = (LEG_RADIUS, LEG_RADIUS, LEG_LENGTH / 2)
        for i, xy in enumerate(leg_positions()):
            boxes.append(Box(f"leg_{i}", leg_half, chest * sapien.Pose(p=[*xy, LEG_LENGTH / 2])))
        handle_half, handle_center = handle_box()
        for name, link in zip(DRAWER_NAMES, self.drawers, strict=True):
            drawer = np_pose(link, env_index)
            for i, (half, c) in enumerate(drawer_boxes()):
                boxes.append(Box(f"drawer_{name}_{i}", half, drawer * sapien.Pose(p=c)))
            boxes.append(Box(f"handle_{name}", handle_half, drawer * sapien.Pose(p=handle_center)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen drawer (index), its handle bar's centre as a pose with the chest's yaw, the unit pull
        direction (out of the drawer front) and the chest's pose, all in the world frame, for env 0."""
        k = int(self.variation[0])
        drawer = np_pose(self.drawers[k])
        handle = drawer * sapien.Pose(p=HANDLE_IN_DRAWER)
        pull = drawer.to_transformation_matrix()[:3, 1]
        return dict(drawer=k, handle=handle, pull_direction=pull, chest=np_pose(self.chest))


def handle_grasp_quat(pull: np.ndarray, flip: bool = False) -> np.ndarray:
    """TCP quaternion (wxyz) approaching the handle against ``pull`` (horizontal) with the fingers closing
    vertically, one above and one below the bar (RLBench's (90, 0, 0) turned with the chest); ``flip`` gives the
    same grasp turned 180 degrees about the approach axis."""
    z = -np.asarray(pull, dtype=np.float64) / np.linalg.norm(pull)
    y = np.array([0.0, 0.0, -1.0 if flip else 1.0])
    mat = np.eye(4)
    mat[:3, :3] = np.stack([np.cross(y, z), y, z], 1)
    return sapien.Pose(mat).q


class Move(NamedTuple):
    """One solver move: a TCP pose, planned with or without the obstacles, as a straight TCP line or not."""

    label: str
    pose: sapien.Pose
    collision: bool = True
    linear: bool = False


def drawer_moves(env: OpenDrawerEnv, flip: bool, pull_distance: float = PULL_DISTANCE) -> list[Move]:
    """The solver's moves for one of the two grasp flips: ready, pre-grasp, grasp and a pull of
    ``pull_distance`` metres."""
    state = env.task_state()
    handle, pull = state["handle"].p, state["pull_direction"]
    q = handle_grasp_quat(pull, flip)
    # Turn the fingers' closing axis while the hand still points down: a straight motion from the rest pose
    # to the horizontal pre-grasp spreads that turn over the forearm and wrist joints and ends near the joint
    # limits that the pull then runs into.
    pointing_down = sapien.Pose(q=q) * sapien.Pose(q=[math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4), 0.0])
    return [
        Move("ready", sapien.Pose(env.agent.tcp.pose.p[0].cpu().numpy(), pointing_down.q)),
        Move("pre_grasp", sapien.Pose(handle + PRE_GRASP_OFFSET * pull, q)),
        Move("grasp", sapien.Pose(handle, q), collision=False, linear=True),
        Move("pull", sapien.Pose(handle + pull_distance * pull, q), collision=False, linear=True),
    ]


def straight_line_feasible(planner: MotionPlanner, qpos: np.ndarray, moves: list[Move]) -> bool:
    """Whether every move can be made as a straight TCP line, each from where the previous one ends."""
    q = np.asarray(qpos, dtype=np.float64)
    for move in moves:
        result = planner.plan(q, move.pose, collision=move.collision, linear=True)
        if not result.success:
            return False
        q = np.concatenate([result.path[-1], q[result.path.shape[1] :]])
    return True


@register_solver("ManiLong-OpenDrawer-v1")
def solve_open_drawer(env: OpenDrawerEnv, ex) -> None:
    """RLBench's waypoints: pre-grasp 8.7 cm in front of the handle, onto the handle and close, pull 0.237 m
    straight out (linear, ignoring collisions), open. Of the two grasp flips it takes the first whose moves can
    all be straight TCP lines, so that the arm does not take an arbitrary RRT-Connect path near or holding the
    drawer when straight ones exist."""
    candidates = [drawer_moves(env, flip) for flip in (False, True)]
    moves = next((m for m in candidates if straight_line_feasible(ex.planner, ex.qpos(), m)), candidates[0])
    for move in moves:
        ex.move(move.pose, collision=move.collision, linear=move.linear, label=move.label)
        if move.label == "grasp":
            ex.close_gripper(label="close")
    ex.open_gripper(label="release")
