"""ManiLong-PutGroceriesInCupboard-v1: put the chosen grocery on the cupboard's bottom shelf (RLBench
``put_groceries_in_cupboard``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.groceries import (
    GROCERIES,
    CupboardParams,
    build_cupboard,
    build_grocery,
    grocery_surface_points,
)
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import sample_separated_xy, top_down_grasps, yaw_of, yaw_quat
from manilong_ms.tasks.skills import (
    Move,
    feasible,
    go,
    insert_along,
    lift,
    release_and_retreat,
    side_grasp_quat,
    top_down_grasp,
)
from manilong_ms.tasks.solver import SolverFailed

CUPBOARD = CupboardParams()
CUPBOARD_XY = (0.36, 0.0)
CUPBOARD_XY_RANGE = (0.02, 0.08)  # half widths of the uniform cupboard position
CUPBOARD_YAW_RANGE = math.pi / 12
SPAWN_LOW, SPAWN_HIGH = (-0.25, -0.42), (0.06, 0.42)  # the groceries' centres
ITEM_MIN_DIST = 0.12  # between the centres of any two groceries but the crackers
CRACKERS_MIN_DIST = 0.15  # between the crackers' centre and any other's
SUCCESS_HEIGHT = 0.03  # the success volume: the bottom shelf's inner footprint, this tall above its surface
GRASP_DEPTH = 0.02  # the TCP this far below an item's top: the pads hold it 1-3 cm down, the palm clears it
TRANSIT_CLEARANCE = 0.01  # a carried item's lowest possible point clears the tallest other item by this much
DROP = 0.02  # a carried item's lowest point is brought this far above the shelf and released
INSERT_DEPTH = 0.05  # the TCP goes this far past the cupboard's front plane ...
BACK_GAP = 0.01  # ... unless the item's far end would come closer than this to the back wall
FRONT_GAP = 0.03  # before the insertion the item's far end is this far in front of the front plane
SHELF_CLEARANCE = 0.01  # the inserted item passes the shelves' front edges this far off
MAX_PITCH = 30  # degrees: the steepest insertion
FRONT = -CUPBOARD.depth / 2  # the cupboard's front plane, cupboard frame x
BACK = CUPBOARD.depth / 2 - CUPBOARD.plate - BACK_GAP  # where an inserted item's far end stops
CAN_GRASP_TURNS = (0, 1, -1, 2, -2, 3, -3, 4)
"""A can's top-down grasps: the closing axis across the cupboard's axis turned by these multiples of pi/8, in the
order of preference (the first keeps the hand's turn into the cupboard smallest)."""
HAND_ZONES = (((0.011, 0.066), -0.0095), ((0.032, 0.104), 0.037), ((0.07, 0.07), 0.10))
"""The open hand at a top-down grasp, as rectangles about the TCP axis: (half extents across and along the
closing axis, height above the TCP of their lowest point): the fingers, the palm, the wrist. No item taller than
that may stand within ``HAND_MARGIN`` of one (its footprint taken as its circumscribed circle)."""
HAND_MARGIN = 0.01
TOP_DOWN_REACH = (0.83, 0.53)
"""(m, m per m): the xArm7 reaches a top-down TCP at every yaw within 0.83 - 0.53 z of its base's axis at height z
(measured: 0.69 m at 0.27 m, 0.62 m at 0.41 m, whatever the bearing; 1 cm less here)"""
LAYOUT_TRIES = 50


def item_corners(k: int) -> np.ndarray:
    """(8, 3) corners of the box around grocery ``k`` in its frame."""
    return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * GROCERIES[k].half_size


def transit_height(k: int) -> float:
    """TCP height at which grocery ``k``, held ``GRASP_DEPTH`` below its top, clears every other grocery standing
    on the table whatever way the hand turns it (its farthest corner from the TCP hangs straight down)."""
    hx, hy, hz = GROCERIES[k].half_size
    reach = math.sqrt(hx**2 + hy**2 + (2 * hz - GRASP_DEPTH) ** 2)
    return max(g.size[2] for i, g in enumerate(GROCERIES) if i != k) + TRANSIT_CLEARANCE + reach


@register_task("ManiLong-PutGroceriesInCupboard-v1", max_episode_steps=900)
class PutGroceriesInCupboardEnv(ManiLongEnv):
    """
    **Task Description:**
    Nine groceries stand on the table in front of an open-front cupboard. Pick up the chosen one and put it on
    the cupboard's bottom shelf (3 physical interactions: pre-grasp, grasp, place).

    The groceries are boxes and cylinders of the nominal sizes of RLBench's YCB objects (RLBench's model is
    missing), 0.1-0.4 kg (YCB's masses, capped at 0.4 kg), friction 1: crackers 16 x 6 x 21 cm, chocolate jello
    11 x 3.5 x 8.9 cm and strawberry jello 8.5 x 2.8 x 7.3 cm (both standing on a long edge: lying flat, both
    their sides are wider than the gripper's 8 cm stroke), soup 6.6 cm across x 10.1 cm, tuna 7 cm across x
    3.35 cm and coffee 7 cm across x 14 cm (YCB's 8.6 and 10.2 cm diameters are wider than the stroke, and a can
    cannot be held across its height), spam 10 x 5 x 8 cm, mustard 9.5 x 5.8 x 19 cm (a box), sugar
    9 x 4 x 17.5 cm. Every item's canonical grasp is top-down, 2 cm below its top, across its narrowest
    horizontal side (a can's: across the cupboard's axis, or turned by multiples of pi/8 where a neighbour is
    in the way).

    The cupboard (0.30 wide x 0.25 deep x 0.62 tall, open at the front; RLBench's estimate is 0.45 m tall) has
    a closed 0.22 m plinth whose top is the bottom shelf, a middle shelf 0.25 m above it and a 0.12 m top
    compartment. The raised bottom shelf lets the held item go in above every item standing on the table (the
    tallest is 21 cm): the xArm7 lifts it clear of them, turns it to point into the cupboard and moves it
    straight in through the open front, pitched down by up to 16 degrees from the height the lift needs, so
    the item ends up lying on its side, which RLBench's overlap test counts.

    **Randomizations:**
    - variation v chooses the grocery (RLBench's order: crackers, chocolate jello, strawberry jello, soup, tuna,
      spam, coffee, mustard, sugar);
    - the cupboard's centre is uniform in x in [0.34, 0.38], y in [-0.08, 0.08] and its yaw uniform in +-pi/12,
      its open front facing the robot (RLBench turns the whole task by up to +-1 rad): there the xArm7 (base at
      (-0.45, 0, 0)) reaches into the bottom shelf, its TCP ending 5 cm past the front plane (3 cm with the
      crackers), 0.69-0.77 m from the base's axis and 0.27-0.36 m above the table, where it is nearly stretched;
    - all nine groceries stand upright with uniform yaw, their centres uniform in x in [-0.25, 0.06], y in
      [-0.42, 0.42] (the xArm7's top-down reach, clear of the cupboard), at least 12 cm apart and at least
      15 cm from the crackers' centre (sampled first). RLBench samples them over the whole workspace at least
      10 cm apart and not overlapping; these distances keep the footprints and the open fingers clear of the
      neighbours, and the region always fits them. As RLBench's reset retries until its waypoints are
      reachable, the layout is drawn again (up to 50 times; about 1.7 draws on average for the short boxes)
      until the open hand of the chosen grocery's grasp (fingers, palm, wrist) is clear of taller neighbours and
      the grocery stands within the arm's top-down reach at the height it is lifted to (0.62-0.69 m from the
      base's axis).

    **Success Conditions:**
    - the chosen grocery overlaps the bottom shelf's volume (the shelf's inner footprint, from the front plane
      to the back wall, 3 cm tall above the shelf; RLBench's ``success`` proximity sensor, whose size is
      unknown), tested with points on its surface at most 1 cm apart, in any orientation (RLBench's test is an
      overlap: standing, lying, upside down or tilted counts), and
    - no grocery is grasped.
    """

    level = "SH"
    num_interactions = 3
    variation_names = tuple(g.name.replace("_", " ") for g in GROCERIES)
    symmetries = {g.name: 0 for g in GROCERIES if g.cylinder}

    def _load_task(self, options: dict):
        self.cupboard = build_cupboard(self.scene, "cupboard", CUPBOARD)
        self.items = [build_grocery(self.scene, g) for g in GROCERIES]
        clouds = [torch.tensor(grocery_surface_points(g), dtype=torch.float32) for g in GROCERIES]
        n = max(len(c) for c in clouds)  # padded by repeating a point, so that one tensor holds them all
        self.item_points = torch.stack([torch.cat([c, c[:1].expand(n - len(c), -1)]) for c in clouds]).to(self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(CUPBOARD_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(CUPBOARD_XY_RANGE)
        cupboard_yaw = (2 * torch.rand(b) - 1) * CUPBOARD_YAW_RANGE
        self.cupboard.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(cupboard_yaw)))
        # as RLBench's reset retries until its waypoints are reachable: the layout is drawn again until the chosen
        # grocery can be grasped top-down with the hand clear of its neighbours, and lifted to its transit height
        target = self.variation.index_select(0, env_idx)
        item_xy, item_yaw = torch.zeros(b, len(GROCERIES), 2), torch.zeros(b, len(GROCERIES))
        pending = torch.ones(b, dtype=torch.bool)
        for _ in range(LAYOUT_TRIES):
            xy_try, yaw_try = self._sample_groceries(b)
            item_xy = torch.where(pending[:, None, None], xy_try, item_xy)
            item_yaw = torch.where(pending[:, None], yaw_try, item_yaw)
            clear = self.clear_grasps(target, item_xy, item_yaw, cupboard_yaw)[1].any(-1)
            pending &= ~(clear & self.within_reach(target, item_xy))
            if not pending.any():
                break
        else:
            raise RuntimeError(f"no layout with a clear grasp in {LAYOUT_TRIES} tries")
        for k, (actor, grocery) in enumerate(zip(self.items, GROCERIES, strict=True)):
            z = torch.full((b, 1), grocery.half_size[2])
            actor.set_pose(Pose.create_from_pq(torch.cat([item_xy[:, k], z], -1), yaw_quat(item_yaw[:, k])))
            actor.set_linear_velocity(torch.zeros(b, 3))
            actor.set_angular_velocity(torch.zeros(b, 3))

    @staticmethod
    def _sample_groceries(b: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(b, 9, 2) positions and (b, 9) yaws of the groceries: the crackers, the largest, first."""
        crackers = sample_separated_xy(b, 1, SPAWN_LOW, SPAWN_HIGH, 0.0)
        others = sample_separated_xy(
            b, len(GROCERIES) - 1, SPAWN_LOW, SPAWN_HIGH, ITEM_MIN_DIST, crackers[:, 0], CRACKERS_MIN_DIST
        )
        return torch.cat([crackers, others], 1), torch.rand(b, len(GROCERIES)) * (2 * math.pi)

    @staticmethod
    def within_reach(target: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """Whether grocery ``target`` (B,) at ``xy`` (B, 9, 2) stands where the arm reaches it top-down at its
        ``transit_height`` (``TOP_DOWN_REACH``), (B,)."""
        chosen = torch.nn.functional.one_hot(target, len(GROCERIES)).to(xy.dtype)
        transit = torch.tensor([transit_height(k) for k in range(len(GROCERIES))], device=xy.device)
        base = torch.tensor(ROBOT_BASE.p[:2], dtype=xy.dtype, device=xy.device)
        distance = torch.linalg.norm((xy * chosen[..., None]).sum(1) - base, dim=-1)
        return distance <= TOP_DOWN_REACH[0] - TOP_DOWN_REACH[1] * (transit * chosen).sum(-1)

    @staticmethod
    def clear_grasps(
        target: torch.Tensor, xy: torch.Tensor, yaw: torch.Tensor, cupboard_yaw: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The top-down grasps of grocery ``target`` (B,) standing at ``xy`` (B, 9, 2) with ``yaw`` (B, 9) among
        the others: (B, 8) ``top_down_quat`` yaws, a box's closing across its narrow side (all eight the same),
        a can's ``CAN_GRASP_TURNS`` from across the cupboard's axis (``cupboard_yaw`` (B,)), and (B, 8) whether
        the open hand there is clear of the other groceries (``HAND_ZONES``)."""
        chosen = torch.nn.functional.one_hot(target, len(GROCERIES)).bool()  # (B, 9); no advanced indexing: slow
        heights = torch.tensor([g.size[2] for g in GROCERIES], device=xy.device)
        radii = torch.tensor([g.footprint_radius for g in GROCERIES], device=xy.device)
        cylinder = (chosen & torch.tensor([g.cylinder for g in GROCERIES], device=xy.device)).any(-1)
        turns = torch.tensor(CAN_GRASP_TURNS, dtype=xy.dtype, device=xy.device) * (math.pi / 8)
        own_yaw = (yaw * chosen).sum(-1)
        yaws = torch.where(cylinder[:, None], cupboard_yaw[:, None] + turns, own_yaw[:, None] + 0 * turns)
        rel = xy - (xy * chosen[..., None]).sum(1, keepdim=True)  # (B, 9, 2): the others about the target
        across = torch.stack([torch.cos(yaws), torch.sin(yaws)], -1)  # (B, Y, 2)
        along = torch.stack([torch.sin(yaws), -torch.cos(yaws)], -1)
        local = torch.stack([rel @ across.transpose(1, 2), rel @ along.transpose(1, 2)], -1).abs()  # (B, 9, Y, 2)
        tcp_z = (heights * chosen).sum(-1) - GRASP_DEPTH
        other = ~chosen
        clear = torch.ones_like(yaws, dtype=torch.bool)
        for half, z in HAND_ZONES:
            gap = torch.linalg.norm((local - torch.tensor(half, device=xy.device)).clamp(min=0.0), dim=-1)
            taller = other & (heights[None] > (tcp_z + z)[:, None])  # (B, 9)
            clear &= ~((gap < radii[None, :, None] + HAND_MARGIN) & taller[..., None]).any(1)
        return yaws, clear

    # ------------------------------------------------------------------ state
    def target_pose(self) -> Pose:
        """The pose of every env's chosen grocery."""
        raw = torch.zeros(self.num_envs, 7, device=self.device)
        for k in self.variation.unique().tolist():  # only the chosen ones: a CPU env reads each pose from PhysX
            raw = torch.where((self.variation == k)[:, None], self.items[k].pose.raw_pose, raw)
        return Pose.create(raw)

    def _in_cupboard_box(self, half, center) -> torch.Tensor:
        """Whether any of the chosen grocery's surface points lies in the box (half size, centre) of each env's
        cupboard frame, (num_envs,)."""
        world = points_to_world(self.target_pose(), self.item_points.index_select(0, self.variation))
        local = points_in_frame(self.cupboard.pose, world) - torch.tensor(center, device=self.device)
        return (local.abs() <= torch.tensor(half, device=self.device)).all(-1).any(-1)

    def on_bottom_shelf(self) -> torch.Tensor:
        """Whether the chosen grocery overlaps the success volume on the bottom shelf, (num_envs,)."""
        (hx, hy, _), (cx, cy, _) = CUPBOARD.bottom_compartment()
        half = (hx, hy, SUCCESS_HEIGHT / 2)
        return self._in_cupboard_box(half, (cx, cy, CUPBOARD.bottom_shelf + SUCCESS_HEIGHT / 2))

    def evaluate(self):
        on_shelf = self.on_bottom_shelf()
        return dict(
            success=self.unless_grasped(on_shelf, lambda: self.agent.grasped(self.items).any(-1)),
            item_on_shelf=on_shelf,
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the chosen grocery is grasped (distance: the TCP to its grasp point), 1 grasped (its centre to
        the middle of the success volume), 2 through the open front (some of it in the bottom compartment), 3
        success (0)."""
        grasped = self.agent.grasped(self.items)
        held = grasped.gather(1, self.variation[:, None])[:, 0]
        in_compartment = self._in_cupboard_box(*CUPBOARD.bottom_compartment())
        success = self.on_bottom_shelf() & ~grasped.any(-1)
        item = self.target_pose()
        tops = torch.tensor([g.half_size[2] - GRASP_DEPTH for g in GROCERIES], device=self.device)
        top = tops.index_select(0, self.variation)
        zero = torch.zeros_like(top)
        grasp_point = item.p + quaternion_apply(item.q, torch.stack([zero, zero, top], -1))
        to_item = torch.linalg.norm(self.agent.tcp.pose.p - grasp_point, dim=-1)
        _, (cx, cy, _) = CUPBOARD.bottom_compartment()
        middle = torch.tensor([cx, cy, CUPBOARD.bottom_shelf + SUCCESS_HEIGHT / 2], device=self.device)
        goal = self.cupboard.pose.p + quaternion_apply(self.cupboard.pose.q, middle.expand(self.num_envs, -1))
        to_goal = torch.linalg.norm(item.p - goal, dim=-1)
        stages = torch.where(success, 3.0, torch.where(in_compartment, 2.0, torch.where(held, 1.0, 0.0)))
        return stages, torch.where(success, 0.0, torch.where(stages >= 1, to_goal, to_item))

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        cupboard = np_pose(self.cupboard, env_index)
        boxes = [
            Box(f"cupboard_{i}", half, cupboard * sapien.Pose(p=c)) for i, (half, c) in enumerate(CUPBOARD.boxes())
        ]
        for actor, grocery in zip(self.items, GROCERIES, strict=True):
            boxes.append(Box(actor.name, grocery.half_size, np_pose(actor, env_index)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen grocery (index, actor name, pose) and the cupboard's pose, for env 0."""
        k = int(self.variation[0])
        return dict(item=k, name=self.items[k].name, item_pose=np_pose(self.items[k]), cupboard=np_pose(self.cupboard))

    # ------------------------------------------------------------------ near misses
    def _put(self, k: int, local_p, local_q=(1.0, 0.0, 0.0, 0.0)) -> None:
        """Puts env 0's grocery ``k`` at rest at the cupboard-frame pose (``local_p``, ``local_q``); the other
        envs' stay."""
        local = Pose.create_from_pq(torch.tensor([local_p]), torch.tensor([local_q])).to(self.device)
        actor = self.items[k]
        raw = actor.pose.raw_pose.clone()
        raw[0] = (self.cupboard.pose[0] * local).raw_pose[0]
        actor.set_pose(Pose.create(raw))
        linear, angular = actor.linear_velocity.clone(), actor.angular_velocity.clone()
        linear[0], angular[0] = 0.0, 0.0
        actor.set_linear_velocity(linear)
        actor.set_angular_velocity(angular)

    def _rest_on(self, k: int, support: float, x: float, q) -> None:
        """Grocery ``k`` turned by ``q`` in the cupboard frame, its lowest corner on the surface at height
        ``support``, its centre at cupboard-frame ``x``, y = 0."""
        turned = item_corners(k) @ sapien.Pose(q=list(q)).to_transformation_matrix()[:3, :3].T
        self._put(k, [x, 0.0, support - turned[:, 2].min()], q)

    def near_misses(self) -> list[NearMiss]:
        """The chosen grocery standing, lying on its side as the solver leaves it, upside down, or leaning 40
        degrees sideways on the bottom shelf (True: RLBench's test is an overlap, in any orientation); the chosen
        grocery 2.5 cm in front of the shelf volume at the shelf's height, 2.5 cm above it, or on the middle
        shelf, or another grocery on the bottom shelf instead (False)."""
        _, (cx, _, _) = CUPBOARD.bottom_compartment()
        upright, upside_down = (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)
        lying = (math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4), 0.0)  # its top towards the front
        leaning = (math.cos(math.radians(20)), math.sin(math.radians(20)), 0.0, 0.0)  # 40 degrees about its x axis
        flat = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)  # on its broadest side: fits every shelf
        bottom, middle = CUPBOARD.bottom_shelf, CUPBOARD.middle_shelf + CUPBOARD.plate

        def put(shelf: float, q, other: bool = False, in_front: bool = False):
            """An edit: the chosen grocery (or the next one: ``other``) turned by ``q`` on ``shelf``, in the middle
            of the compartment or (``in_front``) upright with its nearest side 2.5 cm in front of the cupboard."""

            def edit(env: PutGroceriesInCupboardEnv) -> None:
                k = (int(env.variation[0]) + other) % len(GROCERIES)
                x = -CUPBOARD.depth / 2 - 0.025 - GROCERIES[k].half_size[0] if in_front else cx
                env._rest_on(k, shelf, x, q)

            return edit

        return [
            NearMiss("standing on the bottom shelf", put(bottom, upright), True),
            NearMiss("lying on its side on the bottom shelf", put(bottom, lying), True),
            NearMiss("upside down on the bottom shelf", put(bottom, upside_down), True),
            NearMiss("leaning 40 degrees sideways on the bottom shelf", put(bottom, leaning), True),
            NearMiss("2.5 cm in front of the shelf volume", put(bottom, upright, in_front=True), False),
            NearMiss("lying flat 2.5 cm above the shelf volume", put(bottom + SUCCESS_HEIGHT + 0.025, flat), False),
            NearMiss("lying flat on the middle shelf", put(middle, flat), False),
            NearMiss("another grocery on the bottom shelf instead", put(bottom, upright, other=True), False),
        ]


@register_solver("ManiLong-PutGroceriesInCupboard-v1")
def solve_put_groceries_in_cupboard(env: PutGroceriesInCupboardEnv, ex) -> None:
    """RLBench's waypoints with a physical grasp: above the chosen grocery, down onto it top-down (waypoint1, its
    grasp point) and close, lift it clear of every other grocery, carry it in front of the cupboard turned to
    point into the bottom shelf, straight in (and down) through the open front (``insertion_line``), open, back
    out along the same line."""
    state = env.task_state()
    k, name, item, cupboard = state["item"], state["name"], state["item_pose"], state["cupboard"]
    xy = torch.stack([a.pose.p[0, :2] for a in env.items])[None].cpu()
    item_yaw = torch.tensor([[yaw_of(np_pose(a).q) for a in env.items]])
    yaws, clear = env.clear_grasps(torch.tensor([k]), xy, item_yaw, torch.tensor([yaw_of(cupboard.q)]))
    yaw = float(yaws[0, int(clear[0].float().argmax())])  # the first clear one (every layout has one)
    top = item.p[2] + GROCERIES[k].half_size[2]
    transit_z = transit_height(k)
    top_down_grasp(ex, [*item.p[:2], top - GRASP_DEPTH], yaw, transit_z, name)
    lift(ex, top_down_grasps([*item.p[:2], transit_z], yaw), name)
    in_hand = np_pose(env.agent.tcp).inv() * np_pose(env.items[k])
    corners = item_corners(k) @ in_hand.to_transformation_matrix()[:3, :3].T + in_hand.p  # TCP frame
    lines = [insertion_line(corners, transit_z, flip) for flip in (False, True)]
    # of the two flips, the first whose carry and insertion the arm can make as straight lines (else as planned)
    ex.planner.set_obstacles([b for b in env.planning_obstacles() if b.name != name])
    moves = [
        [Move("carry", cupboard * a), Move("insert", cupboard * b, collision=False, linear=True)] for a, b in lines
    ]
    q = ex.qpos()
    chosen = next((m for straight in (True, False) for m in moves if feasible(ex.planner, q, m, straight)), moves[0])
    go(ex, [chosen[0].pose], "carry", ignore=(name,))
    # straight along the approach, as far as where the item sits in the hand now allows
    tcp, held = cupboard.inv() * np_pose(env.agent.tcp), cupboard.inv() * np_pose(env.items[k])
    approach = tcp.to_transformation_matrix()[:3, 2]  # cupboard frame
    corners = item_corners(k) @ held.to_transformation_matrix()[:3, :3].T + held.p
    limits = [(BACK - corners[:, 0].max()) / approach[0], (FRONT + INSERT_DEPTH - tcp.p[0]) / approach[0]]
    if approach[2] < -math.sin(math.radians(0.5)):  # pitched down: no lower than half the drop above the shelf
        limits.append((corners[:, 2].min() - CUPBOARD.bottom_shelf - DROP / 2) / -approach[2])
    depth = min(limits)
    if depth < INSERT_DEPTH:
        raise SolverFailed(f"insert: the held item can go only {100 * depth:.1f} cm into the cupboard")
    into = np_pose(env.agent.tcp).to_transformation_matrix()[:3, 2]
    insert_along(ex, into, depth, name)
    release_and_retreat(ex, -depth * into, name)


def insertion_line(corners: np.ndarray, transit_z: float, flip: bool) -> tuple[sapien.Pose, sapien.Pose]:
    """The TCP poses (cupboard frame) at the start and the end of the straight move along the approach that puts
    a held item into the bottom shelf, for the item's corners ``corners`` (8, 3) in the TCP frame and the hand
    pointing into the cupboard with the fingers closing along its width (``flip``: the other way up). The hand
    pitches down by the least whole degree for which the start lies at ``transit_z`` or higher with the item's
    far end ``FRONT_GAP`` in front of the open front, and the item, moving along the approach, clears the front
    edges of the bottom and middle shelves by ``SHELF_CLEARANCE``; the move ends with its lowest corner ``DROP``
    above the shelf and its far end ``BACK_GAP`` from the back wall or the TCP ``INSERT_DEPTH`` past the front."""
    for degrees in range(MAX_PITCH + 1):
        pitch = math.radians(degrees)
        approach = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
        q = side_grasp_quat(approach, [0.0, -1.0 if flip else 1.0, 0.0])
        held = corners @ sapien.Pose(q=q).to_transformation_matrix()[:3, :3].T  # the item about the TCP
        end = np.array(
            [
                min(FRONT + INSERT_DEPTH, BACK - held[:, 0].max()),
                -(held[:, 1].min() + held[:, 1].max()) / 2,
                CUPBOARD.bottom_shelf + DROP - held[:, 2].min(),
            ]
        )
        travel = (end[0] + held[:, 0].max() - FRONT + FRONT_GAP) / math.cos(pitch)
        start = end - travel * approach
        # the item sweeps a band along the approach: the shelves' front edges must lie outside it
        normal = np.array([math.sin(pitch), math.cos(pitch)])  # in the (x, z) plane
        band = (held[:, [0, 2]] + end[[0, 2]]) @ normal
        under = np.dot([FRONT, CUPBOARD.middle_shelf], normal) - band.max()
        over = band.min() - np.dot([FRONT, CUPBOARD.bottom_shelf], normal)
        if start[2] >= transit_z and min(under, over) >= SHELF_CLEARANCE:
            return sapien.Pose(start, q), sapien.Pose(end, q)
    raise SolverFailed(f"no pitch up to {MAX_PITCH} degrees puts the held item through the cupboard's front")
