"""ManiLong-SlideCabinetOpenAndPlaceCups-v1: slide the chosen door of a sliding-door cabinet open, pick the cup up
from the table and put it in the cabinet behind that door (RLBench ``slide_cabinet_open_and_place_cups``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.cups import CUP_HEIGHT, CUP_SLATS, CUP_TOP_RADIUS, build_cup, cup_sample_points
from manilong_ms.assets.primitives import set_color
from manilong_ms.assets.sliding_cabinet import (
    CABINET_HEIGHT,
    DOOR_NAMES,
    DOOR_SIDE,
    FLOOR_TOP,
    INNER_HALF_WIDTH,
    INTERIOR_BACK,
    INTERIOR_FRONT,
    body_boxes,
    build_sliding_cabinet,
    door_axis,
    door_boxes,
    gap,
    half_interior,
    handle_in_door,
)
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest, set_joints_at_rest
from manilong_ms.tasks.grasps import level_grasps_across
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_of, yaw_quat
from manilong_ms.tasks.skills import (
    Move,
    choose_feasible,
    go,
    lift,
    pull_along,
    release_and_retreat,
    straight,
)

CABINET_XY = (0.16, 0.0)  # the cabinet's centre ...
CABINET_XY_RANGE = (0.02, 0.03)  # ... +- these (uniform)
CABINET_YAW_RANGE = math.pi / 12  # its doors face the robot, turned by up to this either way
NOMINAL_CABINET = sapien.Pose(p=[*CABINET_XY, 0.0])
CUP_X = (-0.30, -0.20)  # the cup stands upright uniformly in this x range and |y| range, on a random side
CUP_ABS_Y = (0.40, 0.47)
CUP_COLOR = (0.25, 0.5, 0.85)
SUCCESS_SLIDE = 0.06  # RLBench: JointCondition(door joint, 0.06)
DOOR_SLIDE = 0.24
"""How far the solver slides the door (its stop is at 0.25 m): the gap it leaves takes the 20.5 cm hand."""
DOOR_OPENED = 0.22
"""The door counts as opened for the cup (stage_progress) past this."""
PRE_GRASP = 0.08  # in front of the handle and beside the cup, along the approach
HANDLE_TURNS = (0.0, math.radians(15), math.radians(30))
"""The level hand approaches a handle's bar along the cabinet's +x, or turned by these towards the robot's base."""
RELEASE_BACK = 0.05  # the open fingers back off the handle this far
CUP_GRASP_Z = 0.05  # the cup gripped this far above its base (7.2 cm across; the fingers open to 8 cm)
ABOVE_CUP_Z = 0.25  # the level hand comes down to the cup's pre-grasp from this height
LIFT = 0.02  # the cup's base this far above the cabinet's floor while it is carried in
PLACE_X = -0.01
"""Cabinet-frame x of the cup's axis where the solver puts it (the interior runs from -0.097 to 0.118)."""
PLACE_DROP = 0.001  # the cup is released this far above the floor
PRE_INSERT = 0.24  # the cup this far in front of where it is put before it is carried in: clear of the handles
INSIDE_TOLERANCE = 0.005  # a surface point this far outside the half's walls (contact) still counts inside


def place_y(k: int) -> float:
    """Cabinet-frame y of the cup's axis where the solver puts it behind door ``k``: the middle of the gap the
    solver's slide leaves."""
    return float(np.mean(gap(k, DOOR_SLIDE)))


