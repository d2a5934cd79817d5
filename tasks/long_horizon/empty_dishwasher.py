"""ManiLong-EmptyDishwasher-v1: open the dishwasher's door, take the plate out of its basket and put it down on the
table beside the dishwasher (RLBench ``empty_dishwasher``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.dishwasher import (
    DOOR_SIZE,
    FRONT_X,
    HANDLE_HEIGHT,
    HANDLE_IN_DOOR,
    HINGE,
    PLATE_RADIUS,
    PLATE_THICKNESS,
    PLATE_X,
    PLATE_Z,
    RACK_CENTER,
    SLOT_YS,
    SUCCESS_CENTER,
    SUCCESS_HALF,
    body_boxes,
    build_dishwasher,
    build_plate,
    door_boxes,
    plate_sample_points,
    rack_boxes,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest, set_joints_at_rest
from manilong_ms.tasks.front_door import PRE_GRASP, door_progress, open_front_door
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_quat
from manilong_ms.tasks.skills import (
    Move,
    choose_feasible,
    go,
    lift,
    pull_along,
    release_and_retreat,
    side_grasp_quat,
    straight,
    turned_about,
)

DISHWASHER_XY = (0.335, 0.0)
DISHWASHER_XY_RANGE = (0.02, 0.05)  # half widths of the uniform dishwasher position
DISHWASHER_YAW_RANGE = math.pi / 8
NOMINAL_DISHWASHER = sapien.Pose(p=[*DISHWASHER_XY, 0.0])
PUSH_RADIUS = DOOR_SIZE[2] - 0.013  # the solver pushes the door 1.3 cm from its top edge (to ``PUSH_ANGLE``)
PLATE_GRIP = 0.02  # the TCP this far below the plate's top (RLBench's wp11: 1.9 cm)
PLATE_PITCHES = tuple(math.radians(a) for a in (30, 40, 20))
"""The hand grips the plate's top rim pointing into the dishwasher this far down from level (RLBench's is
top-down, which puts the xArm7's wrist against the cavity's ceiling), the first whose moves are all straight."""
LIFT = 0.075  # up out of the slots, the plate's bottom over the basket's front rail
OUT_CLEAR = 0.03  # the plate's far rim this far in front of the door's outside before it is carried aside
PUT_X = FRONT_X - 0.16
PUT_Y = DOOR_SIZE[1] / 2 + PLATE_RADIUS + 0.04
"""Where the plate is put down (dishwasher frame, on the side nearer the robot: +y at positive yaw): on the table
beside the opened door, 4 cm clear of its edge."""
PUT_TILT = math.radians(60)
"""The plate is turned this far from upright about the dishwasher's x axis before it is let go over the table."""
DROP = 0.022  # the plate's lowest point this far above the table when it is let go (the lower finger 1 cm up)
ON_TABLE = PLATE_THICKNESS / 2


