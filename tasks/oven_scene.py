"""The oven scene shared by TakeTrayOutOfOven and PutTrayInOven: the oven with its door and rack, the baking tray,
the success volume, planning boxes and task state (``OvenEnv``), and the solver moves on them (open the door,
grasp the tray by its near edge)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import sapien
import torch
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.oven import (
    DOOR_SIZE,
    FRONT_X,
    HANDLE_HEIGHT,
    HANDLE_IN_DOOR,
    HINGE,
    RACK_TOP,
    RIM,
    SUCCESS_CENTER,
    SUCCESS_HALF,
    TRAY_SIZE,
    body_boxes,
    build_oven,
    build_tray,
    door_boxes,
    rack_boxes,
    tray_boxes,
    tray_sample_points,
)
from manilong_ms.tasks.base import ManiLongEnv, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest, set_joints_at_rest
from manilong_ms.tasks.front_door import PRE_GRASP, door_progress, open_front_door
from manilong_ms.tasks.grasps import level_grasps
from manilong_ms.tasks.sampling import yaw_quat
from manilong_ms.tasks.skills import Move, choose_feasible, straight

OVEN_XY = (0.33, 0.0)
OVEN_XY_RANGE = (0.02, 0.05)  # half widths of the uniform oven position
OVEN_YAW_RANGE = math.pi / 8
NOMINAL_OVEN = sapien.Pose(p=[*OVEN_XY, 0.0])
PUSH_RADIUS = 0.335  # the solver pushes the door 1.5 cm from its top edge (to ``PUSH_ANGLE``)
EDGE_GRIP = 0.01  # the TCP this far in from the tray's near edge: the pads hold the rim and the floor under it
GRIP_Z = RIM[1] / 2  # TCP above the tray floor's mid-plane: the middle of the 1.5 cm floor and rim
TRAY_HALF_DEPTH = TRAY_SIZE[0] / 2
TRAY_IN_X = FRONT_X + 0.024 + TRAY_HALF_DEPTH
"""Oven-frame x of the tray's centre on the rack (RLBench's: its near edge 2.4 cm behind the front face, 4.6 cm
out over the rack's front edge, where the lower finger gets under it)."""
TRAY_ON_RACK_Z = RACK_TOP + TRAY_SIZE[2] / 2