@register_task("ManiLong-SlideCabinetOpenAndPlaceCups-v1", max_episode_steps=1500)
class SlideCabinetOpenAndPlaceCupsEnv(ManiLongEnv):
    """
    **Task Description:**
    A cabinet with two sliding doors stands on the table, its doors facing the robot; a cup stands on the table
    beside it. Slide the chosen door open, pick the cup up and put it into the cabinet's half behind that door
    (6 physical interactions: grasp the door's handle, slide the door open, let go; grasp the cup, carry it in
    through the opened half, put it down).

    The cabinet (``assets/sliding_cabinet.py``; RLBench's model is missing, so its geometry is estimated there):
    0.60 wide x 0.26 deep x 0.30 tall, an open front behind two 12 mm door plates on two tracks, each on its own
    prismatic joint (``left_joint``, ``right_joint``) along the cabinet's width, travelling up to 0.25 m towards
    the other half, each with a vertical bar handle near its outer edge; the interior's floor is a 5 cm plinth.
    The cup is RLBench's stack_cups cup (``assets/cups.py``: 14 cm tall, tapered, 0.05 kg). The gripper holds the
    handle and the cup physically (no welding). Deviations from RLBench, and why:

    - the cabinet is 0.60 m wide where RLBENCH_TASKS estimates 0.5: the level hand that carries the cup in is
      20.5 cm across its closing fingers and its front passes the door plane, so the opened half must leave a
      gap of about 24 cm (see the asset's docstring);
    - the solver slides the door 0.24 m, not just past RLBench's 6 cm (the success threshold stays 6 cm);
      RLBench's waypoint poses are not known (its initial / close / far door waypoints are only named);
    - the cup is gripped round its lower wall by a level hand and stood upright on the floor (RLBench's cup
      model and grasp are unknown);
    - the layout below (the xArm7's reach).

    **Randomizations:**
    - variation v in {left, right} chooses the door (left: the door on the robot's left, whose half is at the
      cabinet's +y);
    - the cabinet's centre is uniform in x in [0.14, 0.18], y in [-0.03, 0.03] and its yaw uniform in +-pi/12,
      the doors facing the robot. RLBench turns the task base by up to +-pi/4; the xArm7 (base at (-0.45, 0, 0),
      about 0.65 m of reach with a downward hand, 0.8 m with a level one) reaches both handles, the 0.24 m slides
      and the cup's place in either half with a level hand only with the doors facing it, turned by less;
    - the cup stands upright (turned at random about its axis, which it looks the same under) uniformly in
      x in [-0.30, -0.20] and |y| in [0.40, 0.47], on the robot's left or right at random: beside the cabinet's
      front corners, out of the way of the hand that holds a handle and slides it towards the middle (RLBench's
      cup position is unknown);
    - both doors start closed and at rest.

    **Success Conditions:**
    - every surface point of the cup (rings at most 1 cm apart filling its bottom and round its outer wall) lies
      in the interior's half behind the chosen door: behind the back track, between the cabinet's middle and that
      half's side wall, from the floor to the top panel, with ``INSIDE_TOLERANCE`` (5 mm) outside its walls
      allowed for contact (RLBench's ``DetectedCondition`` with the ``success`` sensor, made an all-points test
      so that a cup straddling the front does not count);
    - the chosen door is slid open more than 6 cm (RLBench's ``JointCondition(door, 0.06)``);
    - nothing is grasped (RLBench's ``NothingGrasped``): neither the cup nor a door's handle.

    A cup in the other half does not count. RLBench's one ``success`` sensor covers both halves, so there a cup put
    behind the other door (through its opening, with both doors slid open, or pushed along inside) counts too;
    but the variation names the half the cup goes into, RLBench's demonstrations only ever put it behind the door
    they opened, and a success test that ignored the half would leave half of what the variation asks for
    unchecked.

    Nothing is hidden at reset: the cabinet is empty and the cup stands on the table.
    """

    level = "LH-1"
    num_interactions = 6
    variation_names = DOOR_NAMES
    symmetries = {"cup": 0}
    grip_axes = {"cabinet_door_*": "z"}  # the doors' upright handle bars

    @property
    def _default_human_render_camera_configs(self):
        # From the robot's front left, above the table: the doors, the opened half's inside and both cup sides
        pose = sapien_utils.look_at([-0.55, 0.85, 0.75], [0.05, 0.0, 0.12])
        return CameraConfig("render", pose, 512, 512, np.deg2rad(50), 0.01, 10)

    def _load_task(self, options: dict):
        self.cabinet = build_sliding_cabinet(self.scene, "cabinet", NOMINAL_CABINET)
        self.doors = [self.cabinet.links_map[f"cabinet_door_{name}"] for name in DOOR_NAMES]
        names = [joint.name for joint in self.cabinet.active_joints]
        self.door_dofs = [names.index(f"{name}_joint") for name in DOOR_NAMES]
        self.cup = build_cup(self.scene, "cup")
        set_color(self.cup, torch.arange(self.num_envs), torch.tensor([CUP_COLOR]).expand(self.num_envs, -1))
        self.cup_points = torch.tensor(cup_sample_points(), dtype=torch.float32, device=self.device)
        self.handles = torch.tensor(np.stack([handle_in_door(k) for k in range(2)]), dtype=torch.float32)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(CABINET_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(CABINET_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * CABINET_YAW_RANGE
        self.cabinet.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw)))
        self.cabinet.set_qpos(torch.zeros(b, len(DOOR_NAMES)))
        self.cabinet.set_qvel(torch.zeros(b, len(DOOR_NAMES)))
        x = CUP_X[0] + (CUP_X[1] - CUP_X[0]) * torch.rand(b)
        side = torch.where(torch.rand(b) < 0.5, -1.0, 1.0)
        y = side * (CUP_ABS_Y[0] + (CUP_ABS_Y[1] - CUP_ABS_Y[0]) * torch.rand(b))
        spin = 2 * math.pi * torch.rand(b)
        self.cup.set_pose(Pose.create_from_pq(torch.stack([x, y, torch.zeros(b)], -1), yaw_quat(spin)))
        self.cup.set_linear_velocity(torch.zeros(b, 3))
        self.cup.set_angular_velocity(torch.zeros(b, 3))

    # ------------------------------------------------------------------------------------------- state
    def door_openings(self) -> torch.Tensor:
        """How far each door is slid open, (num_envs, 2) in metres: left, right (0 closed)."""
        return self.cabinet.get_qpos()[:, self.door_dofs]

    def chosen_opening(self) -> torch.Tensor:
        return self.door_openings().gather(1, self.variation[:, None])[:, 0]

    def _cup_local_points(self) -> torch.Tensor:
        """The cup's surface points in each env's cabinet frame, (num_envs, n, 3)."""
        return points_in_frame(self.cabinet.pose, points_to_world(self.cup.pose, self.cup_points))

    def cup_in_halves(self) -> torch.Tensor:
        """Whether every surface point of the cup lies in the interior's half behind each door (left, right),
        ``INSIDE_TOLERANCE`` outside its walls allowed, (num_envs, 2)."""
        local = self._cup_local_points()
        inside = []
        for k in range(len(DOOR_NAMES)):
            lo, hi = (torch.tensor(c, dtype=torch.float32, device=self.device) for c in half_interior(k))
            inside.append(((local >= lo - INSIDE_TOLERANCE) & (local <= hi + INSIDE_TOLERANCE)).all(-1).all(-1))
        return torch.stack(inside, -1)

    def cup_in_chosen_half(self) -> torch.Tensor:
        return self.cup_in_halves().gather(1, self.variation[:, None])[:, 0]

    def held(self) -> torch.Tensor:
        """What the gripper holds, (num_envs, 3): the left door, the right door (by their handles), the cup."""
        return self.agent.grasped([*self.doors, self.cup])

    def evaluate(self):
        inside = self.cup_in_chosen_half()
        opening = self.chosen_opening()
        candidate = inside & (opening > SUCCESS_SLIDE)
        return dict(
            success=self.unless_grasped(candidate, lambda: self.held().any(-1)), cup_inside=inside, door_opening=opening
        )

    def cabinet_point(self, local: torch.Tensor) -> torch.Tensor:
        """Cabinet-frame points (num_envs, 3) in every env's world frame."""
        return (self.cabinet.pose * Pose.create_from_pq(local.to(self.device))).p

    def handle_positions(self) -> torch.Tensor:
        """Centre of the chosen door's handle bar in the world frame, (num_envs, 3)."""
        local = self.handles.to(self.device)[self.variation]
        chosen = torch.stack([d.pose.raw_pose for d in self.doors], 1)[torch.arange(self.num_envs), self.variation]
        return (Pose.create(chosen) * Pose.create_from_pq(local)).p

    def place_point(self) -> torch.Tensor:
        """Where the solver stands the cup's base in the chosen half, world frame, (num_envs, 3)."""
        side = torch.tensor(DOOR_SIDE, device=self.device)[self.variation]
        y = side * float(abs(place_y(0)))
        local = torch.stack([torch.full_like(y, PLACE_X), y, torch.full_like(y, FLOOR_TOP)], -1)
        return self.cabinet_point(local)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the chosen door's handle is held (distance: the TCP to the bar's centre), 1 held (the slide left
        to ``DOOR_OPENED``), 2 slid past ``DOOR_OPENED`` and still held (0), 3 opened and let go; then 3 before the
        cup is grasped (the TCP to the cup's grasp point), 4 held (the cup's base to where the solver puts it), 5
        held inside the chosen half, 6 success (0)."""
        opening = self.chosen_opening()
        grasped = self.held()
        held_door = grasped[:, :2].gather(1, self.variation[:, None])[:, 0]
        held_cup = grasped[:, 2]
        tcp = self.agent.tcp.pose.p
        opened = opening >= DOOR_OPENED
        slide_left = (DOOR_OPENED - opening).clamp(min=0.0)
        to_handle = torch.linalg.norm(tcp - self.handle_positions(), dim=-1)
        door_stages = torch.where(held_door, torch.where(opened, 2.0, 1.0), torch.where(opened, 3.0, 0.0))
        door_distance = torch.where(held_door, slide_left, torch.where(opened, 0.0, to_handle))
        inside = self.cup_in_chosen_half()
        grasp_point = self.cup.pose.p + torch.tensor([0.0, 0.0, CUP_GRASP_Z], device=self.device)
        to_cup = torch.linalg.norm(tcp - grasp_point, dim=-1)
        to_place = torch.linalg.norm(self.cup.pose.p - self.place_point(), dim=-1)
        cup_stages = 3.0 + torch.where(held_cup, torch.where(inside, 2.0, 1.0), 0.0)
        cup_distance = torch.where(held_cup, to_place, to_cup)
        success = inside & (opening > SUCCESS_SLIDE) & ~grasped.any(-1)
        # once the door is opened and let go, or the cup is held or in, the door has done its part
        cup_phase = (opened & ~held_door) | held_cup | inside
        stages = torch.where(success, 6.0, torch.where(cup_phase, cup_stages, door_stages))
        distance = torch.where(success, 0.0, torch.where(cup_phase, cup_distance, door_distance))
        return stages, distance

    # ------------------------------------------------------------------------------------------- planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        cabinet = np_pose(self.cabinet, env_index)
        boxes = [Box(f"cabinet_{part}", half, cabinet * sapien.Pose(p=c)) for part, half, c in body_boxes()]
        for k, (name, link) in enumerate(zip(DOOR_NAMES, self.doors, strict=True)):
            door = np_pose(link, env_index)
            boxes += [
                Box(f"door_{name}_{i}_{part}", half, door * sapien.Pose(p=c))
                for i, (part, half, c) in enumerate(door_boxes(k))
            ]
        cup = np_pose(self.cup, env_index) * sapien.Pose(p=[0.0, 0.0, CUP_HEIGHT / 2])
        boxes.append(Box(self.cup.name, (CUP_TOP_RADIUS, CUP_TOP_RADIUS, CUP_HEIGHT / 2), cup))
        return super().planning_obstacles(env_index) + boxes

    def door_obstacles(self, k: int) -> tuple[str, ...]:
        return tuple(f"door_{DOOR_NAMES[k]}_{i}_{part}" for i, (part, _, _) in enumerate(door_boxes(k)))

    def task_state(self) -> dict:
        """Env 0's chosen door (index), the cabinet's pose, its +x (into the cabinet), the chosen door's opening,
        its handle's centre and the direction it opens in (world), the cup's pose and grasp point, and where the
        cup's base is put in the chosen half."""
        cabinet = np_pose(self.cabinet)
        rot = cabinet.to_transformation_matrix()[:3, :3]
        k = int(self.variation[0])
        cup = np_pose(self.cup)
        return dict(
            door=k,
            cabinet=cabinet,
            into=rot[:, 0],
            opening=float(self.chosen_opening()[0]),
            handle=(np_pose(self.doors[k]) * sapien.Pose(p=list(handle_in_door(k)))).p,
            slide=rot @ door_axis(k),
            cup=cup,
            cup_grasp=cup.p + [0.0, 0.0, CUP_GRASP_Z],
            place=(cabinet * sapien.Pose(p=[PLACE_X, place_y(k), FLOOR_TOP + PLACE_DROP])).p,
        )

    # ------------------------------------------------------------------------------------------- edits
    def _set_doors(self, left: float, right: float) -> None:
        """Env 0's doors slid open by ``left`` and ``right`` m, at rest; the other envs unchanged."""
        set_joints_at_rest(self.cabinet, {self.door_dofs[0]: left, self.door_dofs[1]: right})

    def _put_cup(self, local_p, lying: bool = False) -> None:
        """Env 0's cup at rest with its base's centre at ``local_p`` (cabinet frame), upright, or ``lying`` with its
        axis level along the cabinet's +x (rim towards the back), its rim on the surface below ``local_p``."""
        q = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0] if lying else [1.0, 0.0, 0.0, 0.0]
        p = list(local_p)
        if lying:
            p[2] += CUP_TOP_RADIUS
        put_at_rest(self.cup, self.cabinet, p, q)

    def _hold_cup(self, local_p) -> None:
        """Env 0's cup standing at ``local_p`` (cabinet frame) with the chosen door slid open as the solver slides
        it, held by the gripper as the solver holds it (``hold_in_gripper``: the arm put there by inverse
        kinematics, the first of the level grasps that has a solution, and the fingers closed on the cup; a probe
        of "nothing grasped")."""
        k = int(self.variation[0])
        self._set_doors(*(DOOR_SLIDE if i == k else 0.0 for i in range(2)))
        self._put_cup(local_p)
        cabinet = np_pose(self.cabinet)
        grasp = (cabinet * sapien.Pose(p=[local_p[0], local_p[1], local_p[2] + CUP_GRASP_Z])).p
        grasps = level_grasps_across(grasp, cabinet.to_transformation_matrix()[:3, 0])
        hold_in_gripper(
            self,
            grasps,
            lambda: self._put_cup(local_p),
            lambda box: box.name == self.cup.name,
            "the cup grasp in the cabinet",
        )

    def near_misses(self) -> list[NearMiss]:
        """With the chosen door slid open as the solver slides it: the cup standing where the solver puts it, in the
        half's back corner, or lying on its side in the half (True), and standing there with the door slid only
        8 cm (True); the cup half inside (its axis on the interior's front), in front of the opened half on the
        table, on the cabinet's top, in the other half (behind its closed door), or still held where the solver
        puts it (False); the door slid only 4 cm with the cup inside (False). Each edit reads env 0's chosen door
        when it is made."""

        def put(local, slide: float = DOOR_SLIDE, other: float = 0.0, lying: bool = False, mirror: bool = False):
            """Env 0's chosen door slid ``slide``, the other ``other``, the cup at ``local`` (x, |y| into the chosen
            half, or into the other one: ``mirror``, z)."""

            def edit(env: SlideCabinetOpenAndPlaceCupsEnv) -> None:
                k = int(env.variation[0])
                env._set_doors(*(slide if i == k else other for i in range(2)))
                side = DOOR_SIDE[1 - k] if mirror else DOOR_SIDE[k]
                env._put_cup((local[0], side * local[1], local[2]), lying)

            return edit

        def hold(env: SlideCabinetOpenAndPlaceCupsEnv) -> None:
            k = int(env.variation[0])
            env._hold_cup((PLACE_X, place_y(k), FLOOR_TOP))

        r = CUP_TOP_RADIUS
        y = abs(place_y(0))
        place = (PLACE_X, y, FLOOR_TOP)
        corner = (INTERIOR_BACK - r - 0.005, INNER_HALF_WIDTH - r - 0.005, FLOOR_TOP)
        lying = (PLACE_X - CUP_HEIGHT / 2, y, FLOOR_TOP)  # its base 7 cm in front of the place, its rim behind
        return [
            NearMiss("cup_in_the_chosen_half_where_the_solver_puts_it", put(place), True),
            NearMiss("cup_in_the_chosen_halfs_back_corner", put(corner), True),
            NearMiss("cup_lying_on_its_side_in_the_chosen_half", put(lying, lying=True), True),
            NearMiss("cup_inside_door_slid_only_8cm", put(place, slide=0.08), True),
            NearMiss("cup_half_inside_its_axis_on_the_interiors_front", put((INTERIOR_FRONT, y, FLOOR_TOP)), False),
            NearMiss("cup_2.5cm_short_of_the_interior", put((INTERIOR_FRONT - r - 0.025, y, FLOOR_TOP)), False),
            NearMiss("cup_on_the_cabinet_top", put((PLACE_X, y, CABINET_HEIGHT)), False),
            NearMiss("cup_in_the_other_half_behind_its_closed_door", put(place, mirror=True), False),
            NearMiss("cup_inside_door_slid_only_4cm", put(place, slide=0.04), False),
            NearMiss("cup_still_held_where_the_solver_puts_it", hold, False),
        ]


