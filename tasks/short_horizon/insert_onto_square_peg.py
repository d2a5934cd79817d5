"""ManiLong-InsertOntoSquarePeg-v1: put the square ring onto the peg of the asked colour (RLBench
``insert_onto_square_peg``)."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import COLOR_NAMES, COLORS, PALETTE
from manilong_ms.assets.primitives import set_color
from manilong_ms.assets.square_peg import (
    BASE_CENTER,
    BASE_HALF,
    PEG_BOTTOM,
    PEG_HALF_WIDTH,
    PEG_TOP,
    PEG_X,
    PEG_Y,
    RING_HALF_HEIGHT,
    RING_HALF_HOLE,
    RING_HALF_OUTER,
    build_peg,
    build_ring,
    build_stand_base,
    ring_sample_points,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_of, yaw_quat
from manilong_ms.tasks.skills import aim_held_turned, carry, insert_along, lift, release_and_retreat, top_down_grasp

NUM_PEGS = len(PEG_X)
STAND_XY = (-0.01, 0.0)  # centre of the uniform stand position (world)
STAND_XY_RANGE = (0.01, 0.03)  # its half widths
BOUNDARY_CENTER, BOUNDARY_HALF = (0.0, 0.10), (0.20, 0.10)  # RLBench's boundary0, stand frame
DETECTORS = (  # RLBench's four success detectors, peg frame: (centre x, y), (half x, y); z from 0 to DETECTOR_TOP
    ((0.0, 0.020), (0.020, 0.005)),
    ((0.0, -0.023), (0.020, 0.005)),
    ((-0.020, -0.005), (0.005, 0.020)),
    ((0.020, -0.005), (0.005, 0.020)),
)
DETECTOR_TOP = 0.05
PLAY = RING_HALF_HOLE - PEG_HALF_WIDTH  # how far the ring's centre can be off a peg's axis when threaded
GRASP_Z = 0.0115  # TCP height at the grasp: fingertips (9.5 mm below the TCP) 2 mm above the table
ABOVE_RING_Z = 0.108  # RLBench waypoint0
LIFT_Z = 0.22  # RLBench waypoint2
ABOVE_PEG_GAP = 0.015  # the ring's bottom above the peg's top before it is lowered over it
INSERT_Z = 0.12  # the ring's centre when released, 2.5 cm down the peg (RLBench waypoint4: TCP at 0.129)


@register_task("ManiLong-InsertOntoSquarePeg-v1", max_episode_steps=400)
class InsertOntoSquarePegEnv(ManiLongEnv):
    """
    **Task Description:**
    Three square pegs of different colours stand in a row on a base plate and a square ring lies beside them.
    Pick up the ring and put it onto the peg of the asked colour, all the way down (3 physical interactions:
    pre-grasp, grasp, insert). RLBench's 2.5 x 2.5 x 12 cm pegs leave 2.5 mm of play per side in the ring's
    3 x 3 cm hole: enough for a ring held by friction, turned to the peg's yaw, to thread over it and slide down
    when released without jamming.

    **Randomizations:**
    - variation v in 0..19: the target peg, coloured with RLBench colour v, stands in a uniformly chosen one of
      the three places of the row, the two other pegs in the other two with two different random other colours
      (the target is always the same actor, ``target_peg``, so that demonstrations and episodes name it alike);
    - the stand (plate, pegs and the ring's spawn boundary) has a uniform yaw, as in RLBench, and its centre
      uniform in x in [-0.02, 0.0], y in [-0.03, 0.03] (RLBench: anywhere on the workspace). Turned through
      every yaw, the ring's possible centres sweep a disc 0.5 m across, which must fit the xArm7's top-down
      reach at the table (its base at (-0.45, 0, 0)): a ring 0.17 m in front of the base is out of it (the arm
      folds into itself), one at 0.18 m and one at 0.71 m are reached;
    - the ring lies flat in RLBench's 0.40 x 0.20 m boundary beside the plate (stand frame, centred at
      (0, 0.10)) with a uniform yaw, uniformly placed so that its turned bounding box stays inside it.

    **Success Conditions:**
    - RLBench's four detectors around the target peg all overlap the ring, tested with points filling the ring
      at most 2.5 mm apart: 4 x 1 cm boxes, 2 to 2.3 cm from the peg's axis on each of its four sides, from the
      table up to z = 0.05, i.e. the ring is threaded on the target peg and down within 3 cm of the plate's
      top. Nothing needs to be released (RLBench has no ``NothingGrasped`` here).
    """

    level = "SH"
    num_interactions = 3
    variation_names = COLOR_NAMES
    symmetries = {"square_ring": 4, "*_peg*": 4}

    def _load_task(self, options: dict):
        self.stand_base = build_stand_base(self.scene)
        self.target_peg = build_peg(self.scene, "target_peg")
        self.distractor_pegs = [build_peg(self.scene, f"distractor_peg_{k}") for k in range(NUM_PEGS - 1)]
        self.ring = build_ring(self.scene)
        self.ring_points = torch.tensor(ring_sample_points(), dtype=torch.float32, device=self.device)
        self.detector_center = torch.tensor([c for c, _ in DETECTORS], device=self.device)
        self.detector_half = torch.tensor([h for _, h in DETECTORS], device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(STAND_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(STAND_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * math.pi
        c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]

        def place(actor, local: torch.Tensor, z: float, local_yaw: torch.Tensor | float = 0.0) -> None:
            world = xy + torch.cat([c * local[:, :1] - s * local[:, 1:], s * local[:, :1] + c * local[:, 1:]], -1)
            p = torch.cat([world, torch.full((b, 1), z)], -1)
            actor.set_pose(Pose.create_from_pq(p, yaw_quat(yaw + local_yaw)))

        place(self.stand_base, torch.tensor([BASE_CENTER]).expand(b, -1), BASE_HALF[2])
        slot = torch.randint(0, NUM_PEGS, (b,))
        for k, peg in enumerate(self.pegs):
            x = torch.tensor(PEG_X)[(slot + k) % NUM_PEGS]
            place(peg, torch.stack([x, torch.full((b,), PEG_Y)], -1), 0.0)
        ring_yaw = torch.rand(b) * (2 * math.pi)
        reach = RING_HALF_OUTER * (torch.cos(ring_yaw).abs() + torch.sin(ring_yaw).abs())  # turned half box
        room = torch.tensor(BOUNDARY_HALF) - reach[:, None]
        place(self.ring, torch.tensor(BOUNDARY_CENTER) + (2 * torch.rand(b, 2) - 1) * room, RING_HALF_HEIGHT, ring_yaw)
        self.ring.set_linear_velocity(torch.zeros(b, 3))
        self.ring.set_angular_velocity(torch.zeros(b, 3))

        variation = self.variation[env_idx]
        scores = torch.rand(b, len(COLORS))
        scores[torch.arange(b), variation] = 2.0  # sorted last: the first two are distinct other colours
        colors = torch.cat([variation[:, None], scores.argsort(-1)[:, : NUM_PEGS - 1]], -1)
        for k, peg in enumerate(self.pegs):
            set_color(peg, env_idx, PALETTE[colors[:, k]])

    @property
    def pegs(self) -> list[Actor]:
        """The target peg, then the distractors."""
        return [self.target_peg, *self.distractor_pegs]

    def ring_in_peg_frame(self) -> torch.Tensor:
        """The ring's centre in every env's target peg frame, (num_envs, 3)."""
        return points_in_frame(self.target_peg.pose, self.ring.pose.p)

    def detected(self) -> torch.Tensor:
        """Whether each of the target peg's four detectors overlaps the ring, (num_envs, 4)."""
        peg = self.target_peg.pose
        local = points_in_frame(peg, points_to_world(self.ring.pose, self.ring_points))
        in_z = (local[..., 2] >= 0.0) & (local[..., 2] <= DETECTOR_TOP)
        in_xy = ((local[:, :, None, :2] - self.detector_center).abs() <= self.detector_half).all(-1)
        return (in_xy & in_z[..., None]).any(1)

    def evaluate(self):
        ring = self.ring_in_peg_frame()
        on_peg = (ring[:, :2].abs() <= PLAY + 1e-3).all(-1) & (ring[:, 2] > PEG_BOTTOM) & (ring[:, 2] < PEG_TOP)
        return dict(success=self.detected().all(-1), ring_on_target_peg=on_peg)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        info = self.evaluate()
        grasped = self.agent.is_grasping(self.ring)
        peg = self.target_peg.pose
        ring_p = self.ring.pose.p
        above_peg = peg.p + torch.tensor([0.0, 0.0, PEG_TOP + RING_HALF_HEIGHT + ABOVE_PEG_GAP], device=self.device)
        to_ring = torch.linalg.norm(self.agent.tcp.pose.p - ring_p, dim=-1)
        to_above = torch.linalg.norm(ring_p - above_peg, dim=-1)
        to_bottom = (self.ring_in_peg_frame()[:, 2] - PEG_BOTTOM - RING_HALF_HEIGHT).clamp(min=0.0)
        stages = torch.where(info["success"], 3.0, torch.where(info["ring_on_target_peg"], 2.0, grasped.float()))
        distance = torch.where(
            info["success"],
            0.0,
            torch.where(info["ring_on_target_peg"], to_bottom, torch.where(grasped, to_above, to_ring)),
        )
        return stages, distance

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        boxes = [Box(self.stand_base.name, BASE_HALF, np_pose(self.stand_base, env_index))]
        half = (PEG_HALF_WIDTH, PEG_HALF_WIDTH, (PEG_TOP - PEG_BOTTOM) / 2)
        for peg in self.pegs:
            boxes.append(
                Box(peg.name, half, np_pose(peg, env_index) * sapien.Pose(p=[0, 0, (PEG_TOP + PEG_BOTTOM) / 2]))
            )
        ring_half = (RING_HALF_OUTER, RING_HALF_OUTER, RING_HALF_HEIGHT)
        boxes.append(Box(self.ring.name, ring_half, np_pose(self.ring, env_index)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The ring's pose, the target peg's pose and the stand's yaw (the pegs' yaw), for env 0."""
        peg = np_pose(self.target_peg)
        return dict(ring=np_pose(self.ring), peg=peg, stand_yaw=yaw_of(peg.q))

    def near_misses(self) -> list[NearMiss]:
        def put_ring(peg: int, dx: float = 0.0, bottom: float = PEG_BOTTOM, turn: float = 0.0):
            """Lays the ring in env 0 ``dx`` along the row from peg ``peg`` of ``pegs`` (0: the target), its bottom
            at height ``bottom``, turned by ``turn`` from the pegs' yaw."""

            def edit(env: InsertOntoSquarePegEnv) -> None:
                pose = env.pegs[peg].pose
                yaw = yaw_of(pose.q[0].tolist())
                p, q = env.ring.pose.p.clone(), env.ring.pose.q.clone()
                p[0] = pose.p[0] + torch.tensor(
                    [dx * math.cos(yaw), dx * math.sin(yaw), bottom + RING_HALF_HEIGHT], device=p.device
                )
                q[0] = yaw_quat(torch.tensor(yaw + turn))
                env.ring.set_pose(Pose.create_from_pq(p, q))

            return edit

        return [
            NearMiss("threaded_at_the_bottom", put_ring(0), True),
            NearMiss("threaded_off_axis_and_turned", put_ring(0, dx=0.001, turn=math.radians(5)), True),
            NearMiss("threaded_its_bottom_4mm_under_5cm", put_ring(0, bottom=DETECTOR_TOP - 0.004), True),
            NearMiss("threaded_but_held_its_bottom_at_5.5cm", put_ring(0, bottom=DETECTOR_TOP + 0.005), False),
            NearMiss(
                "resting_on_top_of_the_target_peg_turned_45deg", put_ring(0, bottom=PEG_TOP, turn=math.pi / 4), False
            ),
            NearMiss("on_the_plate_its_side_3mm_beside_the_target_peg", put_ring(0, dx=0.04), False),
            NearMiss("threaded_on_a_distractor_peg", put_ring(1), False),
            NearMiss("threaded_on_the_other_distractor_peg", put_ring(2), False),
        ]


@register_solver("ManiLong-InsertOntoSquarePeg-v1")
def solve_insert_onto_square_peg(env: InsertOntoSquarePegEnv, ex) -> None:
    """RLBench's five waypoints: above the ring, grasp it across its outer width (top-down, at its centre, the
    fingers closing along the ring's side nearest the row of pegs, so that they stay off the plate), lift, over
    the target peg with the wrist turned by the smallest angle that squares the ring to the peg (the ring's
    90 degree symmetry), lower it 2.5 cm over the peg, release it to slide down; then retreat upwards."""
    state = env.task_state()
    ring, peg, stand_yaw = state["ring"], state["peg"].p, state["stand_yaw"]
    closing = stand_yaw + _wrap_quarter(yaw_of(ring.q) - stand_yaw)
    yaw = closing + math.pi / 2  # top_down_quat(yaw) closes the fingers along yaw - pi/2
    top_down_grasp(ex, [*ring.p[:2], GRASP_Z], yaw, ABOVE_RING_Z, "ring")
    here = np_pose(env.agent.tcp)
    lift(ex, sapien.Pose([*here.p[:2], LIFT_Z], here.q), "ring")
    above_z = PEG_TOP + RING_HALF_HEIGHT + ABOVE_PEG_GAP
    turn = _wrap_quarter(stand_yaw - yaw_of(np_pose(env.ring).q))
    turns = [turn + k * math.pi / 2 for k in (0, -1, 1, 2)]  # the executor tries the smallest turn first
    carry(ex, env.ring, aim_held_turned(ex, env.ring, [*peg[:2], above_z], turns), "peg")
    insert_along(ex, [0.0, 0.0, -1.0], above_z - INSERT_Z, "ring")
    release_and_retreat(ex, [0.0, 0.0, LIFT_Z - INSERT_Z], "ring")


def _wrap_quarter(angle: float) -> float:
    """``angle`` modulo a quarter turn, into [-pi/4, pi/4)."""
    return (angle + math.pi / 4) % (math.pi / 2) - math.pi / 4