@register_task("ManiLong-EmptyDishwasher-v1", max_episode_steps=1500)
class EmptyDishwasherEnv(ManiLongEnv):
    """
    **Task Description:**
    A dishwasher stands on the table with its door closed; a plate stands in a slot of its basket. Open the door,
    take the plate out and put it down on the table beside the dishwasher (6 physical interactions: grasp the
    handle, swing the door down, press it flat; grasp the plate's rim, take it out of the basket, put it down).

    The dishwasher is RLBench's (``assets/dishwasher.py``): a 0.44 x 0.433 x 0.533 m body with an open front, a
    door hinged along its bottom edge 0.10 m up with a handle bar 0.39 m up, and a wire basket on a prismatic joint
    with slot bars holding the plate (13.8 cm across, 7 mm thick, 0.5 kg) upright. The door is a real revolute
    joint: the gripper holds the handle and swings it 30 degrees down along its arc, then (as RLBench's waypoints
    3-5 do) presses the door's inside down until it lies flat. The plate is held physically by its top rim.

    **Deviations from RLBench and why.** RLBench's demo also hooks the basket and pulls it out (waypoints 6-9)
    before it grasps the plate top-down and lifts it (wp10-12), three grasp-and-move interactions; the paper counts
    six physical interactions (LH-1). Here the basket stays in and the plate, in the basket's front slot row, is
    gripped where it stands: the hand reaches over the basket's front rail into the cavity pointing 20-40 degrees
    down (a top-down hand would put the xArm7's wrist against the cavity's ceiling), lifts the plate out of its
    slot and pulls it out of the front, and - because RLBench's demo ends holding it, which ``NothingGrasped``
    would not accept - puts it down on the table beside the opened door: turned 60 degrees towards lying flat and
    let go 2.2 cm above the table, where it settles on its face. The basket's front edge is 2 cm behind the front
    face (RLBench's 3.8 cm) and the plate's centre 10.5 cm behind it (RLBench's 14.5 cm): the xArm7 reaches less
    deep. The plate rests on two floor wires between a slot's bars (RLBench's mesh basket is not available). The
    handle bar stands 4.5 cm out from the door (the oven's; RLBench's about 1.5 cm), room for the fingers; the door
    has the oven's joint friction in place of RLBench's spring.

    **Randomizations:**
    - the dishwasher's pose: centre x 0.335 +- 0.02, y +- 0.05, the door facing the robot turned by up to +- pi/8
      (RLBench: +- pi/4 base rotation; the xArm7 reaches the plate inside the cavity only from the front, and the
      layout is the oven's: the xArm7's base stands at (-0.45, 0, 0), the front face 0.56 m from it; the back of
      the 0.44 m deep body overhangs the table's far edge (x 0.55) by up to 9 cm at the largest yaws, a fixed root
      like a built-in appliance); the solver's moves were checked within that range only;
    - the plate stands in one of the basket's five slots (y -0.10 .. 0.10; RLBench's stands in the one at -0.10);
    - the door starts closed and the basket fully in, at rest.

    **Success Conditions:**
    - no surface point of the plate (a polar grid at most 1 cm apart on both faces and rings round its rim) lies in
      RLBench's basket volume, a 0.30 x 0.35 x 0.05 m box from 0.137 to 0.187 m up that moves with the basket
      (RLBench's negated ``DetectedCondition``, which tests any overlap), and
    - the plate is not grasped (``NothingGrasped``: RLBench has none for this task; it is added here because the
      plate is put down), and it has not fallen off the table.
    """

    level = "LH-1"
    num_interactions = 6
    symmetries = {"plate": (0, "x")}  # a disc about its face normal
    hidden_at_reset = ("dishwasher_rack", "plate")

    @property
    def _default_human_render_camera_configs(self):
        # Over the robot's left shoulder at the dishwasher's front, as the oven tasks' view
        pose = sapien_utils.look_at([-0.45, 0.8, 0.85], [0.15, -0.05, 0.25])
        return CameraConfig("render", pose, 512, 512, np.deg2rad(50), 0.01, 10)

    def _load_task(self, options: dict):
        self.dishwasher = build_dishwasher(self.scene, "dishwasher", NOMINAL_DISHWASHER)
        self.door = self.dishwasher.links_map["dishwasher_door"]
        self.rack = self.dishwasher.links_map["dishwasher_rack"]
        names = [joint.name for joint in self.dishwasher.active_joints]
        self.door_dof = names.index("dishwasher_door_joint")
        self.rack_dof = names.index("dishwasher_rack_joint")
        self.plate = build_plate(self.scene, "plate")
        self.plate_points = torch.tensor(plate_sample_points(), dtype=torch.float32, device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(DISHWASHER_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(DISHWASHER_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * DISHWASHER_YAW_RANGE
        pose = Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw))
        self.dishwasher.set_pose(pose)
        self.dishwasher.set_qpos(torch.zeros(b, 2))
        self.dishwasher.set_qvel(torch.zeros(b, 2))
        slot = torch.tensor(SLOT_YS)[torch.randint(0, len(SLOT_YS), (b,))]
        local = torch.stack([torch.full((b,), PLATE_X), slot, torch.full((b,), PLATE_Z)], -1)
        upright = yaw_quat(torch.full((b,), math.pi / 2))  # the plate's axis (its local x) along the basket's y
        self.plate.set_pose(pose * Pose.create_from_pq(local, upright))
        self.plate.set_linear_velocity(torch.zeros(b, 3))
        self.plate.set_angular_velocity(torch.zeros(b, 3))

    # ------------------------------------------------------------------------------------------- state
    def door_angle(self) -> torch.Tensor:
        """How far the door is open, (num_envs,) in radians: 0 closed, pi/2 lying flat."""
        return self.dishwasher.get_qpos()[:, self.door_dof]

    def plate_world_points(self) -> torch.Tensor:
        return points_to_world(self.plate.pose, self.plate_points)

    def plate_in_rack(self) -> torch.Tensor:
        """Whether any of the plate's surface points lies in RLBench's basket volume (moving with the basket),
        (num_envs,)."""
        local = points_in_frame(self.rack.pose, self.plate_world_points())
        rel = local - torch.tensor(SUCCESS_CENTER, device=local.device)
        return (rel.abs() <= torch.tensor(SUCCESS_HALF, device=local.device)).all(-1).any(-1)

    def plate_grasped(self) -> torch.Tensor:
        return self.agent.is_grasping(self.plate)

    def evaluate(self):
        in_rack = self.plate_in_rack()
        out = ~in_rack & (self.plate.pose.p[:, 2] > self.FALLEN_Z)
        return dict(
            success=self.unless_grasped(out, self.plate_grasped),
            plate_in_rack=in_rack,
            door_angle=self.door_angle(),
        )

    def handle_position(self) -> torch.Tensor:
        return (self.door.pose * Pose.create_from_pq(torch.tensor([HANDLE_IN_DOOR], device=self.device))).p

    def plate_grip_point(self) -> torch.Tensor:
        """Where the TCP grips the plate, (num_envs, 3): ``PLATE_GRIP`` below its top, over its centre."""
        return self.plate.pose.p + torch.tensor([0.0, 0.0, PLATE_RADIUS - PLATE_GRIP], device=self.device)

    def dishwasher_point(self, local) -> torch.Tensor:
        """A dishwasher-frame point in every env's world frame, (num_envs, 3)."""
        p = torch.tensor([list(local)], dtype=torch.float32, device=self.device)
        return (self.dishwasher.pose * Pose.create_from_pq(p)).p

    def put_side(self) -> torch.Tensor:
        """+1 or -1 per env: the side (dishwasher-frame y) beside the door that is nearer the robot."""
        forward = quaternion_apply(self.dishwasher.pose.q, torch.tensor([[1.0, 0.0, 0.0]], device=self.device))
        return torch.where(forward[:, 1] >= 0, 1.0, -1.0)

    def put_point(self) -> torch.Tensor:
        """Where the solver puts the plate's centre down (world), (num_envs, 3)."""
        local = torch.zeros(self.num_envs, 3, device=self.device)
        local[:, 0], local[:, 1], local[:, 2] = PUT_X, self.put_side() * PUT_Y, ON_TABLE
        return (self.dishwasher.pose * Pose.create_from_pq(local)).p

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The door opened (stages 0..3: the handle held, swung past ``DOOR_PULL``, past ``DOOR_OPENED``), then the
        plate grasped (4), held out of the basket volume (5), and put down out of it (6). The distance: to the
        handle, the arc left at the handle's radius, the TCP to the plate's grip, the plate's centre to the
        basket volume's outside (up out of it), then to where the solver puts it down."""
        tcp = self.agent.tcp.pose.p
        to_handle = torch.linalg.norm(tcp - self.handle_position(), dim=-1)
        door_held = self.agent.is_grasping(self.door)
        door_stages, door_distance = door_progress(self.door_angle(), door_held, to_handle, HANDLE_HEIGHT)

        success = self.evaluate()["success"]
        held = self.plate_grasped()
        in_rack = self.plate_in_rack()
        to_grip = torch.linalg.norm(tcp - self.plate_grip_point(), dim=-1)
        rack_top = self.rack.pose.p[:, 2] + SUCCESS_CENTER[2] + SUCCESS_HALF[2]
        lowest = self.plate_world_points()[..., 2].min(-1).values
        up_out = (rack_top - lowest).clamp(min=0.0)
        to_put = torch.linalg.norm(self.plate.pose.p - self.put_point(), dim=-1)
        plate_stages = 3.0 + torch.where(held, torch.where(in_rack, 1.0, 2.0), 0.0)
        plate_distance = torch.where(held, torch.where(in_rack, up_out, to_put), to_grip)
        door_done = door_stages >= 3
        stages = torch.where(success, 6.0, torch.where(door_done, plate_stages, door_stages))
        distance = torch.where(door_done, plate_distance, door_distance)
        return stages, torch.where(success, 0.0, distance)

    # ------------------------------------------------------------------------------------------- edits
    def _set_joints(self, door: float, rack: float = 0.0) -> None:
        """Env 0's door at ``door`` rad and basket out ``rack`` m, at rest; the other envs unchanged."""
        set_joints_at_rest(self.dishwasher, {self.door_dof: door, self.rack_dof: rack})

    def _put_plate(self, local_p, local_q=None, frame=None) -> None:
        """Env 0's plate at rest at (``local_p``, ``local_q``; default upright, facing the dishwasher's +-y) in the
        dishwasher frame (or the rack's: ``frame``)."""
        if local_q is None:
            local_q = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
        put_at_rest(self.plate, self.dishwasher if frame is None else frame, local_p, local_q)

    def _hold_plate(self, local_p) -> None:
        """Env 0's plate upright at ``local_p`` (dishwasher frame) with the door open, held by the gripper at its
        top rim where the solver's grasp holds it (``hold_in_gripper``: the arm put there by inverse kinematics,
        clear of the dishwasher, and the fingers closed on the plate; a probe of "nothing grasped")."""
        self._set_joints(math.pi / 2)
        self._put_plate(local_p)
        grasp = plate_grasps(self, np_pose(self.dishwasher))[0]
        hold_in_gripper(
            self, [grasp], lambda: self._put_plate(local_p), lambda box: box.name == "plate", "the plate grasp"
        )

    def near_misses(self) -> list[NearMiss]:
        """With the door open: the plate lying on the table where the solver puts it down, or lying on the opened
        door (True); standing in its slot where it started, pulled half out of the basket (half of it still in the
        volume), lifted 3 cm out of its slot (still in the 5 cm volume), or held by the gripper over the table
        (False); and the door opened only 30 degrees with the plate still in its slot (False)."""
        flat = (math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4), 0.0)  # the plate's axis vertical
        rack_x = RACK_CENTER[0]
        in_slot = (PLATE_X, SLOT_YS[1], PLATE_Z)

        def put(local, q=None, door: float = math.pi / 2):
            def edit(env: EmptyDishwasherEnv) -> None:
                env._set_joints(door)
                env._put_plate(local, q)

            return edit

        def put_down(env: EmptyDishwasherEnv) -> None:
            env._set_joints(math.pi / 2)
            side = float(env.put_side()[0])
            env._put_plate((PUT_X, side * PUT_Y, ON_TABLE), flat)

        half_out = rack_x - SUCCESS_HALF[0]  # the plate's centre on the volume's front face
        door_top = HINGE[2] + DOOR_SIZE[0] / 2 + ON_TABLE
        return [
            NearMiss("plate_on_the_table_where_the_solver_puts_it", put_down, True),
            NearMiss("plate_lying_on_the_opened_door", put((FRONT_X - 0.2, 0.0, door_top), flat), True),
            NearMiss("plate_in_its_slot_where_it_started", put(in_slot), False),
            NearMiss(
                "plate_half_out_of_the_basket_half_in_its_volume", put((half_out, SLOT_YS[1], PLATE_Z + 0.03)), False
            ),
            NearMiss("plate_lifted_3cm_out_of_its_slot", put((PLATE_X, SLOT_YS[1], PLATE_Z + 0.03)), False),
            NearMiss("door_opened_only_30deg_plate_in_its_slot", put(in_slot, door=0.52), False),
            NearMiss(
                "plate_still_held_over_the_table",
                lambda e: e._hold_plate((PUT_X, float(e.put_side()[0]) * PUT_Y, PLATE_RADIUS + 0.03)),
                False,
            ),
        ]

    # ------------------------------------------------------------------------------------------- planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        dishwasher = np_pose(self.dishwasher, env_index)
        boxes = [Box(f"dishwasher_{part}", half, dishwasher * sapien.Pose(p=c)) for part, half, c in body_boxes()]
        door = np_pose(self.door, env_index)
        boxes += [
            Box(f"door_{i}_{part}", half, door * sapien.Pose(p=c)) for i, (part, half, c) in enumerate(door_boxes())
        ]
        rack = np_pose(self.rack, env_index)
        boxes += [
            Box(f"rack_{i}_{part}", half, rack * sapien.Pose(p=c)) for i, (part, half, c) in enumerate(rack_boxes())
        ]
        plate = np_pose(self.plate, env_index)
        half = (PLATE_THICKNESS / 2, PLATE_RADIUS, PLATE_RADIUS)
        boxes.append(Box("plate", half, plate))
        return super().planning_obstacles(env_index) + boxes

    def door_obstacles(self) -> tuple[str, ...]:
        return tuple(f"door_{i}_{part}" for i, (part, _, _) in enumerate(door_boxes()))

    def task_state(self) -> dict:
        """Env 0's dishwasher pose, door angle, hinge point and axis (world), the direction into the dishwasher,
        the handle centre, the plate's pose and where it is put down."""
        dishwasher = np_pose(self.dishwasher)
        rot = dishwasher.to_transformation_matrix()[:3, :3]
        return dict(
            dishwasher=dishwasher,
            door_angle=float(self.door_angle()[0]),
            hinge=(dishwasher * sapien.Pose(p=list(HINGE))).p,
            hinge_axis=-rot[:, 1],
            into=rot[:, 0],
            handle=(np_pose(self.door) * sapien.Pose(p=list(HANDLE_IN_DOOR))).p,
            plate=np_pose(self.plate),
            put=self.put_point()[0].cpu().numpy(),
            put_side=float(self.put_side()[0]),
        )