# ------------------------------------------------------------------------------------------------ solver
def cup_approaches(cup: sapien.Pose, into: np.ndarray, count: int = 3) -> list[np.ndarray]:
    """Level directions to approach the cup in whose fingers (closing across them) press on the middles of two
    opposite slats, the ``count`` nearest to ``into`` first. Where the closing line meets the wall between two
    slats, their edges dig into the pads under the squeeze and can keep hold of a pad as the fingers open."""
    step = 2 * math.pi / CUP_SLATS
    slat = yaw_of(cup.q) + math.pi / 2  # approaching at this angle closes the fingers through slat 0's middle
    target = math.atan2(into[1], into[0])
    nearest = slat + step * round((target - slat) / step)
    angles = sorted((nearest + i * step for i in range(-count, count + 1)), key=lambda a: abs(a - target))
    return [np.array([math.cos(a), math.sin(a), 0.0]) for a in angles[:count]]


def slide_the_door_open(env: SlideCabinetOpenAndPlaceCupsEnv, ex) -> None:
    """RLBench's waypoints 0-2 and the release: in front of the chosen door's handle, onto its bar and close (the
    level hand approaching the vertical bar, the fingers closing round it), slide the door ``DOOR_SLIDE`` towards
    the other half, open and back off. The round bar can be gripped from any level direction in front of the door:
    the hand approaches along the cabinet's +x or turned by ``HANDLE_TURNS`` towards the robot's base (with the
    cabinet turned, its arm then reaches in clear of the cup standing behind the handle). Of these and each one's
    two flips it takes the first whose moves can all be straight TCP lines clear of the cabinet (the door's own
    boxes left out once it is held)."""
    state = env.task_state()
    into, slide, k = state["into"], state["slide"], state["door"]
    door = env.door_obstacles(k)
    handle = tuple(name for name in door if "handle" in name or "standoff" in name)
    to_base = ROBOT_BASE.p - state["handle"]
    towards = 1.0 if float(np.cross(into, to_base)[2]) < 0 else -1.0  # the turn of -into towards the base
    candidates, approaches = [], []
    for turn in HANDLE_TURNS:
        a = towards * turn
        approach = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1]]) @ into
        for grasp in level_grasps_across(state["handle"], approach):
            pre = sapien.Pose(grasp.p - PRE_GRASP * approach, grasp.q)
            slid = sapien.Pose(grasp.p + DOOR_SLIDE * slide, grasp.q)
            back = sapien.Pose(slid.p - RELEASE_BACK * approach, grasp.q)
            candidates.append(
                [
                    Move("above_handle", pre),
                    Move("grasp_handle", grasp, linear=True, ignore=handle),
                    Move("pull_door", slid, linear=True, ignore=door),
                    Move("retreat_door", back, linear=True, ignore=door),
                ]
            )
            approaches.append(approach)
    i, straight_lines = choose_feasible(ex, candidates)
    pre, grasp, _, _ = candidates[i]
    ex.move(pre.pose, linear=straight_lines, label=pre.label)
    # onto the bar: checked clear above, a move without collision checking (a demonstration records it so)
    ex.move(grasp.pose, linear=True, collision=False, label=grasp.label)
    ex.close_gripper(label="close_handle")
    pull_along(ex, slide, DOOR_SLIDE, "door")
    release_and_retreat(ex, -RELEASE_BACK * approaches[i], "door")


