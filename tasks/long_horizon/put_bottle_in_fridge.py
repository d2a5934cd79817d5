"""ManiLong-PutBottleInFridge-v1: open the fridge's top door, pick the bottle up from the table and put it in the
compartment behind that door, on the middle shelf (RLBench ``put_bottle_in_fridge``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.fridge import (
    BOTTLE_HEIGHT,
    BOTTLE_RADIUS,
    COMPARTMENT_HI,
    COMPARTMENT_LO,
    DOOR_NAMES,
    FLOOR_TOP,
    FRONT_X,
    HANDLE_Y,
    HINGE_XY,
    SHELF_TOPS,
    SUCCESS_CENTER,
    SUCCESS_HALF,
    body_boxes,
    bottle_sample_points,
    build_bottle,
    build_fridge,
    door_boxes,
    handle_point,
)
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest, set_joints_at_rest
from manilong_ms.tasks.grasps import level_grasps_across
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_quat
from manilong_ms.tasks.skills import (
    Move,
    choose_feasible,
    release_and_retreat,
    straight,
    swing_by_the_handle,
)
from manilong_ms.tasks.solver import SolverFailed

FRIDGE_XY = (0.20, -0.12)  # the fridge's centre ...
FRIDGE_XY_RANGE = (0.02, 0.03)  # ... +- these (uniform)
FACING_BASE = math.atan2(FRIDGE_XY[1] - ROBOT_BASE.p[1], FRIDGE_XY[0] - ROBOT_BASE.p[0])
FRIDGE_YAW = FACING_BASE - math.radians(6.5)
"""The fridge's nominal yaw: its open front faces the robot's base turned 6.5 degrees to the right, so that the
opened top door (hinged on the fridge's right front edge) stands to the right of the base, clear of the elbow while
the arm lifts the bottle and carries it in. The solver's success by the yaw off facing the base (100 seeds, yaw
uniform within +-10 degrees of it; 12 more in -16..-10): 34 of 34 in -10..-3 degrees; turned further left, the arm's
forearm meets the opened door on the lift and carry (20 of 57 failed from -3 to +10); further right, the arm cannot
get round the door to the handle and back (8 of 12 from -16 to -10)."""
FRIDGE_YAW_RANGE = math.radians(4)  # ... turned by up to this either way
NOMINAL_FRIDGE = sapien.Pose(p=[*FRIDGE_XY, 0.0], q=[math.cos(FRIDGE_YAW / 2), 0.0, 0.0, math.sin(FRIDGE_YAW / 2)])
BOTTLE_X = (-0.25, -0.21)  # the bottle stands upright uniformly in this fridge-frame x and y range: in front
BOTTLE_Y = (0.02, 0.12)  # of the fridge's left half, under the top door's sweep (which passes above it)
TOP = DOOR_NAMES.index("top")
DOOR_OPENED = math.radians(75)
"""The door counts as opened (stage_progress) past this angle; the solver swings it to ``DOOR_SWING``."""
DOOR_SWING = math.radians(80)  # the joint stops at 90 degrees; further, the arm ends at a joint limit
HANDLE_GRASP_Z = 0.55  # RLBench's waypoint1: the bar gripped 0.545 m above the table
PRE_GRASP = 0.08  # in front of the handle and of the bottle, along the fridge's +x
RELEASE_BACK = 0.04  # the open fingers back off the handle this far (their tips then clear the bar by 2 cm)
UNDER_DOOR_Z = 0.30  # then the closed hand goes down to here, under the opened top door's lower edge (0.403 m)
BOTTLE_GRASP_Z = 0.075  # the body gripped this far above its bottom (its shoulder is at 0.102)
LIFT = 0.05  # the bottle's bottom this far above the middle shelf while it is carried in
PLACE_XY = (-0.06, 0.09)
"""Fridge-frame x, y where the solver stands the bottle on the middle shelf: the middle of the compartment's depth,
3 cm to the left of its centre, away from the hinge."""
PLACE_DROP = 0.004  # the bottle is released this far above the shelf
PRE_INSERT = 0.16  # the bottle this far in front of where it is put, before it is carried straight in
HAND_TURNS = tuple(math.radians(a) for a in (0, -15, 15, -30, 30, -45))
"""The level hand grasps the bottle and carries it in pointing along the fridge's +x turned by the first of these
(about the vertical) from which every move of the bottle's is a straight line."""
INSIDE_TOLERANCE = 0.005  # a surface point this far outside the compartment's walls (contact) still counts inside
BOTTLE_MARGIN = 0.015  # the bottle's planning box this much wider round it and taller than the bottle