# ------------------------------------------------------------------------------------------------ solver
def plate_grasps(env: EmptyDishwasherEnv, dishwasher: sapien.Pose) -> list[sapien.Pose]:
    """The grips of the plate's top rim, ``PLATE_GRIP`` below its top over its centre: the hand pointing into the
    dishwasher and down by each of ``PLATE_PITCHES``, the fingers closing across the plate (along its axis), each
    with its half-turn flip about the approach."""
    plate = np_pose(env.plate)
    grip = plate.p + [0.0, 0.0, PLATE_RADIUS - PLATE_GRIP]
    into = dishwasher.to_transformation_matrix()[:3, 0]
    across = plate.to_transformation_matrix()[:3, 0]
    poses = []
    for pitch in PLATE_PITCHES:
        approach = math.cos(pitch) * into - math.sin(pitch) * np.array([0.0, 0.0, 1.0])
        poses += [sapien.Pose(grip, side_grasp_quat(approach, sign * across)) for sign in (1.0, -1.0)]
    return poses


def open_the_door(env: EmptyDishwasherEnv, ex) -> None:
    """RLBench's waypoints 0-5 and the push to lying flat (``open_front_door``), as for the oven's door."""
    open_front_door(env, ex, np_pose(env.dishwasher), HINGE, DOOR_SIZE[0], PUSH_RADIUS)


