"""ManiLong-PutMoneyInSafe-v1: take the money off the safe and put it on the chosen shelf (RLBench
``put_money_in_safe``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.safe import (
    DETECTOR_HALF,
    DETECTOR_X,
    FRONT_X,
    MONEY_HALF,
    PLATE,
    ROOF_TOP,
    SAFE_DEPTH,
    SHELF_NAMES,
    SHELF_TOPS,
    build_money,
    build_safe,
    money_sample_points,
    safe_boxes,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.grasps import level_grasps
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_of, yaw_quat
from manilong_ms.tasks.skills import (
    approach_and_grasp,
    go,
    insert_along,
    lift,
    pull_along,
    release_and_retreat,
)

SAFE_XY = (0.30, 0.0)
SAFE_XY_RANGE = (0.02, 0.08)  # half widths of the uniform safe position
SAFE_YAW_RANGE = math.pi / 8
OVERHANG = (0.030, 0.038)  # how far the money's near edge sticks out over the roof's front edge
MONEY_Y_RANGE = 0.05  # half width of the uniform money position along the roof's front edge (safe frame y)
MONEY_YAW_RANGE = math.pi / 18  # the money's yaw relative to the safe
FLAT_TILT = math.radians(20)  # the most the money's thickness axis may lean from vertical for it to be lying
MOUTH_HEIGHT = 0.10  # stage 2: the money's centre less than this above the chosen shelf, in or at its opening
PAD_REACH = 0.0095  # the finger pads end this far past the TCP
GRIP_DEPTH = 0.01  # the TCP this far in from the money's near edge: the pads hold about its last 2 cm
GRASP_TURN = 0.35  # the hand approaches 20 degrees off the edge's normal: head-on, the straight moves after the
# grasp sometimes meet a singularity of the xArm7's shoulder and wrist, stretched out level at the roof's height
PRE_GRASP = 0.10  # pre-grasp and retreat distances along the approach (RLBench's waypoint0 is 12.6 cm out)
LIFT = 0.012  # the money is lifted this far off the roof and carried this far above the shelf into the safe
PRE_INSERT = 0.12  # RLBench's waypoint3 -> waypoint4: 12.6 cm straight into the safe
PLACE_OVERHANG = 0.03  # the money is put down with its near edge this far out of the shelf's front, fingers outside
PLACE_DROP = 0.002  # ... and released this far above the shelf
BACK_OFF = 0.035  # the open fingers back off this far before closing for the push
PUSH_GAP = 0.0025  # the closed fingertips start the push this far in front of the money's near edge
PUSH_TCP_Z = 0.019  # TCP above the shelf for the push: the closed pads span 0.4-3.4 cm, the stack 0-3.2 cm
PUSH_END_X = FRONT_X + 0.003  # TCP at the end of the push (safe frame): the pads' tips 1.25 cm inside the front
PUT_AWAY_X = PUSH_END_X + PAD_REACH + MONEY_HALF[0]
"""Safe-frame x of the money's centre when it has been pushed in (its near edge 1.25 cm inside the front)."""


