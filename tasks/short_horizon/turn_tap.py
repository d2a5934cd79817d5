"""ManiLong-TurnTap-v1: turn the chosen handle of a two-handle tap by more than 90 degrees (RLBench ``turn_tap``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.tap import (
    HANDLE_NAMES,
    body_boxes,
    build_tap,
    handle_box,
    spoke_directions,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_quat
from manilong_ms.tasks.skills import Move, feasible, turned_about

TAP_XY = (0.15, 0.0)
TAP_XY_RANGE = (0.03, 0.08)  # half widths of the uniform tap position
TAP_YAW_RANGE = math.pi / 8
SUCCESS_ANGLE = 1.57  # RLBench: JointCondition(chosen joint, 1.57)
GRASP_RADIUS = 0.02  # TCP on a spoke this far out from the axis: the finger pads (17.5 mm wide) cover 11-29 mm
PRE_GRASP_OFFSET = 0.08  # in front of the spoke, along the handle's axis
TURN_ANGLE = math.radians(115)  # commanded; the success threshold is 90 degrees
TURN_SEGMENTS = 4  # straight TCP lines along the arc: 29 degrees each, 0.6 mm off the 2 cm circle
RETREAT = 0.08


@register_task("ManiLong-TurnTap-v1", max_episode_steps=500)
class TurnTapEnv(ManiLongEnv):
    """
    **Task Description:**
    A two-handle tap stands on the table, its cross-shaped handles on the left and right of its column facing the
    robot. Grip a spoke of the chosen handle and turn the handle by more than 90 degrees about its axis
    (3 physical interactions: pre-grasp, grasp, turn).

    RLBench's model is missing; the tap follows the spec's estimates: a 30 cm column with an arched spout, two
    crosses 6 cm across (0.8 cm square spokes) 17 cm apart, 18 cm above the table. Their axes are horizontal and
    point at the robot (RLBench's direction is unknown): the xArm7 then approaches along the axis with a
    horizontal hand and turns the handle mostly with its last joint, whose range is +-2 pi; axes along the line
    between the handles would need the wrist to pitch by more than 90 degrees beside the column. The handles are
    18 cm up so that the hand (20 cm across) clears the table while it rolls.

    **Randomizations:**
    - variation 0 turns the left handle (the robot's left, +y), variation 1 the right one;
    - the tap's column stands uniformly in x in [0.12, 0.18], y in [-0.08, 0.08], its front turned to the robot
      (yaw 0) +- pi/8. RLBench allows any yaw; the xArm7 (base at (-0.45, 0, 0)) reaches a handle with a
      horizontal hand only from the front, and no farther out than about 0.6 m;
    - both handles start at 0 and at rest.

    **Success Conditions:**
    - the chosen handle's revolute joint is turned more than 1.57 rad in either direction (RLBench's
      ``JointCondition(joint, 1.57)``; the joints start at 0).
    """

    level = "SH"
    num_interactions = 3
    variation_names = HANDLE_NAMES

    def _load_task(self, options: dict):
        self.tap = build_tap(self.scene, "tap", sapien.Pose(p=[*TAP_XY, 0.0]))
        self.handles = [self.tap.links_map[f"{name}_handle"] for name in HANDLE_NAMES]
        joint_names = [joint.name for joint in self.tap.active_joints]
        self.handle_dofs = [joint_names.index(f"{name}_joint") for name in HANDLE_NAMES]
        spokes = torch.tensor(spoke_directions(), dtype=torch.float32, device=self.device)
        self.spoke_grasp_points = GRASP_RADIUS * spokes

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(TAP_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(TAP_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * TAP_YAW_RANGE
        self.tap.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw)))
        self.tap.set_qpos(torch.zeros(b, len(HANDLE_NAMES)))
        self.tap.set_qvel(torch.zeros(b, len(HANDLE_NAMES)))

    def handle_angles(self) -> torch.Tensor:
        """How far each handle is turned, (num_envs, 2) in radians: left, right."""
        return self.tap.get_qpos()[:, self.handle_dofs]

    def chosen_angle(self) -> torch.Tensor:
        """How far every env's chosen handle is turned from its start, either way, (num_envs,) in radians."""
        return self.handle_angles().gather(1, self.variation[:, None])[:, 0].abs()

    def evaluate(self):
        turned = self.chosen_angle()
        return dict(success=turned > SUCCESS_ANGLE, turned=turned)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the chosen handle is gripped, 1 gripped, 2 turned past half the threshold, 3 turned past it;
        the distance is the TCP's to the nearest spoke grasp point before the grip, the spoke's remaining arc
        (at the grasp radius) after."""
        turned = self.chosen_angle()
        chosen = self.variation[:, None]
        poses = torch.stack([h.pose.raw_pose for h in self.handles], 1)
        raw = poses.gather(1, chosen[:, :, None].expand(-1, 1, 7))[:, 0]
        points = quaternion_apply(raw[:, None, 3:], self.spoke_grasp_points[None]) + raw[:, None, :3]
        reach = torch.linalg.norm(points - self.agent.tcp.pose.p[:, None], dim=-1).min(1).values
        gripped = self.agent.grasped(self.handles).gather(1, chosen)[:, 0] | (turned > 0.1)
        stages = torch.where(
            turned > SUCCESS_ANGLE,
            3.0,
            torch.where(turned > SUCCESS_ANGLE / 2, 2.0, torch.where(gripped, 1.0, 0.0)),
        )
        arc = (SUCCESS_ANGLE - turned).clamp(min=0.0) * GRASP_RADIUS
        return stages, torch.where(gripped, arc, reach)

    def _turn_env0(self, chosen: bool, angle: float) -> None:
        """Sets env 0's chosen handle (or the other one) to ``angle``, the other envs as they are."""
        k = int(self.variation[0]) if chosen else 1 - int(self.variation[0])
        qpos = self.tap.get_qpos().clone()
        qpos[0, self.handle_dofs[k]] = angle
        self.tap.set_qpos(qpos)

    def near_misses(self) -> list[NearMiss]:
        def turn(chosen: bool, degrees: float):
            return lambda env: env._turn_env0(chosen, math.radians(degrees))

        return [
            NearMiss("chosen handle turned +100 deg", turn(True, 100), True),
            NearMiss("chosen handle turned -100 deg", turn(True, -100), True),
            NearMiss("chosen handle turned 80 deg", turn(True, 80), False),
            NearMiss("chosen handle turned -80 deg", turn(True, -80), False),
            NearMiss("other handle turned 100 deg", turn(False, 100), False),
        ]

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        tap = np_pose(self.tap, env_index)
        boxes = [Box(f"tap_{i}", half, tap * pose) for i, (half, pose) in enumerate(body_boxes())]
        half, center = handle_box()
        for name, link in zip(HANDLE_NAMES, self.handles, strict=True):
            boxes.append(Box(f"{name}_handle", half, np_pose(link, env_index) * sapien.Pose(p=center)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen handle (index), its link pose (origin at the cross's centre, x along the joint axis into
        the tap), the unit axis and the tap's pose, all in the world frame, for env 0."""
        k = int(self.variation[0])
        handle = np_pose(self.handles[k])
        axis = handle.to_transformation_matrix()[:3, 0]
        return dict(handle=k, handle_pose=handle, axis=axis, tap=np_pose(self.tap))


def spoke_grasp(handle: sapien.Pose, flip: bool = False) -> sapien.Pose:
    """The TCP pinching the handle's most upward spoke ``GRASP_RADIUS`` out from the axis: approaching along the
    axis, the fingers closing across the spoke (tangentially, so that turning pushes the spoke with a finger's
    face); ``flip`` gives the same grasp turned 180 degrees about the approach axis."""
    rot = handle.to_transformation_matrix()[:3, :3]
    spokes = spoke_directions() @ rot.T
    spoke = spokes[np.argmax(spokes[:, 2])]
    z = rot[:, 0]
    y = np.cross(z, spoke) * (-1.0 if flip else 1.0)
    mat = np.eye(4)
    mat[:3, :3] = np.stack([np.cross(y, z), y, z], 1)
    mat[:3, 3] = handle.p + GRASP_RADIUS * spoke
    return sapien.Pose(mat)


def tap_moves(env: TurnTapEnv, flip: bool, outward: bool) -> list[Move]:
    """The solver's moves for one grasp flip and turning direction: pre-grasp, grasp, the turn's segments and the
    retreat (the gripper closes after "grasp" and opens before "retreat"). ``outward`` turns the gripped spoke
    away from the column first."""
    state = env.task_state()
    handle, axis = state["handle_pose"], state["axis"]
    grasp = spoke_grasp(handle, flip)
    away = np.dot(np.cross(axis, grasp.p - handle.p), handle.p - state["tap"].p) > 0
    angle = TURN_ANGLE if away == outward else -TURN_ANGLE
    turn = [turned_about(grasp, handle.p, axis, angle * i / TURN_SEGMENTS) for i in range(1, TURN_SEGMENTS + 1)]
    return [
        Move("pre_grasp", sapien.Pose(grasp.p - PRE_GRASP_OFFSET * axis, grasp.q), linear=True),
        Move("grasp", grasp, collision=False, linear=True),
        *(Move(f"turn_{i}", pose, collision=False, linear=True) for i, pose in enumerate(turn)),
        Move("retreat", sapien.Pose(turn[-1].p - RETREAT * axis, turn[-1].q), collision=False, linear=True),
    ]


@register_solver("ManiLong-TurnTap-v1")
def solve_turn_tap(env: TurnTapEnv, ex) -> None:
    """RLBench's demo as waypoints: in front of the chosen handle, onto its upward spoke along the axis and
    close, turn the wrist about the handle's axis by 115 degrees (a few straight TCP lines along the arc), open,
    back off along the axis. Of the two grasp flips and two turning directions it takes the first whose moves can
    all be straight lines or screw motions, turning the spoke away from the column where it can (the other way
    the hand's top end rises into the spout's nozzle), so that the arm takes no arbitrary RRT-Connect path where
    it need not."""
    candidates = [tap_moves(env, flip, outward) for outward in (True, False) for flip in (False, True)]
    moves = next((m for m in candidates if feasible(ex.planner, ex.qpos(), m, straight=True)), None)
    if moves is None:  # no straight approach from the rest pose: let the pre-grasp be planned freely
        moves = [candidates[0][0]._replace(linear=False), *candidates[0][1:]]
    for move in moves:
        if move.label == "retreat":
            ex.open_gripper(label="release")
        ex.move(move.pose, collision=move.collision, linear=move.linear, label=move.label)
        if move.label == "grasp":
            ex.close_gripper(label="close")


# a generic helper (a candidate for tasks/skills.py)
