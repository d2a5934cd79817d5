"""ManiLong-PlaceShapeInShapeSorter-v1: drop the chosen shape through its hole into the shape sorter (RLBench
``place_shape_in_shape_sorter``, PerAct's x2 scale)."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.shape_sorter import (
    FLOOR_THICKNESS,
    HOLES,
    INTERIOR_HALF,
    INTERIOR_TOP,
    PLATE_HALF,
    SHAPE_NAMES,
    SORTER_TOP,
    WALL_HALF_OUTER,
    build_shape,
    build_sorter,
    shape_sample_points,
    shape_specs,
)
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import sample_separated_xy, top_down_grasps, yaw_of, yaw_quat
from manilong_ms.tasks.skills import aim_held_turned, lift, release_and_retreat, top_down_grasp

SORTER_XY = (0.0, -0.22)  # RLBench: (0, -0.15)
SORTER_XY_RANGE = (0.02, 0.01)  # half widths of the uniform sorter position
SORTER_YAW_RANGE = math.pi / 12
SHAPE_SPAWN_LOW, SHAPE_SPAWN_HIGH = (-0.18, 0.02), (0.18, 0.245)  # RLBench's boundary, less a shape's radius
SHAPE_MIN_DIST = 0.09
GRASP_DEPTH = 0.010  # the TCP this far below a shape's top: the finger pads (+-9 mm about the TCP) on its top part
APPROACH = 0.075  # RLBench waypoint0: 7.5 cm above the grasp
ABOVE_HOLE = 0.05  # RLBench waypoint3: the shape's bottom 5 cm above the top plate
INSERT_DEPTH = 0.011  # the shape's bottom this far into its hole (of the plate's 1.2 cm) when it is released
RETREAT = 0.10
OVER_HOLE = 0.01  # a shape within this of its hole's centre (xy) is over it


@register_task("ManiLong-PlaceShapeInShapeSorter-v1", max_episode_steps=600)
class PlaceShapeInShapeSorterEnv(ManiLongEnv):
    """
    **Task Description:**
    A shape sorter (a box with five shaped holes in its top) stands on the table and a cube, a cylinder, a
    triangular prism, a star and a moon lie in front of it. Pick up the chosen shape, turn it to its hole and
    drop it through into the sorter (3 physical interactions: pre-grasp, grasp, insert). PerAct's scale: a 20 x
    20 cm top 14.25 cm high, shapes of 3.5-4.2 cm height and 4.2-6 cm across (PerAct's star and moon collide at
    half their visual size; here both are the visual size). Every hole is its shape's outline grown by 2 mm on
    every side, i.e. 4 mm wider (RLBench's models leave 3-4 mm of play), cut exactly out of the plate, so a shape
    passes only turned to its hole (the star, moon and prism to within about 3 degrees, 1.5 mm off centre at
    most). The shapes weigh 0.05 kg (RLBench: up to 6.6 kg, welded to its gripper) and are held by friction.
    RLBench's sorter is sunk 4.6 cm into the table; this one stands on it, its top as high as RLBench's. Its
    plate's pieces and the shapes generate contacts within 1 mm (ManiSkill: 2 cm): with 2 cm, PhysX's PCM
    contacts threw a shape lowered into its hole out of it (see ``assets/shape_sorter.py``).

    **Randomizations:**
    - variation v in 0..4 chooses the shape (cube, cylinder, triangular prism, star, moon);
    - the sorter's centre is uniform in x in [-0.02, 0.02], y in [-0.23, -0.21] and its yaw in +-pi/12. RLBench
      places it at (0, -0.15) and turns the whole task by any yaw; the xArm7 (base at (-0.45, 0, 0), about
      0.68 m of top-down reach) would lose the far holes and the far side of the spawn boundary, so the yaw is
      limited; and the sorter stands 7 cm further to the right because the Franka hand's body, 21 cm long along
      the fingers' closing direction and 5 cm above the fingertips, would hit the sorter's top when the moon
      (one grasp axis only) lies at the boundary's near edge with that axis along y;
    - all five shapes stand upright with uniform yaw, their centres uniform in x in [-0.18, 0.18],
      y in [0.02, 0.245] (RLBench's 0.42 x 0.30 m boundary at (0, 0.125) less a shape's radius, less 1.5 cm
      more at its near edge for the same reason), at least 9 cm apart (RLBench: 5 cm; 9 cm keeps the open
      fingers, which reach 5.5 cm from the grasp axis, off the neighbouring shapes).

    **Success Conditions:**
    - the chosen shape overlaps the sorter's interior (RLBench's ``success`` sensor): a 16 x 16 cm box on the
      sorter's centre, from the table up to 10 cm, turned with the sorter, tested with 256 points on the shape's
      surface. Nothing needs to be released (RLBench has no ``NothingGrasped`` here).
    """

    level = "SH"
    num_interactions = 3
    variation_names = ("cube", "cylinder", "triangular prism", "star", "moon")
    symmetries = {"cube": 4, "cylinder": 0}

    def _load_task(self, options: dict):
        self.sorter = build_sorter(self.scene)
        self.shapes = [build_shape(self.scene, name) for name in SHAPE_NAMES]
        self.specs = [shape_specs()[name] for name in SHAPE_NAMES]
        self.shape_points = torch.stack([torch.from_numpy(shape_sample_points(n)) for n in SHAPE_NAMES]).to(self.device)
        self.hole_xy_yaw = torch.tensor([HOLES[n] for n in SHAPE_NAMES], device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(SORTER_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(SORTER_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * SORTER_YAW_RANGE
        self.sorter.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw)))
        shape_xy = sample_separated_xy(b, len(SHAPE_NAMES), SHAPE_SPAWN_LOW, SHAPE_SPAWN_HIGH, SHAPE_MIN_DIST)
        shape_yaw = torch.rand(b, len(SHAPE_NAMES)) * (2 * math.pi)
        for k, (shape, spec) in enumerate(zip(self.shapes, self.specs, strict=True)):
            p = torch.cat([shape_xy[:, k], torch.full((b, 1), spec.height / 2)], -1)
            shape.set_pose(Pose.create_from_pq(p, yaw_quat(shape_yaw[:, k])))
            shape.set_linear_velocity(torch.zeros(b, 3))
            shape.set_angular_velocity(torch.zeros(b, 3))

    def _shape_poses(self) -> torch.Tensor:
        """(num_envs, 5, 7) raw poses of the shapes."""
        return torch.stack([shape.pose.raw_pose for shape in self.shapes], 1)

    def shapes_inside(self, raw: torch.Tensor | None = None) -> torch.Tensor:
        """Whether each shape (at ``raw`` poses, default: where they are) overlaps the sorter's interior,
        (num_envs, 5): all five shapes' sample points in one batch (``evaluate`` runs every step)."""
        raw = self._shape_poses() if raw is None else raw
        points = self.shape_points[None].expand(raw.shape[0], -1, -1, -1)  # (num_envs, 5, n, 3)
        world = quaternion_apply(raw[:, :, None, 3:].expand(*points.shape[:-1], 4), points) + raw[:, :, None, :3]
        local = points_in_frame(self.sorter.pose, world)
        in_xy = (local[..., :2].abs() <= INTERIOR_HALF).all(-1)
        return (in_xy & (local[..., 2] >= 0.0) & (local[..., 2] <= INTERIOR_TOP)).any(-1)

    def target_shape_pose(self, raw: torch.Tensor | None = None) -> Pose:
        """The pose of every env's chosen shape."""
        raw = self._shape_poses() if raw is None else raw
        return Pose.create(raw[torch.arange(self.num_envs, device=raw.device), self.variation])

    def target_hole(self) -> torch.Tensor:
        """The chosen shape's hole centre on the plate's top, (num_envs, 3), world frame."""
        hole = self.hole_xy_yaw[self.variation]
        local = torch.cat([hole[:, :2], torch.full_like(hole[:, :1], SORTER_TOP)], -1)
        return self.sorter.pose.p + quaternion_apply(self.sorter.pose.q, local)

    def evaluate(self):
        raw = self._shape_poses()
        inside = self.shapes_inside(raw)
        target = inside.gather(1, self.variation[:, None])[:, 0]
        shape = self.target_shape_pose(raw).p
        over_hole = torch.linalg.norm(shape[:, :2] - self.target_hole()[:, :2], dim=-1) < OVER_HOLE
        return dict(success=target, shape_over_hole=over_hole, other_shape_inside=(inside.sum(-1) - target.long()) > 0)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the chosen shape is grasped (distance: the TCP to the shape), 1 grasped (the shape to 5 cm
        above its hole), 2 grasped and over its hole (its bottom to the interior's top), 3 success (0)."""
        info = self.evaluate()
        grasped = self.agent.grasped(self.shapes).gather(1, self.variation[:, None])[:, 0]
        shape = self.target_shape_pose().p
        half = torch.tensor([spec.height / 2 for spec in self.specs], device=self.device)[self.variation]
        above = self.target_hole() + torch.stack([0 * half, 0 * half, ABOVE_HOLE + half], -1)
        to_shape = torch.linalg.norm(self.agent.tcp.pose.p - shape, dim=-1)
        to_above = torch.linalg.norm(shape - above, dim=-1)
        to_inside = (points_in_frame(self.sorter.pose, shape)[:, 2] - half - INTERIOR_TOP).clamp(min=0.0)
        at_hole = grasped & info["shape_over_hole"]
        stages = torch.where(info["success"], 3.0, torch.where(at_hole, 2.0, torch.where(grasped, 1.0, 0.0)))
        distance = torch.where(at_hole, to_inside, torch.where(grasped, to_above, to_shape))
        return stages, torch.where(info["success"], 0.0, distance)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        top = sapien.Pose(p=[0.0, 0.0, SORTER_TOP / 2])
        boxes = [Box(self.sorter.name, (PLATE_HALF, PLATE_HALF, SORTER_TOP / 2), np_pose(self.sorter, env_index) * top)]
        for shape, spec in zip(self.shapes, self.specs, strict=True):
            lo, hi = spec.outline.min(0), spec.outline.max(0)
            center = sapien.Pose(p=[*((hi + lo) / 2), 0.0])
            boxes.append(Box(shape.name, (*((hi - lo) / 2), spec.height / 2), np_pose(shape, env_index) * center))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen shape (index, spec, pose), its hole (a pose on the plate's top, turned as the hole) and the
        sorter's pose, for env 0."""
        k = int(self.variation[0])
        sorter = np_pose(self.sorter)
        x, y, yaw = HOLES[SHAPE_NAMES[k]]
        hole = sorter * sapien.Pose(p=[x, y, SORTER_TOP], q=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        return dict(shape=k, spec=self.specs[k], shape_pose=np_pose(self.shapes[k]), hole=hole, sorter=sorter)

    def near_misses(self) -> list[NearMiss]:
        """The chosen shape on the sorter's floor under its hole; upside down in a corner inside; through its
        hole with its bottom 5 mm into the interior; resting on the top plate over its hole; 1.1 cm into its
        hole (where the solver lets go); on the table 2.5 cm beside the sorter's wall; another shape inside."""

        def put(offset: int, where, turn: float = 0.0, flip: bool = False, at_hole: bool = True):
            """Puts shape ``variation + offset`` of env 0 at ``where(spec)`` (sorter frame; x, y from the shape's
            hole's centre when ``at_hole``), turned as its hole plus ``turn``, upside down if ``flip``."""

            def edit(env: PlaceShapeInShapeSorterEnv) -> None:
                k = (int(env.variation[0]) + offset) % len(SHAPE_NAMES)
                x, y, z = where(env.specs[k])
                hx, hy, hyaw = HOLES[SHAPE_NAMES[k]] if at_hole else (0.0, 0.0, 0.0)
                yaw = hyaw + turn
                local = sapien.Pose(p=[hx + x, hy + y, z], q=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
                pose = np_pose(env.sorter) * local * sapien.Pose(q=[0.0, 1.0, 0.0, 0.0] if flip else [1.0, 0, 0, 0])
                raw = env.shapes[k].pose.raw_pose.clone()
                raw[0] = torch.tensor([*pose.p, *pose.q], device=raw.device)
                env.shapes[k].set_pose(Pose.create(raw))

            return edit

        def floor(spec):
            return 0.0, 0.0, FLOOR_THICKNESS + spec.height / 2

        def at(z: float):
            return lambda spec: (0.0, 0.0, z + spec.height / 2)

        def corner(spec):
            return 0.04, -0.04, FLOOR_THICKNESS + spec.height / 2

        def beside(spec):
            return WALL_HALF_OUTER + 0.025 + spec.radius, 0.0, spec.height / 2

        return [
            NearMiss("on_the_floor_under_its_hole", put(0, floor), True),
            NearMiss("upside_down_in_a_corner_inside", put(0, corner, 1.0, flip=True, at_hole=False), True),
            NearMiss("through_its_hole_bottom_5mm_into_the_interior", put(0, at(INTERIOR_TOP - 0.005)), True),
            NearMiss("resting_on_the_top_over_its_hole_turned", put(0, at(SORTER_TOP), math.pi / 7), False),
            NearMiss("11mm_into_its_hole_where_it_is_let_go", put(0, at(SORTER_TOP - INSERT_DEPTH)), False),
            NearMiss("on_the_table_2.5cm_beside_the_wall", put(0, beside, at_hole=False), False),
            NearMiss("another_shape_on_the_floor_under_its_hole", put(1, floor), False),
        ]


@register_solver("ManiLong-PlaceShapeInShapeSorter-v1")
def solve_place_shape_in_shape_sorter(env: PlaceShapeInShapeSorterEnv, ex) -> None:
    """RLBench's five waypoints: above the shape, grasp it top-down across its symmetry axis (of the axes of a
    symmetric shape, the one nearest the line from the robot base), lift it 5 cm over the sorter's top, carry
    it over its hole with the wrist turned by the smallest angle that aligns it with the hole, lower it 1.1 cm
    into the hole, release it to drop through; then retreat upwards."""
    state = env.task_state()
    spec, shape, hole = state["spec"], state["shape_pose"], state["hole"]
    actor = env.shapes[state["shape"]]
    shape_yaw = yaw_of(shape.q)
    radial = math.atan2(shape.p[1] - ROBOT_BASE.p[1], shape.p[0] - ROBOT_BASE.p[0])
    if spec.symmetry:
        turn = min(_symmetric_turns(0.0, spec.symmetry), key=lambda t: abs(math.sin(shape_yaw + t - radial)))
    else:
        turn = radial - shape_yaw
    gx, gy = spec.grasp
    c, s = math.cos(turn), math.sin(turn)
    grasp = (shape * sapien.Pose(p=[c * gx - s * gy, s * gx + c * gy, spec.height / 2 - GRASP_DEPTH])).p
    yaw = shape_yaw + turn + math.pi / 2  # top_down_quat(yaw) closes the fingers along yaw - pi/2
    top_down_grasp(ex, grasp, yaw, grasp[2] + APPROACH, "shape")
    lift(ex, top_down_grasps([*grasp[:2], SORTER_TOP + ABOVE_HOLE + spec.height - GRASP_DEPTH], yaw), "shape")

    def aligned(z: float) -> list[sapien.Pose]:
        """TCP goals that put the held shape's origin ``z`` over the hole's centre, turned to fit it."""
        turns = _symmetric_turns(yaw_of(hole.q) - yaw_of(np_pose(actor).q), spec.symmetry)
        return aim_held_turned(ex, actor, [*hole.p[:2], z], turns)

    ex.move(aligned(SORTER_TOP + ABOVE_HOLE + spec.height / 2), ignore=(actor.name,), label="above_hole")
    ex.move(aligned(SORTER_TOP - INSERT_DEPTH + spec.height / 2)[0], linear=True, collision=False, label="insert")
    release_and_retreat(ex, [0.0, 0.0, RETREAT], "shape")


def _symmetric_turns(turn: float, symmetry: int) -> list[float]:
    """The turns about the vertical equivalent to ``turn`` for a shape of that rotational symmetry (0: any turn,
    so none is needed), smallest first."""
    if not symmetry:
        return [0.0]
    step = 2 * math.pi / symmetry
    turn = (turn + step / 2) % step - step / 2
    return sorted((turn + k * step for k in range(-symmetry // 2, symmetry // 2 + 1)), key=abs)[:symmetry]