@register_task("ManiLong-PutMoneyInSafe-v1", max_episode_steps=600)
class PutMoneyInSafeEnv(ManiLongEnv):
    """
    **Task Description:**
    A stack of bank notes lies on the roof of a safe whose door stands open. Pick the money up and put it on the
    chosen shelf inside the safe (3 physical interactions: grasp, place on the shelf, slide it in).

    The safe is RLBench's (0.236 deep x 0.31 wide x 0.495 tall, three shelves with surfaces 0.145 and 0.155 m
    apart) with its door swung fully open, flat beside the front, where RLBench's model has it (its door joint
    at 0 puts the door plate in the front plane beside the body, not at 90 degrees). It stands on a 12 cm
    plinth: a parallel gripper can hold the flat 9.3 x 13.6 x 3.2 cm stack only across its thickness (its other
    sides are wider than the 8 cm opening), which turns the hand's 20.8 cm long side vertical, and without the
    plinth the hand and the xArm7's wrist hit the table at the bottom shelf. RLBench's Panda welds the stack to
    its tilted gripper and slides it in; here the gripper holds it physically and level by the middle of its
    long near edge (RLBench's grasp point is on a short edge), puts it down just inside the front with the
    fingers outside the safe, then slides it further in with the closed fingertips. The stack is a box of
    0.1 kg with friction 1 (RLBench's mesh weighs 0.5 kg, which its weld grasp never feels).

    **Randomizations:**
    - variation v in {bottom, middle, top} chooses the shelf;
    - the safe's centre is uniform in x in [0.28, 0.32], y in [-0.08, 0.08] and its yaw uniform in +-pi/8, the
      opening facing the robot. RLBench turns the safe by any yaw in [0, pi/2] and samples the money anywhere on
      the roof with any yaw in [0, pi/2]: the xArm7 (base at (-0.45, 0, 0), about 0.65 m of reach) has to work
      through the open front and the stack can only be grasped where it sticks out over the roof's front edge.
      The safe stands 0.3 m beyond the workspace centre: the level hand then reaches the 0.63 m high grasp on
      the roof, and at the bottom shelf the arm neither folds into itself nor runs its wrist into a joint limit,
      as it did in trials with the safe 3-15 cm closer;
    - the money lies flat on the roof, long edges along the front, its near edge 3.0-3.8 cm out over the roof's
      front edge (its centre of mass stays over the roof), shifted by up to +-5 cm along the edge and turned by
      up to +-pi/18.

    **Success Conditions:**
    - the money overlaps the chosen shelf's detector (RLBench's 20 x 20 x 1 cm slab lying on the shelf, from
      6 mm inside the front to 2 cm short of the back wall), tested with points filling the stack at most 1 cm
      apart, and it lies on it: its thickness axis leans less than 20 degrees from vertical (RLBench's 1 cm slab
      is meant to reject a stack tipped against the back wall, which a mere overlap of its edge does not), and
    - the money is not grasped.
    """

    level = "SH"
    num_interactions = 3
    variation_names = SHELF_NAMES
    symmetries = {"money": 2}

    def _load_task(self, options: dict):
        self.safe = build_safe(self.scene, "safe")
        self.money = build_money(self.scene, "money")
        self.money_points = torch.tensor(money_sample_points(), dtype=torch.float32, device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(SAFE_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(SAFE_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * SAFE_YAW_RANGE
        safe = Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw))
        self.safe.set_pose(safe)
        overhang = OVERHANG[0] + (OVERHANG[1] - OVERHANG[0]) * torch.rand(b)
        edge_y = (2 * torch.rand(b) - 1) * MONEY_Y_RANGE
        turn = (2 * torch.rand(b) - 1) * MONEY_YAW_RANGE
        center = torch.stack(
            [
                FRONT_X - overhang + MONEY_HALF[0] * torch.cos(turn),
                edge_y + MONEY_HALF[0] * torch.sin(turn),
                torch.full((b,), ROOF_TOP + MONEY_HALF[2]),
            ],
            -1,
        )
        self.money.set_pose(safe * Pose.create_from_pq(center, yaw_quat(turn)))
        self.money.set_linear_velocity(torch.zeros(b, 3))
        self.money.set_angular_velocity(torch.zeros(b, 3))

    def _shelf_top(self) -> torch.Tensor:
        return torch.tensor(SHELF_TOPS, device=self.device)[self.variation]

    def money_on_shelf(self) -> torch.Tensor:
        """Whether any of the money's sample points lies in the chosen shelf's detector slab, (num_envs,)."""
        local = points_in_frame(self.safe.pose, points_to_world(self.money.pose, self.money_points))
        z = local[..., 2] - (self._shelf_top() + DETECTOR_HALF[2])[:, None]
        inside = (
            ((local[..., 0] - DETECTOR_X).abs() <= DETECTOR_HALF[0])
            & (local[..., 1].abs() <= DETECTOR_HALF[1])
            & (z.abs() <= DETECTOR_HALF[2])
        )
        return inside.any(-1)

    def money_flat(self) -> torch.Tensor:
        """Whether the money lies flat (either face up), (num_envs,): its thickness axis within ``FLAT_TILT`` of
        vertical (the safe stands upright)."""
        up = torch.tensor([0.0, 0.0, 1.0], device=self.device).expand(self.num_envs, -1)
        return quaternion_apply(self.money.pose.q, up)[:, 2].abs() >= math.cos(FLAT_TILT)

    def evaluate(self):
        on_shelf = self.money_on_shelf()
        flat = self.money_flat()
        return dict(
            success=self.unless_grasped(on_shelf & flat, lambda: self.agent.is_grasping(self.money)),
            money_on_shelf=on_shelf,
            money_flat=flat,
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the grasp, 1 grasped, 2 the money's centre in the chosen compartment or its opening, 3 success;
        the distance from the TCP to the grasp point, then from the money's centre to where it is put away."""
        grasped = self.agent.is_grasping(self.money)
        local = points_in_frame(self.safe.pose, self.money.pose.p)
        height = local[:, 2] - self._shelf_top()
        at_shelf = (
            (local[:, 0] >= FRONT_X - MONEY_HALF[0])
            & (local[:, 1].abs() <= DETECTOR_HALF[1])
            & (height >= 0)
            & (height <= MOUTH_HEIGHT)
        )
        success = self.money_on_shelf() & self.money_flat() & ~grasped
        stages = torch.where(success, 3.0, torch.where(at_shelf, 2.0, torch.where(grasped, 1.0, 0.0)))
        edge = torch.tensor([-MONEY_HALF[0] + GRIP_DEPTH, 0.0, 0.0], device=self.device).expand(self.num_envs, -1)
        to_grasp = torch.linalg.norm(
            self.agent.tcp.pose.p - self.money.pose.p - quaternion_apply(self.money.pose.q, edge), dim=-1
        )
        goal = torch.stack(
            [torch.full_like(height, PUT_AWAY_X), torch.zeros_like(height), self._shelf_top() + MONEY_HALF[2]], -1
        )
        to_goal = torch.linalg.norm(local - goal, dim=-1)
        return stages, torch.where(stages >= 1, to_goal, to_grasp)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        safe = np_pose(self.safe, env_index)
        boxes = [Box(f"safe_{part}", half, safe * sapien.Pose(p=c)) for part, half, c in safe_boxes()]
        boxes.append(Box(self.money.name, MONEY_HALF, np_pose(self.money, env_index)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen shelf (index) and its surface height, the money's pose, the grasp point (the TCP's place on
        the middle of the money's near edge, world frame) and the safe's pose, for env 0."""
        shelf = int(self.variation[0])
        money = np_pose(self.money)
        return dict(
            shelf=shelf,
            shelf_top=SHELF_TOPS[shelf],
            money=money,
            grasp_point=(money * sapien.Pose(p=[-MONEY_HALF[0] + GRIP_DEPTH, 0.0, 0.0])).p,
            safe=np_pose(self.safe),
        )

    # ------------------------------------------------------------------ near misses
    def _put_money(self, local_p, local_q=(1.0, 0.0, 0.0, 0.0)) -> None:
        """Puts env 0's money at the safe-frame pose (``local_p``, ``local_q``); the other envs' stay."""
        local = Pose.create_from_pq(torch.tensor([local_p]), torch.tensor([local_q])).to(self.device)
        raw = self.money.pose.raw_pose.clone()
        raw[0] = (self.safe.pose[0] * local).raw_pose[0]
        self.money.set_pose(Pose.create(raw))

    def _lying(self, shelf: int, x: float) -> None:
        self._put_money([x, 0.0, SHELF_TOPS[shelf] + MONEY_HALF[2]])

    def _leaning(self, shelf: int, tilt: float) -> None:
        """The money on ``shelf`` with its far edge raised by ``tilt`` (about the safe's y axis), its lowest edge on
        the shelf and its far edge against the back wall."""
        q = [math.cos(tilt / 2), 0.0, -math.sin(tilt / 2), 0.0]
        corners = np.array([[sx, 0.0, sz] for sx in (-1, 1) for sz in (-1, 1)]) * MONEY_HALF
        turned = corners @ sapien.Pose(q=q).to_transformation_matrix()[:3, :3].T
        back = SAFE_DEPTH / 2 - PLATE
        self._put_money([back - turned[:, 0].max(), 0.0, SHELF_TOPS[shelf] - turned[:, 2].min()], q)

    def near_misses(self) -> list[NearMiss]:
        def shelf(env: PutMoneyInSafeEnv) -> int:
            return int(env.variation[0])

        out_of_front = FRONT_X - PLACE_OVERHANG + MONEY_HALF[0]
        in_front = FRONT_X - 0.025 - MONEY_HALF[0]
        return [
            NearMiss("lying on the chosen shelf, pushed in", lambda e: e._lying(shelf(e), PUT_AWAY_X), True),
            NearMiss(
                "lying on the chosen shelf, 3 cm out of its front", lambda e: e._lying(shelf(e), out_of_front), True
            ),
            NearMiss("lying on another shelf", lambda e: e._lying((shelf(e) + 1) % 3, PUT_AWAY_X), False),
            NearMiss("2.5 cm in front of the safe at the chosen shelf", lambda e: e._lying(shelf(e), in_front), False),
            NearMiss(
                "tilted 40 degrees against the back wall", lambda e: e._leaning(shelf(e), math.radians(40)), False
            ),
            NearMiss("standing on its long edge", lambda e: e._leaning(shelf(e), math.pi / 2), False),
        ]


@register_solver("ManiLong-PutMoneyInSafe-v1")
def solve_put_money_in_safe(env: PutMoneyInSafeEnv, ex) -> None:
    """RLBench's waypoints with a physical grasp: in front of the money's near edge (wp0), onto it and close (wp1;
    fingers above and below the stack, the hand level and turned by ``GRASP_TURN`` from the edge's normal), lift
    and pull it off the roof (wp2), in front of the chosen shelf (wp3), straight in and down onto the shelf (wp4),
    open; then back off, close and push the stack further in with the fingertips, retreat. The moves into the
    safe put the money, not the TCP, where it belongs: they correct for how the stack sits in the hand."""
    state = env.task_state()
    safe, grasp, name = state["safe"], state["grasp_point"], env.money.name
    yaw = yaw_of(state["money"].q) + GRASP_TURN
    approach = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    approach_and_grasp(ex, level_grasps(grasp, approach), level_grasps(grasp - PRE_GRASP * approach, approach), name)
    lift(ex, sapien.Pose(grasp + [0.0, 0.0, LIFT], np_pose(env.agent.tcp).q), name)
    pull_along(ex, -approach, PRE_GRASP, f"{name}_off_roof")
    in_hand = np_pose(env.agent.tcp).inv() * np_pose(env.money)
    shelf_top = state["shelf_top"]
    place_x = FRONT_X - PLACE_OVERHANG + MONEY_HALF[0]

    def hand_for(x: float, z: float) -> sapien.Pose:
        return safe * sapien.Pose(p=[x, 0.0, shelf_top + MONEY_HALF[2] + z]) * in_hand.inv()

    go(ex, [hand_for(place_x - PRE_INSERT, LIFT)], "pre_insert", ignore=(name,))
    ex.move(hand_for(place_x, LIFT), linear=True, collision=False, label="insert")
    ex.move(hand_for(place_x, PLACE_DROP), linear=True, collision=False, label="lower")
    into = safe.to_transformation_matrix()[:3, 0]
    release_and_retreat(ex, -BACK_OFF * into, name)
    ex.close_gripper(label="close_for_push")
    edge_x, edge_y, _ = (safe.inv() * np_pose(env.money) * sapien.Pose(p=[-MONEY_HALF[0], 0.0, 0.0])).p
    start_x = edge_x - PAD_REACH - PUSH_GAP
    start = safe * sapien.Pose(p=[start_x, edge_y, shelf_top + PUSH_TCP_Z])
    ex.move(sapien.Pose(start.p, np_pose(env.agent.tcp).q), linear=True, collision=False, label="push_start")
    insert_along(ex, into, PUSH_END_X - start_x, name)
    release_and_retreat(ex, -PRE_GRASP * into, "safe", release=False)