@register_solver("ManiLong-SlideCabinetOpenAndPlaceCups-v1")
def solve_slide_cabinet_open_and_place_cups(env: SlideCabinetOpenAndPlaceCupsEnv, ex) -> None:
    """RLBench's waypoints with physical grasps: slide the chosen door open by its handle (wp0-2,
    ``slide_the_door_open``); beside the cup, the level hand approaching it about along the cabinet's +x
    (``cup_approaches``), onto its lower wall and close (wp3-4), lift it until its base clears the cabinet's floor
    (wp5); in front of the opened half, straight in (wp6), down onto the floor, open, centre the open fingers on the
    cup, back out (wp7). The hand keeps its orientation from the grasp to the release: a cup turned in the hand
    shifts on the pads, which then dig into its slats' edges. Of the approaches and their flips it takes the first
    whose moves can all be straight TCP lines clear of the cabinet, the cup held as the grasp means to hold it. The
    moves after the grasp put the cup, not the TCP, where it belongs: they correct for how it sits in the hand."""
    slide_the_door_open(env, ex)
    state = env.task_state()
    grasp, name, into, place = state["cup_grasp"], env.cup.name, state["into"], state["place"]
    held = (name,)
    lifted = place + [0.0, 0.0, LIFT - PLACE_DROP]
    rise = FLOOR_TOP + LIFT - float(state["cup"].p[2])
    up = np.array([0.0, 0.0, CUP_GRASP_Z])  # the TCP above the cup's base, as the grasp means to hold it
    candidates = []
    for approach in cup_approaches(state["cup"], into):
        for hand in level_grasps_across(grasp, approach):
            pre = sapien.Pose(grasp - PRE_GRASP * approach, hand.q)
            inside = sapien.Pose(lifted + up, hand.q)
            candidates.append(
                [
                    Move("over_cup", sapien.Pose([*pre.p[:2], ABOVE_CUP_Z], hand.q)),
                    Move("above_cup", pre),
                    Move("grasp_cup", hand, linear=True, ignore=held),
                    Move("lift_cup", sapien.Pose(hand.p + [0.0, 0.0, rise], hand.q), linear=True, ignore=held),
                    Move("in_front_of_cabinet", sapien.Pose(inside.p - PRE_INSERT * into, hand.q), ignore=held),
                    Move("insert_cup", inside, linear=True, ignore=held),
                    Move("lower_cup", sapien.Pose(place + up, hand.q), linear=True, ignore=held),
                    Move("retreat_cup", sapien.Pose(inside.p - PRE_INSERT * into, hand.q), linear=True, ignore=held),
                ]
            )
    k, straight_lines = choose_feasible(ex, candidates)
    over, pre, hand, raised = (move.pose for move in candidates[k][:4])
    go(ex, [over], "over_cup")
    go(ex, [pre], "above_cup")
    ex.move(hand, linear=True, collision=False, label="grasp_cup")
    ex.close_gripper(label="close_cup")
    lift(ex, raised, name)
    in_hand = np_pose(env.agent.tcp).inv() * np_pose(env.cup)

    def hand_for(base: np.ndarray) -> sapien.Pose:
        """The TCP pose, turned as it is now, that puts the cup's base at ``base``, held as it is now."""
        return sapien.Pose(base - sapien.Pose(q=hand.q).to_transformation_matrix()[:3, :3] @ in_hand.p, hand.q)

    go(ex, [hand_for(lifted - PRE_INSERT * into)], "in_front_of_cabinet", ignore=held)
    straight(ex, hand_for(lifted), "insert_cup", ignore=held)
    straight(ex, hand_for(place), "lower_cup", ignore=held)
    ex.open_gripper(label=f"release_{name}")
    centre_on_released_cup(env, ex)
    release_and_retreat(ex, -PRE_INSERT * into, name, release=False)


def centre_on_released_cup(env: SlideCabinetOpenAndPlaceCupsEnv, ex) -> None:
    """Moves the open hand across, along its closing axis, until the cup's axis at the fingers' height is midway
    between them. The fingers never leave a squeezed cup at once: the one that lets go last pushes it a few mm
    aside, against the other, whose friction would then drag the cup back out with the hand."""
    tcp = np_pose(env.agent.tcp)
    cup = np_pose(env.cup)
    closing = tcp.to_transformation_matrix()[:3, 1]
    axis = cup.to_transformation_matrix()[:3, 2]
    height = float(np.dot(tcp.p - cup.p, axis))  # the fingers' height on the cup's axis
    offset = float(np.dot(cup.p + height * axis - tcp.p, closing))
    if abs(offset) > 1e-3:
        ex.move(sapien.Pose(tcp.p + offset * closing, tcp.q), linear=True, collision=False, label="centre_on_cup")