class OvenEnv(ManiLongEnv):
    """The oven (``build_oven``) and the baking tray (``build_tray``) on the table: the tray's overlap with the rack
    volume, the door's angle, planning boxes and task state. The base of the two oven tasks, not a task itself.

    **Layout.** RLBench stands the oven with its front 0.74 m from the Panda's base. The xArm7's base stands 0.45 m
    behind the workspace centre (RLBench's Panda 0.52 m); the oven's centre is at x 0.33 +- 0.02, y +- 0.05, the
    front face 0.56 m from the base axis: the handle, the tray's edge on the rack and on the oven top are then
    reached with a level or downward-tilted hand and straight TCP moves. The back of the 0.43 m deep oven
    overhangs the table's far edge (x 0.55) by 0-11 cm, most at the largest yaws (the body is a fixed root, like
    a built-in appliance). Its yaw is uniform in +- pi/8 (RLBench: +- pi/4 about the model's own), the door facing
    the robot; the solver's moves were checked within that range only (20 of 20 seeds each task).
    """

    level = "LH-1"
    num_interactions = 6
    symmetries = {"tray": 2}
    hidden_at_reset = ("oven_rack",)

    @property
    def _default_human_render_camera_configs(self):
        # Over the robot's left shoulder at the oven's front: the base's view (from beyond the workspace, on the
        # robot's left) looks at the oven's back, which hides the door, the rack and the tray.
        pose = sapien_utils.look_at([-0.45, 0.8, 0.85], [0.15, -0.05, 0.25])
        return CameraConfig("render", pose, 512, 512, np.deg2rad(50), 0.01, 10)

    def _load_task(self, options: dict):
        self.oven = build_oven(self.scene, "oven", NOMINAL_OVEN)
        self.door = self.oven.links_map["oven_door"]
        self.rack = self.oven.links_map["oven_rack"]
        names = [joint.name for joint in self.oven.active_joints]
        self.door_dof, self.rack_dof = names.index("oven_door_joint"), names.index("oven_rack_joint")
        self.tray = build_tray(self.scene, "tray")
        self.tray_points = torch.tensor(tray_sample_points(), dtype=torch.float32, device=self.device)

    def _place_oven(self, b: int) -> Pose:
        """Puts the oven of the ``b`` envs being reset at a sampled pose, door closed and rack in, at rest."""
        xy = torch.tensor(OVEN_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(OVEN_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * OVEN_YAW_RANGE
        pose = Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw))
        self.oven.set_pose(pose)
        self.oven.set_qpos(torch.zeros(b, 2))
        self.oven.set_qvel(torch.zeros(b, 2))
        return pose

    def _set_tray(self, oven: Pose, local: torch.Tensor) -> None:
        """Puts the trays of the envs being reset at rest at ``local`` (b, 3) in the oven frame, edges aligned."""
        self.tray.set_pose(oven * Pose.create_from_pq(local))
        self.tray.set_linear_velocity(torch.zeros(len(local), 3))
        self.tray.set_angular_velocity(torch.zeros(len(local), 3))

    # ------------------------------------------------------------------------------------------- state
    def door_angle(self) -> torch.Tensor:
        """How far the door is open, (num_envs,) in radians: 0 closed, pi/2 lying flat."""
        return self.oven.get_qpos()[:, self.door_dof]

    def tray_world_points(self) -> torch.Tensor:
        return points_to_world(self.tray.pose, self.tray_points)

    def tray_in_rack(self) -> torch.Tensor:
        """Whether any of the tray's surface points lies in RLBench's rack volume (a 0.30 x 0.50 x 0.02 m box on
        the rack plate, moving with the rack), (num_envs,)."""
        local = points_in_frame(self.rack.pose, self.tray_world_points())
        rel = local - torch.tensor(SUCCESS_CENTER, device=local.device)
        return (rel.abs() <= torch.tensor(SUCCESS_HALF, device=local.device)).all(-1).any(-1)

    def tray_behind_front(self) -> torch.Tensor:
        """Whether every surface point of the tray lies behind the oven's front face (the door could close),
        (num_envs,)."""
        return (points_in_frame(self.oven.pose, self.tray_world_points())[..., 0] >= FRONT_X).all(-1)

    def tray_grasped(self) -> torch.Tensor:
        return self.agent.is_grasping(self.tray)

    def handle_position(self) -> torch.Tensor:
        return (self.door.pose * Pose.create_from_pq(torch.tensor([HANDLE_IN_DOOR], device=self.device))).p

    def tray_edge_point(self) -> torch.Tensor:
        """Where the TCP grasps the tray, (num_envs, 3): the middle of its edge facing the oven's front."""
        front = torch.tensor([[-1.0, 0.0, 0.0]], device=self.device).expand(self.num_envs, -1)
        toward_front = points_in_frame(self.tray.pose, quaternion_apply(self.oven.pose.q, front))
        side = torch.where(toward_front[:, :1] < 0, -1.0, 1.0)
        grip = torch.cat(
            [side * (TRAY_HALF_DEPTH - EDGE_GRIP), torch.zeros_like(side), torch.full_like(side, GRIP_Z)], -1
        )
        return (self.tray.pose * Pose.create_from_pq(grip)).p

    def _door_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Stages 0..3 of opening the door and the distance (``door_progress``)."""
        to_handle = torch.linalg.norm(self.agent.tcp.pose.p - self.handle_position(), dim=-1)
        return door_progress(self.door_angle(), self.agent.is_grasping(self.door), to_handle, HANDLE_HEIGHT)

    def _door_then_tray_progress(
        self, target: torch.Tensor, at_goal: torch.Tensor, success: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The door's stages 0..3, then 3 before the tray is grasped (the TCP to its edge), 4 held (the tray's
        centre to ``target``), 5 held and ``at_goal``, 6 ``success`` (0)."""
        door_stages, door_distance = self._door_progress()
        held = self.tray_grasped()
        to_edge = torch.linalg.norm(self.agent.tcp.pose.p - self.tray_edge_point(), dim=-1)
        to_target = torch.linalg.norm(self.tray.pose.p - target, dim=-1)
        tray_stages = 3.0 + torch.where(held, torch.where(at_goal, 2.0, 1.0), 0.0)
        opened = door_stages >= 3
        stages = torch.where(success, 6.0, torch.where(opened, tray_stages, door_stages))
        distance = torch.where(opened, torch.where(held, to_target, to_edge), door_distance)
        return stages, torch.where(success, 0.0, distance)

    def oven_point(self, local) -> torch.Tensor:
        """An oven-frame point in every env's world frame, (num_envs, 3)."""
        p = torch.tensor([list(local)], dtype=torch.float32, device=self.device)
        return (self.oven.pose * Pose.create_from_pq(p)).p

    # ------------------------------------------------------------------------------------------- edits
    def _set_joints(self, door: float, rack: float = 0.0) -> None:
        """Env 0's door at ``door`` rad and rack out ``rack`` m, at rest; the other envs unchanged."""
        set_joints_at_rest(self.oven, {self.door_dof: door, self.rack_dof: rack})

    def _put_tray(self, local_p, local_q=(1.0, 0.0, 0.0, 0.0), frame=None) -> None:
        """Env 0's tray at rest at (``local_p``, ``local_q``) in the oven frame (or the rack's: ``frame``)."""
        put_at_rest(self.tray, self.oven if frame is None else frame, local_p, local_q)

    def _hold_tray(self, local_p) -> None:
        """Env 0's tray at ``local_p`` (oven frame) with the door open, held by the gripper at its near edge where
        the solver's grasp holds it (``hold_in_gripper``: the arm put there by inverse kinematics, clear of the
        oven, and the fingers closed on the tray; a probe of "nothing grasped")."""
        self._set_joints(math.pi / 2)
        self._put_tray(local_p)
        grasp = tray_grasps(self, np_pose(self.oven), float(local_p[1]))[0]
        hold_in_gripper(
            self, [grasp], lambda: self._put_tray(local_p), lambda box: box.name.startswith("tray"), "the tray grasp"
        )

    # ------------------------------------------------------------------------------------------- planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        oven = np_pose(self.oven, env_index)
        boxes = [Box(f"oven_{part}", half, oven * sapien.Pose(p=c)) for part, half, c in body_boxes()]
        door = np_pose(self.door, env_index)
        boxes += [
            Box(f"door_{i}_{part}", half, door * sapien.Pose(p=c)) for i, (part, half, c) in enumerate(door_boxes())
        ]
        rack = np_pose(self.rack, env_index)
        boxes += [Box(f"rack_{part}", half, rack * sapien.Pose(p=c)) for part, half, c in rack_boxes()]
        tray = np_pose(self.tray, env_index)
        boxes += [
            Box(f"tray_{i}", half, tray * sapien.Pose(p=c), part_of=self.tray.name)
            for i, (half, c) in enumerate(tray_boxes())
        ]
        return super().planning_obstacles(env_index) + boxes

    def door_obstacles(self) -> tuple[str, ...]:
        return tuple(f"door_{i}_{part}" for i, (part, _, _) in enumerate(door_boxes()))

    def tray_obstacles(self) -> tuple[str, ...]:
        return tuple(f"tray_{i}" for i in range(len(tray_boxes())))

    def task_state(self) -> dict:
        """Env 0's oven pose, door angle, hinge point and axis (world), handle centre, and the tray's pose."""
        oven = np_pose(self.oven)
        rot = oven.to_transformation_matrix()[:3, :3]
        return dict(
            oven=oven,
            door_angle=float(self.door_angle()[0]),
            hinge=(oven * sapien.Pose(p=list(HINGE))).p,
            hinge_axis=-rot[:, 1],
            into=rot[:, 0],
            handle=(np_pose(self.door) * sapien.Pose(p=list(HANDLE_IN_DOOR))).p,
            tray=np_pose(self.tray),
        )


