"""The cup-stacking scene shared by StackCups and StackCupsBlocks: three of RLBench's cups standing on the table, the
base cup coloured by the variation, the nesting success test, stage progress, near misses, planning boxes and task
state (``CupStackingEnv``), and the solver that nests the two other cups in the base cup (``nest_cups``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import COLOR_NAMES, COLORS, PALETTE
from manilong_ms.assets.cups import (
    CUP_HEIGHT,
    CUP_SLATS,
    CUP_TOP_RADIUS,
    NEST_STEP,
    build_cup,
    cup_sample_points,
    wall_radius,
)
from manilong_ms.assets.primitives import set_color
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.sampling import sample_separated_xy, top_down_grasps
from manilong_ms.tasks.skills import approach_and_grasp, lift, place_held, release_and_retreat

NUM_CUPS = 3
SPAWN_LOW, SPAWN_HIGH = (-0.15, -0.25), (0.10, 0.25)
CUP_MIN_DIST = 0.14
SUCCESS_RADIUS = 0.02  # RLBench's cylinder sensor in cup 2: radius 2 cm, 10 cm tall, from 9 mm above its base
SUCCESS_Z = (0.009, 0.109)
GRASP_DEPTH = 0.015  # TCP below the rim: the finger pads (19 mm tall) close on the top of the wall
ABOVE_RIM = 0.05  # RLBench waypoints 0 and 5: about 4 cm above the rim
LIFT_CLEARANCE = 0.03  # a carried cup's base passes this far above the highest rim
RELEASE_DROP = 0.015  # a cup is released this far above where it nests
FINGER_REACH = 0.10  # the open outer finger's far face from the cup axis when pinching the rim


class CupStackingEnv(ManiLongEnv):
    """Three tapered, thin-walled cups (``build_cup``) standing upright and unrotated on the table, at least
    ``CUP_MIN_DIST`` apart, uniformly in x in [-0.15, 0.10], y in [-0.25, 0.25]; the base cup (cup 2) gets the
    variation's colour, cups 1 and 3 random other colours. Success: cups 1 and 3 both overlap RLBench's cylinder
    in cup 2 (``cups_in_base``) and no cup is grasped."""

    level = "LH-1"
    num_interactions = 6
    variation_names = COLOR_NAMES
    symmetries = {"cup_*": 0}
    interchangeable = ("cup_[13]",)

    def _load_task(self, options: dict):
        self.cups = [build_cup(self.scene, f"cup_{k}") for k in (1, 2, 3)]
        self.cup_points = torch.tensor(cup_sample_points(), dtype=torch.float32, device=self.device)

    @property
    def base_cup(self):
        return self.cups[1]

    @property
    def stacked_cups(self):
        return [self.cups[0], self.cups[2]]

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        self._place_cups(env_idx)

    def _place_cups(self, env_idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Stands the cups of envs ``env_idx`` and colours them; returns their positions (b, 3, 2) and colour
        indices (b, 3)."""
        b = len(env_idx)
        xy = sample_separated_xy(b, NUM_CUPS, SPAWN_LOW, SPAWN_HIGH, CUP_MIN_DIST)
        upright = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(b, -1)
        for k, cup in enumerate(self.cups):
            cup.set_pose(Pose.create_from_pq(torch.cat([xy[:, k], torch.zeros(b, 1)], -1), upright))
            cup.set_linear_velocity(torch.zeros(b, 3))
            cup.set_angular_velocity(torch.zeros(b, 3))
        target = self.variation[env_idx]
        first, third = ((target + torch.randint(1, len(COLORS), (b,))) % len(COLORS) for _ in range(2))
        colors = torch.stack([first, target, third], -1)
        for k, cup in enumerate(self.cups):
            set_color(cup, env_idx, PALETTE[colors[:, k]])
        return xy, colors

    def cups_in_base(self) -> torch.Tensor:
        """Whether cups 1 and 3 overlap the success cylinder in cup 2, (num_envs, 2)."""
        base = self.base_cup.pose
        inside = []
        for cup in self.stacked_cups:
            local = points_in_frame(base, points_to_world(cup.pose, self.cup_points))
            radial = torch.linalg.norm(local[..., :2], dim=-1) <= SUCCESS_RADIUS
            inside.append((radial & (local[..., 2] >= SUCCESS_Z[0]) & (local[..., 2] <= SUCCESS_Z[1])).any(-1))
        return torch.stack(inside, -1)

    def evaluate(self):
        nested = self.cups_in_base()
        both = nested.all(-1)
        return dict(
            success=self.unless_grasped(both, lambda: self.agent.grasped(self.cups).any(-1)), num_nested=nested.sum(-1)
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per cup (1 and 3) nested in cup 2 and not held, plus, for the next one: 0 before a cup off the stack
        is grasped (distance: the TCP to the nearest such cup's rim, where it is pinched), 1 one held (its base
        to its nest, ``NEST_STEP`` above the last), 2 held in the cylinder or within 3 cm of the nest
        horizontally and above it; 6 success (0), 5 at most otherwise."""
        grasped = self.agent.grasped(self.cups)
        held = grasped[:, [0, 2]]
        nested = self.cups_in_base()
        placed = nested & ~held
        n = placed.sum(-1)
        success = nested.all(-1) & ~grasped.any(-1)
        p = torch.stack([c.pose.p for c in self.stacked_cups], 1)
        carrying = held.any(-1)
        carried = p.gather(1, held.float().argmax(-1)[:, None, None].expand(-1, 1, 3))[:, 0]
        nest = self.base_cup.pose.p.clone()
        nest[:, 2] = nest[:, 2] + NEST_STEP * (n + 1)
        to_nest = torch.linalg.norm(carried - nest, dim=-1)
        over = (torch.linalg.norm(carried[:, :2] - nest[:, :2], dim=-1) < 0.03) & (carried[:, 2] > nest[:, 2] - 0.01)
        at_nest = carrying & ((nested & held).any(-1) | over)
        rel = self.agent.tcp.pose.p[:, None] - p
        rim = torch.linalg.norm(rel[..., :2], dim=-1) - wall_radius(CUP_HEIGHT - GRASP_DEPTH)
        reach = torch.hypot(rim, rel[..., 2] - (CUP_HEIGHT - GRASP_DEPTH)).masked_fill(placed, torch.inf)
        to_next = reach.min(-1).values.nan_to_num(posinf=0.0)  # 0 once both are placed
        stage = 3 * n + torch.where(carrying, torch.where(at_nest, 2, 1), 0)
        stages = torch.where(success, 6.0, stage.clamp(max=5).float())
        return stages, torch.where(success, 0.0, torch.where(carrying, to_nest, to_next))

    def near_misses(self) -> list[NearMiss]:
        """Cups 1 and 3 nested in cup 2 (True); only cup 1 nested; cup 3 hovering upright in cup 1 with its base
        2.5 cm above the cylinder's top; cup 3 wedged in cup 1's mouth tilted 40 degrees (its base's high edge
        against cup 1's inner wall, its wall on cup 1's rim, its lowest point 1.1 cm above the cylinder); cups 2
        and 3 nested in cup 1 instead (False). Each edit reads env 0's layout when it is made."""
        tilt = math.radians(40)
        upright, tilted = (1.0, 0.0, 0.0, 0.0), (math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0)

        def nest(base: int, placed: dict[int, tuple[float, float, tuple]]):
            """Each cup k of ``placed`` (k: (dx, height, quaternion)) of env 0 ``dx`` along x off cup ``base``'s
            axis, that high above its base, turned by the quaternion."""

            def edit(env: CupStackingEnv) -> None:
                x, y, z = env.cups[base].pose.p[0].tolist()
                for k, (dx, dz, q) in placed.items():
                    raw = env.cups[k].pose.raw_pose.clone()
                    raw[0] = torch.tensor([x + dx, y, z + dz, *q])
                    env.cups[k].set_pose(Pose.create(raw))

            return edit

        first, second = (0.0, NEST_STEP, upright), (0.0, 2 * NEST_STEP, upright)
        hover = (0.0, SUCCESS_Z[1] + 0.025, upright)  # cup 3's base 2.5 cm above the cylinder's top
        wedged = (-0.021, 0.139, tilted)  # leaning to +x: the base's -x edge and the +x wall touch cup 1
        return [
            NearMiss("cups_1_and_3_nested_in_cup_2", nest(1, {0: first, 2: second}), True),
            NearMiss("only_cup_1_nested", nest(1, {0: first}), False),
            NearMiss("cup_3_hovering_2.5cm_above_the_cylinder", nest(1, {0: first, 2: hover}), False),
            NearMiss("cup_3_stuck_tilted_40deg_in_cup_1", nest(1, {0: first, 2: wedged}), False),
            NearMiss("cups_2_and_3_nested_in_cup_1", nest(0, {1: first, 2: second}), False),
        ]

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        half = (CUP_TOP_RADIUS, CUP_TOP_RADIUS, CUP_HEIGHT / 2)
        boxes = [Box(c.name, half, np_pose(c, env_index) * sapien.Pose(p=[0, 0, CUP_HEIGHT / 2])) for c in self.cups]
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        return dict(cups=[np_pose(c) for c in self.cups])


def rim_grasp_direction(
    cup_xy: np.ndarray, place_xy: np.ndarray, beside_cup: list[np.ndarray], beside_place: list[np.ndarray]
) -> np.ndarray:
    """The unit direction from a cup's axis to the point of its rim to pinch. The hand keeps its yaw from the
    grasp to the release over ``place_xy``; of the directions through the middles of the slats (the pads close on
    a flat face) this takes the one that keeps the open outer finger farthest from the axes of the cups standing
    beside the cup (``beside_cup``) and beside the place."""
    best, best_clearance = None, -math.inf
    for a in np.arange(CUP_SLATS) * (2 * math.pi / CUP_SLATS):
        u = np.array([math.cos(a), math.sin(a)])
        gaps = [np.linalg.norm(cup_xy + FINGER_REACH * u - o) for o in beside_cup]
        gaps += [np.linalg.norm(place_xy + FINGER_REACH * u - o) for o in beside_place]
        if min(gaps, default=0.0) > best_clearance:
            best, best_clearance = u, min(gaps, default=0.0)
    return best


def nest_cups(env: CupStackingEnv, ex) -> None:
    """RLBench's five waypoints per cup, cup 1 then cup 3: above the rim, pinch the rim top-down (one finger
    inside the wall, one outside), lift high, above cup 2, lower and release; then retreat upwards."""
    for level, k in enumerate((0, 2), start=1):
        cups = env.task_state()["cups"]
        cup, base = cups[k], cups[1]
        waiting = [cups[i].p[:2] for i in (0, 2)[level:]]  # cups still on the table besides the carried one
        u = rim_grasp_direction(cup.p[:2], base.p[:2], [base.p[:2], *waiting], waiting)
        yaw = math.atan2(u[1], u[0]) + math.pi / 2  # fingers close along u
        grasp = np.array(
            [*(cup.p[:2] + wall_radius(CUP_HEIGHT - GRASP_DEPTH) * u), cup.p[2] + CUP_HEIGHT - GRASP_DEPTH]
        )
        # carry the cup with its base above the highest rim so far
        transit_z = base.p[2] + CUP_HEIGHT + NEST_STEP * (level - 1) + LIFT_CLEARANCE + CUP_HEIGHT - GRASP_DEPTH
        approach = top_down_grasps([*grasp[:2], grasp[2] + GRASP_DEPTH + ABOVE_RIM], yaw)
        approach_and_grasp(ex, top_down_grasps(grasp, yaw), approach, f"cup_{k + 1}")
        lift(ex, top_down_grasps([*grasp[:2], transit_z], yaw), f"cup_{k + 1}")
        # the carried cup's base, not the TCP, over cup 2's axis
        target = [*base.p[:2], base.p[2] + NEST_STEP * level + RELEASE_DROP]
        tcp = place_held(ex, env.cups[k], target, yaw, transit_z, f"cup_2_{level}")
        release_and_retreat(ex, [0.0, 0.0, transit_z - tcp[2]], f"cup_{k + 1}", release=False)
