"""ManiLong-PlaceWineAtRackLocation-v1: lay the wine bottle in the chosen slot of the rack (RLBench
``place_wine_at_rack_location``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.wine_rack import (
    BACK_Y,
    BOARD,
    BOTTLE_HEIGHT,
    BOTTLE_RADIUS,
    BOTTLE_REST_Z,
    DOWEL_RADIUS,
    DOWEL_TOP_Z,
    DOWEL_X,
    DOWEL_Y,
    SLOT_NAMES,
    SLOT_RADIUS,
    SLOT_X,
    SLOT_Y,
    SLOT_Z,
    bottle_sample_points,
    build_bottle,
    build_wine_rack,
    rack_boxes,
)
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_quat
from manilong_ms.tasks.skills import go, insert_along, lift, release_and_retreat, side_grasp_quat

BASE_XY = (-0.06, -0.04)  # the task base's centre (RLBench's is the workspace centre)
BASE_XY_RANGE = (0.02, 0.02)  # half widths of its uniform position
BASE_YAW = math.radians(8)  # its yaw is uniform in BASE_YAW +- BASE_YAW_RANGE
BASE_YAW_RANGE = math.radians(15)
RACK_IN_BASE = (0.0502, 0.275)  # RLBench's rack and bottle positions in the task base frame
BOTTLE_IN_BASE = (0.099, -0.2842)
ALONG_TILT = math.radians(20)  # the most the bottle's axis may lean from the slot's for it to lie in the slot
GRASP_Z = 0.14  # the body grasped side-on 4 cm above its centre of mass (RLBench's waypoint1: the neck, 0.222 m)
PRE_GRASP = 0.06  # back along the approach (RLBench's waypoint0: 5 cm)
ABOVE_Z = 0.27  # the hand turns horizontal over the pre-grasp at about the rest pose's height, then comes down
LIFT_Z = 0.30  # TCP height the upright bottle is lifted to (its bottom 0.16 m above the table) before it is turned
SLIDE = 0.20  # RLBench's waypoint3 -> waypoint4: 0.2 m along the slot
END_GAP = 0.005  # the slide ends with the bottle's bottom this far in front of the back board
SLIDE_DZ = 0.04  # the bottle's axis this far above its resting height while it slides (2.4 cm over the dowels)
PLACE_DZ = 0.003  # ... and this far above it when released
TURN_DZ = 0.10  # the bottle is turned horizontal this far above the start of the slide
RETREAT_BACK, RETREAT_UP = 0.08, 0.06  # the open hand backs out along the bottle, towards its neck, and up
END_Y = BACK_Y - BOARD / 2 - END_GAP  # rack-frame y of the bottle's bottom at the end of the slide


@register_task("ManiLong-PlaceWineAtRackLocation-v1", max_episode_steps=800)
class PlaceWineAtRackLocationEnv(ManiLongEnv):
    """
    **Task Description:**
    A wine bottle stands upright on the table beside a two-layer wine rack. Pick the bottle up, turn it horizontal
    and slide it bottom first into the chosen slot of the rack's top layer, then let go (3 physical interactions:
    grasp, turn and slide in, release).

    The rack is RLBench's (0.33 x 0.24 x 0.13 m, two layers of six dowels 6 cm apart, slots running along the
    rack's y axis), with its side boards lowered to the dowel tops (see ``assets/wine_rack.py``); the bottle is
    RLBench's pair of cylinders (6 x 18 cm body, 2.4 x 7.3 cm neck), 0.3 kg, held by friction. RLBench welds its
    0.54 kg bottle to the gripper by the neck; held physically by the 2.4 cm neck, the bottle turns in the
    fingers as soon as it leans (its weight's 0.37 N m about the fingers' closing axis is more than the pads'
    friction holds), so the demonstrations grasp the body, 4 cm above its centre of mass (0.13 N m).

    **Randomizations:**
    - variation v in {middle, left, right} chooses the slot (RLBench's ``success_{middle,left,right}``: the
      grooves at rack x 0.001, 0.120 and -0.115; at yaw 0 the middle one, the one furthest from the robot and the
      one nearest to it);
    - as in RLBench only the task base is random, and the rack and the bottle keep RLBench's places in it (the
      rack centred at (0.050, 0.275), the bottle upright at (0.099, -0.284)). The base's centre is uniform in
      x in [-0.08, -0.04], y in [-0.06, -0.02] and its yaw uniform in [-7, 23] degrees (8 +- 15). RLBench centres
      the base on the workspace and turns it by up to +-pi/4. For the xArm7 (base at (-0.45, 0, 0), about
      0.65 m of reach with the gripper pointing down) the far slot and the bottle pull opposite ways: turning the
      base brings one nearer and takes the other away. This range keeps the end of the slide into the far slot
      within 0.64 m of the robot's base and the bottle at least 0.53 m from it (nearer, straight paths from the
      rest pose down to its low side grasp fail, and only a free RRT-Connect path gets there).

    **Success Conditions:**
    - the bottle overlaps the chosen slot's volume (RLBench's cylinder sensor: radius 2 cm, 0.2 m long along the
      slot from 1.2 cm in front of the back board, its axis 0.113 m above the table), tested with points filling
      the bottle at most 1 cm apart, and it lies along the slot: its axis within 20 degrees of the slot's
      (RLBench's sensor alone would also take a bottle standing upright on the slot), and
    - the bottle is not grasped.
    """

    level = "SH"
    num_interactions = 3
    variation_names = SLOT_NAMES
    symmetries = {"wine_bottle": 0}

    def _load_task(self, options: dict):
        self.rack = build_wine_rack(self.scene, "wine_rack")
        self.bottle = build_bottle(self.scene, "wine_bottle")
        self.bottle_points = torch.tensor(bottle_sample_points(), dtype=torch.float32, device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(BASE_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(BASE_XY_RANGE)
        base = Pose.create_from_pq(
            torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(BASE_YAW + (2 * torch.rand(b) - 1) * BASE_YAW_RANGE)
        )
        self.rack.set_pose(base * Pose.create_from_pq(torch.tensor([[*RACK_IN_BASE, 0.0]])))
        self.bottle.set_pose(base * Pose.create_from_pq(torch.tensor([[*BOTTLE_IN_BASE, 0.0]])))
        self.bottle.set_linear_velocity(torch.zeros(b, 3))
        self.bottle.set_angular_velocity(torch.zeros(b, 3))

    def _slot_x(self) -> torch.Tensor:
        return torch.tensor(SLOT_X, device=self.device)[self.variation]

    def _bottle_bottom_local(self) -> torch.Tensor:
        """Rack-frame centre of the bottle's bottom face, (num_envs, 3)."""
        return points_in_frame(self.rack.pose, self.bottle.pose.p)

    def bottle_in_slot(self) -> torch.Tensor:
        """Whether any of the bottle's sample points lies in the chosen slot's cylinder, (num_envs,)."""
        local = points_in_frame(self.rack.pose, points_to_world(self.bottle.pose, self.bottle_points))
        radial = torch.hypot(local[..., 0] - self._slot_x()[:, None], local[..., 2] - SLOT_Z)
        inside = (radial <= SLOT_RADIUS) & (local[..., 1] >= SLOT_Y[0]) & (local[..., 1] <= SLOT_Y[1])
        return inside.any(-1)

    def bottle_along_slot(self) -> torch.Tensor:
        """Whether the bottle's axis lies within ``ALONG_TILT`` of the slots' direction (either way), (num_envs,)."""
        up = torch.tensor([0.0, 0.0, 1.0], device=self.device).expand(self.num_envs, -1)
        along = torch.tensor([0.0, 1.0, 0.0], device=self.device).expand(self.num_envs, -1)
        axis, slot = quaternion_apply(self.bottle.pose.q, up), quaternion_apply(self.rack.pose.q, along)
        return (axis * slot).sum(-1).abs() >= math.cos(ALONG_TILT)

    def evaluate(self):
        in_slot = self.bottle_in_slot()
        along = self.bottle_along_slot()
        return dict(
            success=self.unless_grasped(in_slot & along, lambda: self.agent.is_grasping(self.bottle)),
            bottle_in_slot=in_slot,
            bottle_along_slot=along,
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the grasp, 1 grasped, 2 the bottle lying along the chosen slot with its bottom over the slot
        (from the start to the end of the slide and at most 5 cm above the resting line, each within 1 cm), 3
        success; the distance from the TCP to the grasp point (the body's middle), then from the bottle's bottom to
        the start of the slide, then to its resting place at the back of the slot."""
        grasped = self.agent.is_grasping(self.bottle)
        bottom = self._bottle_bottom_local()
        slot_x = self._slot_x()
        start = torch.stack(
            [slot_x, torch.full_like(slot_x, END_Y - SLIDE), torch.full_like(slot_x, BOTTLE_REST_Z + SLIDE_DZ)], -1
        )
        end = torch.stack([slot_x, torch.full_like(slot_x, END_Y), torch.full_like(slot_x, BOTTLE_REST_Z)], -1)
        off_line = torch.hypot(bottom[:, 0] - slot_x, bottom[:, 2] - BOTTLE_REST_Z)
        near = 0.01  # tolerance on each of those bounds
        over_slot = (
            (bottom[:, 1] >= END_Y - SLIDE - near) & (bottom[:, 1] <= END_Y + END_GAP) & (off_line <= SLIDE_DZ + near)
        )
        along = self.bottle_along_slot()
        success = self.bottle_in_slot() & along & ~grasped
        at_slot = over_slot & along
        stages = torch.where(success, 3.0, torch.where(at_slot, 2.0, torch.where(grasped, 1.0, 0.0)))
        middle = torch.tensor([0.0, 0.0, GRASP_Z], device=self.device).expand(self.num_envs, -1)
        grasp_point = self.bottle.pose.p + quaternion_apply(self.bottle.pose.q, middle)
        to_grasp = torch.linalg.norm(self.agent.tcp.pose.p - grasp_point, dim=-1)
        to_start = torch.linalg.norm(bottom - start, dim=-1)
        to_end = torch.linalg.norm(bottom - end, dim=-1)
        distance = torch.where(
            stages >= 3, 0.0, torch.where(stages >= 2, to_end, torch.where(grasped, to_start, to_grasp))
        )
        return stages, distance

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        rack = np_pose(self.rack, env_index)
        boxes = [Box(f"rack_board_{i}", half, rack * pose) for i, (half, pose) in enumerate(rack_boxes())]
        for i, top in enumerate(DOWEL_TOP_Z):  # each layer's dowels as one slab
            half = ((DOWEL_X[-1] - DOWEL_X[0]) / 2 + DOWEL_RADIUS, (DOWEL_Y[1] - DOWEL_Y[0]) / 2, DOWEL_RADIUS)
            center = [(DOWEL_X[0] + DOWEL_X[-1]) / 2, (DOWEL_Y[0] + DOWEL_Y[1]) / 2, top - DOWEL_RADIUS]
            boxes.append(Box(f"rack_dowels_{i}", half, rack * sapien.Pose(p=center)))
        bottle = np_pose(self.bottle, env_index) * sapien.Pose(p=[0.0, 0.0, BOTTLE_HEIGHT / 2])
        boxes.append(Box(self.bottle.name, (BOTTLE_RADIUS, BOTTLE_RADIUS, BOTTLE_HEIGHT / 2), bottle))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen slot (index), the bottle's pose (origin at its bottom), the grasp point, the rack's pose,
        the slots' direction (rack +y, the way the bottle slides in) and the world positions of the bottle's bottom
        at the start and the end of the slide and where it is let go, for env 0."""
        k = int(self.variation[0])
        rack, bottle = np_pose(self.rack), np_pose(self.bottle)

        def at(y: float, dz: float) -> np.ndarray:
            return (rack * sapien.Pose(p=[SLOT_X[k], y, BOTTLE_REST_Z + dz])).p

        return dict(
            slot=k,
            bottle=bottle,
            grasp_point=(bottle * sapien.Pose(p=[0.0, 0.0, GRASP_Z])).p,
            rack=rack,
            slot_direction=rack.to_transformation_matrix()[:3, 1],
            slide_start=at(END_Y - SLIDE, SLIDE_DZ),
            slide_end=at(END_Y, SLIDE_DZ),
            release=at(END_Y, PLACE_DZ),
        )

    # ------------------------------------------------------------------ near misses
    def _put_bottle(self, x: float, y: float, z: float, pitch: float = 0.0) -> None:
        """Puts env 0's bottle with its bottom at rack-frame (x, y, z), lying along the slot with its neck towards
        -y and tilted neck up by ``pitch`` (pi/2: standing upright)."""
        a = (math.pi / 2 - pitch) / 2
        local = Pose.create_from_pq(torch.tensor([[x, y, z]]), torch.tensor([[math.cos(a), math.sin(a), 0.0, 0.0]]))
        raw = self.bottle.pose.raw_pose.clone()
        raw[0] = (self.rack.pose[0] * local.to(self.device)).raw_pose[0]
        self.bottle.set_pose(Pose.create(raw))

    def near_misses(self) -> list[NearMiss]:
        def slot(env) -> int:
            return int(env.variation[0])

        def groove_beside(k: int) -> float:  # the groove between the chosen slot and the middle of the rack
            return SLOT_X[k] + math.copysign(0.06, -SLOT_X[k] if k else 1.0)

        z = BOTTLE_REST_Z
        return [
            NearMiss("lying in the chosen slot", lambda e: e._put_bottle(SLOT_X[slot(e)], END_Y, z), True),
            NearMiss("half way into the chosen slot", lambda e: e._put_bottle(SLOT_X[slot(e)], 0.0, z), True),
            NearMiss("lying in the next slot", lambda e: e._put_bottle(SLOT_X[(slot(e) + 1) % 3], END_Y, z), False),
            NearMiss(
                "lying in the groove beside the chosen slot",
                lambda e: e._put_bottle(groove_beside(slot(e)), END_Y, z),
                False,
            ),
            NearMiss(
                "2.5 cm short of the chosen slot",
                lambda e: e._put_bottle(SLOT_X[slot(e)], SLOT_Y[0] - 0.025, z),
                False,
            ),
            NearMiss(
                "standing upright on the chosen slot",
                lambda e: e._put_bottle(SLOT_X[slot(e)], 0.0, DOWEL_TOP_Z[1], math.pi / 2),
                False,
            ),
            NearMiss(
                "in the chosen slot tilted 40 degrees neck up",
                lambda e: e._put_bottle(SLOT_X[slot(e)], END_Y, z, math.radians(40)),
                False,
            ),
            NearMiss(
                "over the chosen slot, 2.5 cm above its volume",
                lambda e: e._put_bottle(SLOT_X[slot(e)], END_Y, SLOT_Z + SLOT_RADIUS + 0.025 + BOTTLE_RADIUS),
                False,
            ),
        ]


def down_quats(direction: np.ndarray) -> list[np.ndarray]:
    """The two TCP quaternions (wxyz) pointing straight down with the fingers closing horizontally across the
    horizontal ``direction``."""
    closing = np.cross([0.0, 0.0, 1.0], direction)
    return [side_grasp_quat(np.array([0.0, 0.0, -1.0]), s * closing) for s in (1.0, -1.0)]


@register_solver("ManiLong-PlaceWineAtRackLocation-v1")
def solve_place_wine_at_rack_location(env: PlaceWineAtRackLocationEnv, ex) -> None:
    """RLBench's waypoints with a physical grasp: the hand turned horizontal over the pre-grasp at about the rest
    pose's height and down beside the bottle (wp0), onto its body and close (wp1), lift (wp2, higher than RLBench's
    2.5 cm so that the bottle turns clear of the table), pitch the hand down there (the bottle horizontal), turn it
    over the start of the slide and lower it there (wp3), slide it 0.2 m along the slot (wp4), lower it onto the
    dowels, open, back out along the bottle and up. The transit moves try a straight TCP line or screw motion first
    (``go``): a free RRT-Connect path, which differs from run to run, is only their fallback.

    The hand approaches the bottle along the line from the robot's base with its fingers closing horizontally and
    its x axis up. Of the two such hands (a half turn apart about the approach) that is the one much nearer the
    rest pose, so a replay that may take either for an open hand takes it too: the other would hold the bottle the
    other way round, and the straight moves that follow the demonstrated hand (the slide) would go the wrong way.
    The poses after the grasp are corrected for how the bottle sits in the hand."""
    state = env.task_state()
    d = state["slot_direction"]
    grasp, name = state["grasp_point"], env.bottle.name
    approach = np.append(grasp[:2] - ROBOT_BASE.p[:2], 0.0)
    approach /= np.linalg.norm(approach)
    q = side_grasp_quat(approach, np.cross(approach, [0.0, 0.0, 1.0]))
    pre_grasp = grasp - PRE_GRASP * approach
    go(ex, [sapien.Pose([*pre_grasp[:2], ABOVE_Z], q)], "above_bottle")
    go(ex, [sapien.Pose(pre_grasp, q)], "pre_grasp")
    ex.move(sapien.Pose(grasp, q), linear=True, collision=False, label="grasp")
    ex.close_gripper(label="close")
    lift(ex, sapien.Pose([*grasp[:2], LIFT_Z], q), name)
    # pitch the hand down about the fingers' axis (the bottle's neck outwards) before turning it about the vertical:
    # the wrist passes its straight, singular pose only in a pure pitch, which a straight TCP path can follow
    pitched = side_grasp_quat(np.array([0.0, 0.0, -1.0]), np.cross(approach, [0.0, 0.0, 1.0]))
    go(ex, [sapien.Pose([*grasp[:2], LIFT_Z], pitched)], "pitch", ignore=(name,))
    in_hand = np_pose(env.agent.tcp).inv() * np_pose(env.bottle)
    # of the two downward hands, the one that holds the bottle's neck towards -d (its bottom leading into the slot)
    down = max(
        down_quats(d), key=lambda dq: -float(np.dot((sapien.Pose(q=dq) * in_hand).to_transformation_matrix()[:3, 2], d))
    )

    def hand_for(bottom: np.ndarray) -> sapien.Pose:
        return sapien.Pose(bottom, down) * sapien.Pose(-in_hand.p)

    start = state["slide_start"]
    go(ex, [hand_for(start + [0.0, 0.0, TURN_DZ])], "turn", ignore=(name,))
    ex.move(hand_for(start), linear=True, collision=False, label="lower_to_slot")
    insert_along(ex, d, SLIDE, name)
    ex.move(hand_for(state["release"]), linear=True, collision=False, label="lower_into_slot")
    release_and_retreat(ex, RETREAT_UP * np.array([0.0, 0.0, 1.0]) - RETREAT_BACK * d, name)