@register_task("ManiLong-PutBottleInFridge-v1", max_episode_steps=1500)
class PutBottleInFridgeEnv(ManiLongEnv):
    """
    **Task Description:**
    A fridge with two closed doors stands on the table; a bottle stands upright beside it. Open the top door, pick
    the bottle up and put it into the compartment behind that door, on the middle shelf (6 physical interactions:
    grasp the door's handle, swing the door open along its arc, let go; grasp the bottle, carry it in through the
    open front, put it down).

    The fridge is RLBench's at full size (0.245 deep x 0.346 wide x 0.956 tall, shelves at 0.38 and 0.68 m, two
    doors hinged on the fridge's right front edge, ``assets/fridge.py``) and the bottle RLBench's (3.6 cm across,
    15.6 cm tall, 0.11 kg). Deviations from RLBench, and why:

    - RLBench's Panda welds the handle to its gripper and swings the top door only about 40 degrees (its
      waypoint2) before inserting the bottle past the door's edge; here the gripper holds the handle physically
      (a round bar 3 cm clear of the door, where RLBench's bar lies on the door plate and the grasp point is inside
      the plate), the hand turning with the door along its arc to 80 degrees (its stop is at 90; further, the
      xArm7 ends at a joint limit), so that the hand (20 cm across its closing fingers) carries the bottle in clear
      of the door;
    - the bottle is gripped physically round its body with a level hand and stood upright on the shelf (RLBench
      welds it by the neck, with the hand pitched 78 degrees);
    - the doors weigh 0.4 / 0.6 kg with joint damping and friction and no spring (RLBench: 56 / 85 g, a weak
      spring), so a released door stays open;
    - the layout (below) brings the fridge nearer the robot than RLBench's, turned by less, and stands the bottle
      in front of it.

    **Randomizations:**
    - the fridge's centre is uniform in x in [0.18, 0.22], y in [-0.15, -0.09] and its yaw uniform in
      [-10.5, -2.5] degrees off facing the robot's base (its open front towards the base, turned right:
      ``FRIDGE_YAW``). RLBench stands the fridge's front
      0.82 m from the Panda's base and turns it by up to +-pi/4; the xArm7 (base at (-0.45, 0, 0), about 0.65 m
      of reach with a downward hand, 0.8 m with a level one) needs the bottle's place in the compartment (about
      0.6 m from its base, 0.46 m up) within reach of a level hand, and the handle of the opened door, which
      swings 0.33 m towards the robot's right front, in front of its base rather than beside it; turned further
      either way, the opened door stands in the elbow's way (left) or the arm cannot get back round it (right);
    - the bottle stands upright uniformly in fridge-frame x in [-0.25, -0.21], y in [0.02, 0.12]: 9-13 cm in
      front of the fridge's left half, under the top door's sweep (which passes above it) and clear of where the
      opened door stands (RLBench does not resample it; it stands at the fridge's front right, where the door
      opens here);
    - both doors start closed and at rest. There is one variation, as in RLBench.

    **Success Conditions:**
    - a surface point of the bottle (rings at most 1 cm apart round its body and neck, and its end discs) lies in
      RLBench's ``success`` box, 0.19 x 0.32 x 0.1275 m from the middle shelf up, behind the top door (RLBench's
      ``DetectedCondition``, which tests any overlap), and
    - every such point lies inside the compartment (behind the front plane, between the side walls and the two
      shelves, 5 mm of contact tolerance): the bottle is in the fridge, so that the door could close (stricter
      than RLBench, where a bottle lying half out of the fridge across the shelf's front edge overlaps the box
      too), and
    - the bottle is not grasped (RLBench's ``NothingGrasped``). The doors' angles are not part of it, as in
      RLBench.
    """

    level = "LH-1"
    num_interactions = 6
    symmetries = {"bottle": 0}

    @property
    def _default_human_render_camera_configs(self):
        # Over the robot's left shoulder at the fridge's front: the base's view (from beyond the workspace) looks at
        # the fridge's back, which hides the doors, the compartment and the bottle.
        pose = sapien_utils.look_at([-0.75, 1.05, 1.15], [0.0, -0.05, 0.35])
        return CameraConfig("render", pose, 512, 512, np.deg2rad(55), 0.01, 10)

    def _load_task(self, options: dict):
        self.fridge = build_fridge(self.scene, "fridge", NOMINAL_FRIDGE)
        self.doors = [self.fridge.links_map[f"door_{name}"] for name in DOOR_NAMES]
        names = [joint.name for joint in self.fridge.active_joints]
        self.door_dofs = [names.index(f"door_{name}_joint") for name in DOOR_NAMES]
        self.bottle = build_bottle(self.scene, "bottle")
        self.bottle_points = torch.tensor(bottle_sample_points(), dtype=torch.float32, device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(FRIDGE_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(FRIDGE_XY_RANGE)
        yaw = FRIDGE_YAW + (2 * torch.rand(b) - 1) * FRIDGE_YAW_RANGE
        self.fridge.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw)))
        self.fridge.set_qpos(torch.zeros(b, len(DOOR_NAMES)))
        self.fridge.set_qvel(torch.zeros(b, len(DOOR_NAMES)))
        lo, hi = torch.tensor([BOTTLE_X[0], BOTTLE_Y[0]]), torch.tensor([BOTTLE_X[1], BOTTLE_Y[1]])
        local = torch.cat([lo + (hi - lo) * torch.rand(b, 2), torch.zeros(b, 1)], -1)
        spin = 2 * math.pi * torch.rand(b)  # the bottle looks the same at any yaw; its state need not
        fridge = Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw))
        self.bottle.set_pose(fridge * Pose.create_from_pq(local, yaw_quat(spin)))
        self.bottle.set_linear_velocity(torch.zeros(b, 3))
        self.bottle.set_angular_velocity(torch.zeros(b, 3))

    # ------------------------------------------------------------------------------------------- state
    def door_angles(self) -> torch.Tensor:
        """How far each door is open, (num_envs, 2) in radians: bottom, top (0 closed, pi/2 at its stop)."""
        return self.fridge.get_qpos()[:, self.door_dofs]

    def top_door_angle(self) -> torch.Tensor:
        return self.door_angles()[:, TOP]

    def _bottle_local_points(self) -> torch.Tensor:
        """The bottle's surface points in each env's fridge frame, (num_envs, n, 3)."""
        return points_in_frame(self.fridge.pose, points_to_world(self.bottle.pose, self.bottle_points))

    def bottle_in_box(self) -> torch.Tensor:
        """Whether any of the bottle's surface points lies in RLBench's success box, (num_envs,)."""
        rel = self._bottle_local_points() - torch.tensor(SUCCESS_CENTER, device=self.device)
        return (rel.abs() <= torch.tensor(SUCCESS_HALF, device=self.device)).all(-1).any(-1)

    def bottle_in_compartment(self) -> torch.Tensor:
        """Whether every surface point of the bottle lies in the compartment behind the top door, between the
        middle and the upper shelf (``INSIDE_TOLERANCE`` outside its walls allowed), (num_envs,)."""
        local = self._bottle_local_points()
        lo = torch.tensor(COMPARTMENT_LO, device=self.device) - INSIDE_TOLERANCE
        hi = torch.tensor(COMPARTMENT_HI, device=self.device) + INSIDE_TOLERANCE
        return ((local >= lo) & (local <= hi)).all(-1).all(-1)

    def bottle_grasped(self) -> torch.Tensor:
        return self.agent.is_grasping(self.bottle)

    def evaluate(self):
        inside = self.bottle_in_box() & self.bottle_in_compartment()
        return dict(
            success=self.unless_grasped(inside, self.bottle_grasped),
            bottle_in_fridge=inside,
            door_angle=self.top_door_angle(),
        )

    def fridge_point(self, local) -> torch.Tensor:
        """A fridge-frame point in every env's world frame, (num_envs, 3)."""
        p = torch.tensor([list(local)], dtype=torch.float32, device=self.device)
        return (self.fridge.pose * Pose.create_from_pq(p)).p

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the top door's handle is held (distance: the TCP to the handle's grasp point), 1 held (the arc
        left to ``DOOR_OPENED`` at the handle's radius), 2 past half of it, 3 opened past ``DOOR_OPENED``; then 3
        before the bottle is grasped (the TCP to the bottle's grasp point), 4 held (the bottle's bottom to where the
        solver puts it), 5 held in the fridge, 6 success (0)."""
        angle = self.top_door_angle()
        door = self.doors[TOP]
        handle = (door.pose * Pose.create_from_pq(torch.tensor([handle_point(TOP, HANDLE_GRASP_Z)]).to(self.device))).p
        tcp = self.agent.tcp.pose.p
        held_door = self.agent.is_grasping(door)
        arc = (DOOR_OPENED - angle).clamp(min=0.0) * HANDLE_Y
        opened = angle >= DOOR_OPENED
        door_stages = torch.where(
            opened, 3.0, torch.where(angle >= DOOR_OPENED / 2, 2.0, torch.where(held_door, 1.0, 0.0))
        )
        door_distance = torch.where(
            held_door | (angle >= DOOR_OPENED / 2), arc, torch.linalg.norm(tcp - handle, dim=-1)
        )
        held = self.bottle_grasped()
        inside = self.bottle_in_box() & self.bottle_in_compartment()
        grasp_point = self.bottle.pose.p + torch.tensor([0.0, 0.0, BOTTLE_GRASP_Z], device=self.device)
        target = self.fridge_point((*PLACE_XY, SHELF_TOPS[0]))
        bottle_stages = 3.0 + torch.where(held, torch.where(inside, 2.0, 1.0), 0.0)
        bottle_distance = torch.where(
            held, torch.linalg.norm(self.bottle.pose.p - target, dim=-1), torch.linalg.norm(tcp - grasp_point, dim=-1)
        )
        success = inside & ~held
        # once the bottle is held or in the fridge the door has done its part, whatever its angle now
        bottle_phase = opened | held | inside
        stages = torch.where(success, 6.0, torch.where(bottle_phase, bottle_stages, door_stages))
        distance = torch.where(success, 0.0, torch.where(bottle_phase, bottle_distance, door_distance))
        return stages, distance

    # ------------------------------------------------------------------------------------------- planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        fridge = np_pose(self.fridge, env_index)
        boxes = [Box(f"fridge_{part}", half, fridge * sapien.Pose(p=c)) for part, half, c in body_boxes()]
        for k, (name, link) in enumerate(zip(DOOR_NAMES, self.doors, strict=True)):
            door = np_pose(link, env_index)
            boxes += [Box(f"door_{name}_{part}", half, door * sapien.Pose(p=c)) for part, half, c in door_boxes(k)]
        # the bottle's box with a margin, so that planned paths keep clear of it (one knocked it over)
        half = BOTTLE_HEIGHT / 2 + BOTTLE_MARGIN / 2
        bottle = np_pose(self.bottle, env_index) * sapien.Pose(p=[0.0, 0.0, half])
        boxes.append(
            Box(self.bottle.name, (BOTTLE_RADIUS + BOTTLE_MARGIN, BOTTLE_RADIUS + BOTTLE_MARGIN, half), bottle)
        )
        return super().planning_obstacles(env_index) + boxes

    def door_obstacles(self, k: int = TOP) -> tuple[str, ...]:
        return tuple(f"door_{DOOR_NAMES[k]}_{part}" for part, _, _ in door_boxes(k))

    def task_state(self) -> dict:
        """Env 0's fridge pose, its +x (into the fridge) and the top door's angle, hinge point and axis (world),
        the handle's grasp point (on the bar's axis at ``HANDLE_GRASP_Z``), the bottle's pose (origin at its
        bottom) and its grasp point, and where the bottle's bottom is put on the middle shelf."""
        fridge = np_pose(self.fridge)
        rot = fridge.to_transformation_matrix()[:3, :3]
        bottle = np_pose(self.bottle)
        return dict(
            fridge=fridge,
            into=rot[:, 0],
            door_angle=float(self.top_door_angle()[0]),
            hinge=(fridge * sapien.Pose(p=[*HINGE_XY, 0.0])).p,
            hinge_axis=rot[:, 2],
            handle=(np_pose(self.doors[TOP]) * sapien.Pose(p=list(handle_point(TOP, HANDLE_GRASP_Z)))).p,
            bottle=bottle,
            bottle_grasp=bottle.p + [0.0, 0.0, BOTTLE_GRASP_Z],
            place=(fridge * sapien.Pose(p=[*PLACE_XY, SHELF_TOPS[0] + PLACE_DROP])).p,
        )

    # ------------------------------------------------------------------------------------------- edits
    def _set_doors(self, top: float, bottom: float = 0.0) -> None:
        """Env 0's top and bottom doors at ``top`` and ``bottom`` rad, at rest; the other envs unchanged."""
        set_joints_at_rest(self.fridge, {self.door_dofs[TOP]: top, self.door_dofs[1 - TOP]: bottom})

    def _put_bottle(self, local_p, lying: bool = False) -> None:
        """Env 0's bottle at rest with its bottom's centre at ``local_p`` (fridge frame), upright, or ``lying``
        with its axis along the fridge's +x (neck towards the back) and its body on the surface below."""
        q = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0] if lying else [1.0, 0.0, 0.0, 0.0]
        p = list(local_p)
        if lying:
            p[2] += BOTTLE_RADIUS
        put_at_rest(self.bottle, self.fridge, p, q)

    def _hold_bottle(self, local_p) -> None:
        """Env 0's bottle standing at ``local_p`` (fridge frame) with the top door open, held by the gripper as the
        solver holds it: the arm put there by inverse kinematics (clear of the fridge), the bottle between the
        open fingers, and the fingers' drives closed on it for a few physics steps (a probe of "nothing grasped";
        on the CPU, where env 0 is the only env)."""
        self._set_doors(math.pi / 2)
        self._put_bottle(local_p)
        fridge = np_pose(self.fridge)
        grasp = (fridge * sapien.Pose(p=[local_p[0], local_p[1], local_p[2] + BOTTLE_GRASP_Z])).p
        into = fridge.to_transformation_matrix()[:3, 0]
        turned = [sapien.Pose(q=[math.cos(t / 2), 0.0, 0.0, math.sin(t / 2)]) for t in HAND_TURNS]
        hold_in_gripper(
            self,
            (g for t in turned for g in level_grasps_across(grasp, t.to_transformation_matrix()[:3, :3] @ into)),
            lambda: self._put_bottle(local_p),
            lambda box: box.name == self.bottle.name,
            "the bottle grasp in the fridge",
        )

    def near_misses(self) -> list[NearMiss]:
        """With the top door open: the bottle standing on the middle shelf where the solver puts it, lying on it
        across the compartment, or standing there with the door closed again (True); lying half out of the fridge
        across the middle shelf's front edge (half of it in the success box), 2.5 cm in front of the compartment
        at the shelf's height, standing on the upper shelf or on the bottom compartment's floor, still held on the
        middle shelf (False); the door barely open (15 degrees) and the bottle still on the table (False)."""
        shelf = SHELF_TOPS[0]
        place = (*PLACE_XY, shelf)

        def put(local, door: float = math.pi / 2, lying: bool = False):
            def edit(env: PutBottleInFridgeEnv) -> None:
                env._set_doors(door)
                env._put_bottle(local, lying)

            return edit

        def barely_open(env: PutBottleInFridgeEnv) -> None:
            env._set_doors(math.radians(15))

        across = (FRONT_X - BOTTLE_HEIGHT / 2, PLACE_XY[1], shelf)
        in_front = (FRONT_X - 0.025 - BOTTLE_RADIUS, PLACE_XY[1], shelf)
        return [
            NearMiss("bottle_upright_on_the_middle_shelf_where_the_solver_puts_it", put(place), True),
            NearMiss("bottle_lying_on_the_middle_shelf", put((-0.07, -0.05, shelf), lying=True), True),
            NearMiss("bottle_upright_on_the_middle_shelf_door_closed_again", put(place, 0.0), True),
            NearMiss("bottle_lying_half_out_of_the_fridge_on_the_shelf_front", put(across, lying=True), False),
            NearMiss("bottle_2.5cm_in_front_of_the_compartment", put(in_front), False),
            NearMiss("bottle_upright_on_the_upper_shelf", put((*PLACE_XY, SHELF_TOPS[1])), False),
            NearMiss("bottle_upright_in_the_bottom_compartment", put((*PLACE_XY, FLOOR_TOP), door=0.0), False),
            NearMiss("bottle_still_held_on_the_middle_shelf", lambda e: e._hold_bottle(place), False),
            NearMiss("door_barely_open_bottle_still_on_the_table", barely_open, False),
        ]