# ------------------------------------------------------------------------------------------------ solver moves
def tray_grasps(env: OvenEnv, oven: sapien.Pose, y: float | None = None) -> list[sapien.Pose]:
    """The level grasps of the tray's near edge (the edge nearer the oven's front), approaching along the oven's
    +x; ``y``: at that oven-frame y instead of the edge's middle."""
    tray = np_pose(env.tray)
    local = oven.inv() * tray
    edge = oven * sapien.Pose(
        p=[local.p[0] - TRAY_HALF_DEPTH + EDGE_GRIP, local.p[1] if y is None else y, local.p[2] + GRIP_Z]
    )
    return level_grasps(edge.p, oven.to_transformation_matrix()[:3, 0])


def open_the_door(env: OvenEnv, ex) -> None:
    """RLBench's waypoints 0-4 and the push to lying flat (``open_front_door``)."""
    open_front_door(env, ex, np_pose(env.oven), HINGE, DOOR_SIZE[0], PUSH_RADIUS)


def grasp_tray(env: OvenEnv, ex, then: Callable[[sapien.Pose], list[sapien.Pose]]) -> None:
    """In front of the tray's near edge, straight onto it and close (RLBench's wp5-6 / wp5). Of the grasp's two
    flips it takes the first from which the approach and the solver's carry (``then(grasp)``: the TCP poses that
    follow, straight lines holding the tray) are all straight TCP lines or screw motions clear of the oven, its
    door and the table; the approach is planned freely only where neither is."""
    oven = np_pose(env.oven)
    into = oven.to_transformation_matrix()[:3, 0]
    tray = env.tray_obstacles()
    candidates = []
    for grasp in tray_grasps(env, oven):
        pre = sapien.Pose(grasp.p - PRE_GRASP * into, grasp.q)
        # checked against the oven, its door and the table (an elbow low over the opened door can meet it)
        carry = [Move(f"carry_{i}", pose, linear=True, ignore=tray) for i, pose in enumerate(then(grasp))]
        candidates.append([Move("above_tray", pre), Move("grasp_tray", grasp, linear=True, ignore=tray), *carry])
    k, straight_lines = choose_feasible(ex, candidates)
    pre, grasp = candidates[k][:2]
    ex.move(pre.pose, linear=straight_lines, label=pre.label)
    straight(ex, grasp.pose, label=grasp.label, ignore=tray)
    ex.close_gripper(label="close_tray")
