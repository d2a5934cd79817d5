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

from manilong_ms.agents.planner import Box, MotionPlanner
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
from manilong_ms.tasks.sampling import yaw_quat
from manilong_ms.tasks.skills import Move, choose_feasible, open_bottom_hinged_door, side_grasp_quat, straight

OVEN_XY = (0.33, 0.0)
OVEN_XY_RANGE = (0.02, 0.05)  # half widths of the uniform oven position
OVEN_YAW_RANGE = math.pi / 8
NOMINAL_OVEN = sapien.Pose(p=[*OVEN_XY, 0.0])
DOOR_OPENED = math.radians(80)
"""The door counts as opened (stage_progress, near misses) past this angle; the solver opens it to 90 degrees."""
DOOR_PULL = math.radians(30)
"""How far the solver swings the door holding its handle; it pushes it the rest of the way from above."""
PUSH_RADIUS = 0.335  # the solver pushes the door 1.5 cm from its top edge ...
PUSH_ANGLE = math.radians(88)  # ... to here (the door stops at 90 degrees)
FINGERTIP = 0.0095  # the closed fingertips reach this far past the TCP
HANDLE_TILTS = tuple(math.radians(a) for a in (40, 55, 25))
"""The hand grips the handle pointing this far down from level, the first of these whose moves are all straight."""
PRE_GRASP = 0.08  # in front of the handle and the tray's edge, along the approach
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
        """Stages 0..3 of opening the door and the distance: 0 before the handle is held (the TCP to the handle),
        1 held (the arc left to ``DOOR_OPENED`` at the handle's radius), 2 past ``DOOR_PULL`` (held or not: the
        rest is pushed), 3 past ``DOOR_OPENED`` (0)."""
        angle = self.door_angle()
        held = self.agent.is_grasping(self.door)
        to_handle = torch.linalg.norm(self.agent.tcp.pose.p - self.handle_position(), dim=-1)
        arc = (DOOR_OPENED - angle).clamp(min=0.0) * HANDLE_HEIGHT
        opened, pulled = angle >= DOOR_OPENED, angle >= DOOR_PULL - 0.05
        stages = torch.where(opened, 3.0, torch.where(pulled, 2.0, torch.where(held, 1.0, 0.0)))
        return stages, torch.where(opened, 0.0, torch.where(pulled | held, arc, to_handle))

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
        qpos, qvel = self.oven.get_qpos().clone(), self.oven.get_qvel().clone()
        qpos[0, self.door_dof], qpos[0, self.rack_dof], qvel[0] = door, rack, 0.0
        self.oven.set_qpos(qpos)
        self.oven.set_qvel(qvel)

    def _put_tray(self, local_p, local_q=(1.0, 0.0, 0.0, 0.0), frame=None) -> None:
        """Env 0's tray at rest at (``local_p``, ``local_q``) in the oven frame (or the rack's: ``frame``)."""
        frame = self.oven if frame is None else frame
        local = Pose.create_from_pq(torch.tensor([list(local_p)]), torch.tensor([list(local_q)])).to(self.device)
        raw = self.tray.pose.raw_pose.clone()
        raw[0] = (frame.pose[0] * local).raw_pose[0]
        self.tray.set_pose(Pose.create(raw))
        linear, angular = self.tray.linear_velocity.clone(), self.tray.angular_velocity.clone()
        linear[0], angular[0] = 0.0, 0.0
        self.tray.set_linear_velocity(linear)
        self.tray.set_angular_velocity(angular)

    def _hold_tray(self, local_p) -> None:
        """Env 0's tray at ``local_p`` (oven frame) with the door open, held by the gripper at its near edge: the
        arm is put where the solver's grasp puts it (inverse kinematics, clear of the oven), the tray between the
        open fingers, and the fingers' drives closed on it for a few physics steps (a probe of "nothing grasped";
        on the CPU, where env 0 is the only env)."""
        self._set_joints(math.pi / 2)
        self._put_tray(local_p)
        grasp = tray_grasps(self, np_pose(self.oven), float(local_p[1]))[0]
        planner = MotionPlanner.for_env(self)
        planner.set_obstacles([box for box in self.planning_obstacles() if not box.name.startswith("tray")])
        qpos = self.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)
        goal = planner.planner.transform_goal_to_wrt_base(np.hstack([grasp.p, grasp.q]))
        status, solutions = planner.planner.IK(goal, qpos, n_init_qpos=40)
        if status != "Success":
            raise RuntimeError(f"no IK solution for the tray grasp: {status}")
        q = self.agent.robot.get_qpos().clone()
        q[0, :7] = torch.as_tensor(solutions[0][:7], dtype=q.dtype)
        self.agent.robot.set_qpos(q)
        self.agent.robot.set_qvel(torch.zeros_like(q))
        closed = q.clone()
        closed[0, 7:] = 0.0
        self.agent.robot.set_joint_drive_targets(closed, joints=self.agent.robot.active_joints)
        for _ in range(30):
            self._put_tray(local_p)  # the tray waits in place while the fingers close on it
            self.scene.step()
        for _ in range(5):  # then it hangs in the fingers
            self.scene.step()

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
        boxes += [Box(f"tray_{i}", half, tray * sapien.Pose(p=c)) for i, (half, c) in enumerate(tray_boxes())]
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
def level_grasps(xyz, approach: np.ndarray) -> list[sapien.Pose]:
    """The level TCP poses at ``xyz`` moving along ``approach`` with the fingers closing vertically (one above and
    one below: a handle bar or the tray's edge), and the same turned half a turn about the approach."""
    return [sapien.Pose(list(xyz), side_grasp_quat(approach, [0.0, 0.0, up])) for up in (1.0, -1.0)]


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
    """RLBench's waypoints 0-4: in front of the handle, onto it and close, swing the door down along its arc
    (``DOOR_PULL``), open and back off; then press the door's inside down from above to lying flat. RLBench grips
    the handle level; here the hand points 25-55 degrees down at it (``HANDLE_TILTS``, see below)."""
    state = env.task_state()
    into, hinge, axis = state["into"], state["hinge"], state["hinge_axis"]
    # the round bar can be gripped from any side: from the front and above, the hand tilted down (about level
    # after the swing), the xArm7 swings it with straight TCP lines where a level grasp meets its wrist's
    # singularities and its own links
    grasps, pre = [], []
    for tilt in HANDLE_TILTS:
        approach = math.cos(tilt) * into - math.sin(tilt) * np.array([0.0, 0.0, 1.0])
        closing = math.sin(tilt) * into + math.cos(tilt) * np.array([0.0, 0.0, 1.0])
        for up in (1.0, -1.0):
            grasps.append(sapien.Pose(state["handle"], side_grasp_quat(approach, up * closing)))
            pre.append(sapien.Pose(grasps[-1].p - PRE_GRASP * approach, grasps[-1].q))
    # the push, door closed: the closed fingertips on the door's inside by its top edge, the hand pointing down
    # (held so along the arc: a hand square to the sloping door would point back at the robot's base)
    oven = state["oven"]
    inner = oven * sapien.Pose(p=[HINGE[0] + DOOR_SIZE[0] / 2 + FINGERTIP, 0.0, HINGE[2] + PUSH_RADIUS])
    push = sapien.Pose(inner.p, side_grasp_quat([0.0, 0.0, -1.0], oven.to_transformation_matrix()[:3, 1]))
    open_bottom_hinged_door(
        ex,
        grasps,
        pre,
        hinge,
        axis,
        DOOR_PULL,
        push,
        PUSH_ANGLE,
        "door",
        door_angle=lambda: float(env.door_angle()[0]),
        door=env.door_obstacles(),
        handle=tuple(name for name in env.door_obstacles() if name.endswith("handle")),
    )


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