# ------------------------------------------------------------------------------------------------ solver
def open_top_door(env: PutBottleInFridgeEnv, ex) -> None:
    """RLBench's waypoints 0-3: in front of the top door's handle, onto it and close (the level hand approaching
    along the fridge's +x, the fingers closing round the vertical bar), swing the door open along its arc to
    ``DOOR_SWING``, the hand turning with it, open and back off."""
    state = env.task_state()
    into = state["into"]
    grasps = level_grasps_across(state["handle"], into)
    approaches = [sapien.Pose(g.p - PRE_GRASP * into, g.q) for g in grasps]
    doors = env.door_obstacles()
    handle = tuple(name for name in doors if "handle" in name or "post" in name)
    try:
        swing_by_the_handle(
            ex,
            grasps,
            approaches,
            state["hinge"],
            state["hinge_axis"],
            DOOR_SWING,
            "top_door",
            release_back=RELEASE_BACK,
            door=doors,
            handle=handle,
        )
    except SolverFailed as err:
        # the arm swung the door a little off its planned configuration and the straight back-off met a joint
        # limit: the fingers are open round the bar; back off along a planned path instead
        if not str(err).startswith("retreat_top_door"):
            raise
        here = np_pose(env.agent.tcp)
        back = sapien.Pose(here.p - RELEASE_BACK * here.to_transformation_matrix()[:3, 2], here.q)
        ex.move(back, ignore=handle, label="retreat_top_door_planned")