def _put_down_poses(env: EmptyDishwasherEnv, out: sapien.Pose, in_hand: sapien.Pose) -> list[sapien.Pose]:
    """The TCP poses that carry the plate (held as ``in_hand``: the plate in the TCP's frame) from ``out`` (the
    TCP once the plate is out of the dishwasher) to over the put-down point, turned ``PUT_TILT`` about the
    dishwasher's x axis (its lowest rim towards the door, the hand on the far side: let go, it tips over away from
    the door), then down to ``DROP`` above the table."""
    state = env.task_state()
    into, side, put = state["into"], state["put_side"], state["put"]
    plate = out * in_hand
    turned = turned_about(plate, plate.p, into, -side * PUT_TILT)
    normal = turned.to_transformation_matrix()[:3, 0]
    lowest = PLATE_RADIUS * math.sqrt(max(0.0, 1.0 - normal[2] ** 2)) + PLATE_THICKNESS / 2 * abs(normal[2])
    low = sapien.Pose([put[0], put[1], lowest + DROP], turned.q)
    high = sapien.Pose(low.p + [0.0, 0.0, 0.08], turned.q)
    return [high * in_hand.inv(), low * in_hand.inv()]


@register_solver("ManiLong-EmptyDishwasher-v1")
def solve_empty_dishwasher(env: EmptyDishwasherEnv, ex) -> None:
    """RLBench's waypoints: open the door (wp0-5: grasp the handle, swing it down along its arc, release, press it
    flat); in front of the plate's top rim, onto it and close (wp10-11), lift it out of its slot (wp12), pull it
    out of the front; then carry it beside the door, turn it towards lying flat, lower it over the table and let
    go, and back off upwards."""
    open_the_door(env, ex)
    state = env.task_state()
    dishwasher, into = state["dishwasher"], state["into"]
    plate_far = (dishwasher.inv() * state["plate"]).p[0] + PLATE_RADIUS
    pull = plate_far - (HINGE[0] - DOOR_SIZE[0] / 2 - OUT_CLEAR)
    plate = state["plate"]
    candidates = []
    for grasp in plate_grasps(env, dishwasher):
        approach = grasp.to_transformation_matrix()[:3, 2]
        pre = sapien.Pose(grasp.p - PRE_GRASP * approach, grasp.q)
        up = sapien.Pose(grasp.p + [0.0, 0.0, LIFT], grasp.q)
        out = sapien.Pose(up.p - pull * into, grasp.q)
        in_hand = grasp.inv() * plate
        carry = [
            Move(f"carry_{i}", p, linear=True, ignore=("plate",))
            for i, p in enumerate(_put_down_poses(env, out, in_hand))
        ]
        candidates.append(
            [
                Move("above_plate", pre),
                Move("grasp_plate", grasp, linear=True, ignore=("plate",)),
                Move("lift_plate", up, linear=True, ignore=("plate",)),
                Move("out_plate", out, linear=True, ignore=("plate",)),
                *carry,
            ]
        )
    k, straight_lines = choose_feasible(ex, candidates)
    pre, grasp = candidates[k][:2]
    if straight_lines:
        go(ex, [pre.pose], label=pre.label)
    else:
        ex.move(pre.pose, label=pre.label)
    # onto the rim: checked clear above, a move without collision checking (a demonstration records it so)
    ex.move(grasp.pose, linear=True, collision=False, label=grasp.label)
    ex.close_gripper(label="close_plate")
    here = np_pose(env.agent.tcp)
    lift(ex, sapien.Pose(here.p + [0.0, 0.0, LIFT], here.q), "plate")
    pull_along(ex, -into, pull, "plate_out")
    tcp = np_pose(env.agent.tcp)
    high, low = _put_down_poses(env, tcp, tcp.inv() * np_pose(env.plate))
    go(ex, [high], label="over_the_table", ignore=("plate",))
    straight(ex, low, label="lower_plate", ignore=("plate",))
    release_and_retreat(ex, [0.0, 0.0, 0.1], "plate")