@register_solver("ManiLong-PutBottleInFridge-v1")
def solve_put_bottle_in_fridge(env: PutBottleInFridgeEnv, ex) -> None:
    """RLBench's waypoints with physical grasps: open the top door by its handle (wp0-3, ``open_top_door``); close
    the hand (the planner's fingers are closed: open ones swept the door and the bottle on planned moves) and take
    it straight down under the opened door's lower edge, then to in front of the bottle, the level hand pointing
    into the fridge; open, onto its body and close (wp4-5); straight up
    until its bottom clears the middle shelf (wp6), straight to in front of the compartment (wp7), straight in
    (wp8), down onto the shelf, open, back out. Every move with the bottle is a straight line in the one hand
    orientation (``HAND_TURNS``), so the arm carries it in a known configuration; the moves after the grasp put the
    bottle, not the TCP, where it belongs (they correct for how it sits in the hand)."""
    open_top_door(env, ex)
    ex.close_gripper(label="close_for_transit")
    state = env.task_state()
    into, place, name = state["into"], state["place"], env.bottle.name
    bottle, grasp = state["bottle"].p, state["bottle_grasp"]
    up = np.array([0.0, 0.0, 1.0])
    lifted = bottle + (SHELF_TOPS[0] + LIFT - bottle[2]) * up  # the bottle's bottom over the shelf's height
    carried = [lifted, place + (LIFT - PLACE_DROP) * up - PRE_INSERT * into, place + (LIFT - PLACE_DROP) * up, place]
    here = np_pose(env.agent.tcp)
    under = Move("under_top_door", sapien.Pose([*here.p[:2], UNDER_DOOR_Z], here.q), linear=True)
    candidates = []
    for turn in HAND_TURNS:
        approach = sapien.Pose(q=[math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2)]).to_transformation_matrix()
        for hand in level_grasps_across(grasp, approach[:3, :3] @ into):
            hand_at = [sapien.Pose(p + BOTTLE_GRASP_Z * up, hand.q) for p in carried]  # upright, as gripped
            back = -PRE_GRASP * hand.to_transformation_matrix()[:3, 2]
            candidates.append(
                [
                    under,
                    Move("above_bottle", sapien.Pose(hand.p + back, hand.q)),
                    Move("grasp_bottle", hand, linear=True, ignore=(name,)),
                    *(
                        Move(label, pose, linear=True, ignore=(name,))
                        for label, pose in zip(
                            ("lift_bottle", "in_front_of_fridge", "insert_bottle", "lower_bottle"), hand_at, strict=True
                        )
                    ),
                ]
            )
    k, straight_lines = choose_feasible(ex, candidates)
    down, above, grasp_move, *carry_moves = candidates[k]
    ex.move(down.pose, linear=True, label=down.label)
    ex.move(above.pose, linear=straight_lines, label=above.label)  # as choose_feasible checked it
    ex.open_gripper(label="open_for_bottle")
    ex.move(grasp_move.pose, linear=True, collision=False, label=grasp_move.label)
    ex.close_gripper(label="close_bottle")
    in_hand = np_pose(env.agent.tcp).inv() * np_pose(env.bottle)
    for move, bottom in zip(carry_moves, carried, strict=True):
        # the TCP that puts the bottle's bottom there, held as it is now
        tcp = sapien.Pose(
            bottom - sapien.Pose(q=move.pose.q).to_transformation_matrix()[:3, :3] @ in_hand.p, move.pose.q
        )
        straight(ex, tcp, move.label, ignore=(name,))
    release_and_retreat(ex, -PRE_INSERT * into, name)
