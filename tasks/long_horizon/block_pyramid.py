"""ManiLong-BlockPyramid-v1: build a 3-2-1 pyramid of target-coloured cubes on the target plane (RLBench
``block_pyramid``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.primitives import build_pad
from manilong_ms.tasks.base import NearMiss, np_pose, points_to_world
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import (
    boxes_overlap,
    grasp_yaw,
    sample_separated_xy,
    top_down_grasps,
    yaw_of,
    yaw_quat,
)
from manilong_ms.tasks.skills import Move, approach_and_grasp, feasible, lift, place_held, release_and_retreat
from manilong_ms.tasks.target_cubes import TargetCubesEnv

CUBE_EDGE = 0.0375  # RLBench's cube: the xArm's fingers open to 8 cm, wide enough for it
CUBE_HALF = CUBE_EDGE / 2
CUBE_MASS = 0.053  # RLBench's
GAP = 0.0125  # between neighbouring cubes of a layer, as RLBench's demo slots leave
PITCH = CUBE_EDGE + GAP  # 5 cm: the base cubes at y = -5, 0, +5 cm, the middle ones at +-2.5 cm, the top at 0
PLANE_HALF = (0.025, 0.08, 0.005)  # RLBench's 5 x 16 cm target plane, 1 cm thick here (see the docstring)
LAYERS = (  # RLBench's three detectors: (half length in y, bottom, top above the plane's top), 3 cm thick in x
    (0.07, 0.0017, 0.0317),
    (0.04, 0.038, 0.068),
    (0.025, 0.076, 0.106),
)
LAYER_HALF_X = 0.015
LAYER_NEEDS = (3, 2, 1)  # target cubes each layer must hold
NUM_TARGETS = 6
NUM_DISTRACTORS = 6
NUM_PREPLACED = 2  # the base's two outer cubes start in place: target_cube_4 and target_cube_5
MIN_DIST = 0.08
PLANE_KEEPOUT = 0.15  # spawned cube centres from the plane's centre: clear of the pyramid at any turn
PLANE_YAW = math.pi / 8
SPAWN_LOW, SPAWN_HIGH = (-0.25, -0.28), (0.10, 0.28)
# slot centres in the plane's frame, above its top: the four the robot fills, in order, then the two pre-placed
SLOTS = (
    (0.0, 0.0, CUBE_HALF),
    (0.0, -PITCH / 2, CUBE_HALF + CUBE_EDGE),
    (0.0, PITCH / 2, CUBE_HALF + CUBE_EDGE),
    (0.0, 0.0, CUBE_HALF + 2 * CUBE_EDGE),
    (0.0, -PITCH, CUBE_HALF),
    (0.0, PITCH, CUBE_HALF),
)
SLOT_LAYERS = (0, 1, 1, 2, 0, 0)
NUM_PLACED = 4  # the pick-and-places the robot makes
IN_SLOT_XY, IN_SLOT_Z = 0.015, 0.01  # a cube this close to a slot's centre fills it (stage_progress)


@register_task("ManiLong-BlockPyramid-v1", max_episode_steps=2000)
class BlockPyramidEnv(TargetCubesEnv):
    """
    **Task Description:**
    Six cubes share the target colour and six distractors share another. Build a pyramid of target cubes on the
    green plane: three in the base, two resting over its gaps, one on top. The base's two outer cubes
    (``target_cube_4``, ``target_cube_5``) start in place on the plane, so the robot picks the other four
    target cubes one by one and places the middle base cube, the two middle-layer cubes and the top one (12
    physical interactions: 4 x pre-contact, grasp, post-contact).

    RLBench's pyramid takes 6 pick-and-places (18 interactions) but the paper counts the task as LH-3 with 12
    interactions, the count the registry requires of an LH-3 task. Pre-placing the two outer base cubes is the
    variant that needs exactly 4 pick-and-places and keeps RLBench's success condition unchanged (they still
    have to stay where they are; the layers still count target cubes of any index). The pre-placed cubes are
    not counted as done stages: ``stage_progress`` counts 3 per cube the robot places.

    **Randomizations:**
    - variation v in 0..19: the target cubes get RLBench colour v, the distractors one other random colour;
    - the plane lies at the workspace centre, turned about the vertical uniformly in [-pi/8, pi/8] (RLBench's
      base rotation); the two pre-placed cubes stand on it at y = -+5 cm in its frame, turned with it. It is 1 cm
      thick where RLBench's is 1 mm: the point cloud drops what lies within ``table_clearance`` (5 mm) of the table
      top, so a 1 mm plane is not seen, and the base's place is then told only by two cubes like the four to pick;
    - the other 10 cubes (4 targets, 6 distractors) are placed uniformly in x in [-0.25, 0.10], y in
      [-0.28, 0.28] (RLBench's spawn planes shrunk to the xArm7's reach), at least 8 cm apart and 15 cm from
      the plane's centre, yaw uniform in [-pi/4, pi/4].

    **Success Conditions:**
    - at least 3 target cubes intersect layer 0's detector, at least 2 layer 1's and at least 1 layer 2's
      (RLBench's boxes, 3 cm thick in x, in the plane's frame and above its top: layer 0 14 cm long in y,
      z 1.7-31.7 mm; layer 1 8 cm long, z 38-68 mm; layer 2 5 cm long, z 76-106 mm; a cube counts when its
      box, as it is turned, overlaps the detector's), and
    - no cube is grasped.
    """

    level = "LH-3"
    num_interactions = 12
    num_targets, num_distractors, cube_half, cube_mass = NUM_TARGETS, NUM_DISTRACTORS, CUBE_HALF, CUBE_MASS

    def _load_task(self, options: dict):
        self.plane = build_pad(self.scene, "target_plane", PLANE_HALF, (0.1, 0.7, 0.2))
        self._load_cubes()

    @property
    def preplaced(self):
        """The two target cubes that start in the base's outer slots."""
        return self.targets[NUM_TARGETS - NUM_PREPLACED :]

    @property
    def spawned(self):
        """The cubes placed on the table at reset: the four target cubes to place and the distractors."""
        return self.targets[: NUM_TARGETS - NUM_PREPLACED] + self.distractors

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        plane_yaw = (torch.rand(b) * 2 - 1) * PLANE_YAW
        plane_q = yaw_quat(plane_yaw)
        plane_p = torch.zeros(b, 3)
        plane_p[:, 2] = PLANE_HALF[2]
        self.plane.set_pose(Pose.create_from_pq(plane_p, plane_q))
        xy = sample_separated_xy(
            b, len(self.spawned), SPAWN_LOW, SPAWN_HIGH, MIN_DIST, keepout=plane_p[:, :2], keepout_radius=PLANE_KEEPOUT
        )
        yaw = (torch.rand(b, len(self.spawned)) * 2 - 1) * (math.pi / 4)
        poses = [
            (torch.cat([xy[:, k], torch.full((b, 1), CUBE_HALF)], -1), yaw_quat(yaw[:, k]))
            for k in range(len(self.spawned))
        ]
        for slot, _ in zip(SLOTS[NUM_PLACED:], self.preplaced, strict=True):
            local = torch.tensor([slot[0], slot[1], PLANE_HALF[2] + slot[2]])
            poses.append((points_to_world(Pose.create_from_pq(plane_p, plane_q), local[None])[:, 0], plane_q))
        for cube, (p, q) in zip(self.spawned + self.preplaced, poses, strict=True):
            cube.set_pose(Pose.create_from_pq(p, q))
            cube.set_linear_velocity(torch.zeros(b, 3))
            cube.set_angular_velocity(torch.zeros(b, 3))
        self._color_cubes(env_idx)

    # ---------------------------------------------------------------------------------------------- success
    def _in_layers(self) -> torch.Tensor:
        """Whether each target cube's box, as it is turned, overlaps each layer's detector, (num_envs, 6, 3)."""
        p = torch.stack([c.pose.p for c in self.targets], 1)[:, :, None]  # (B, 6, 1, 3)
        q = torch.stack([c.pose.q for c in self.targets], 1)[:, :, None]
        local = torch.tensor([[0.0, 0.0, PLANE_HALF[2] + (lo + hi) / 2] for _, lo, hi in LAYERS], device=p.device)
        center = points_to_world(self.plane.pose, local)[:, None]  # (B, 1, 3, 3)
        half = torch.tensor([[LAYER_HALF_X, length, (hi - lo) / 2] for length, lo, hi in LAYERS], device=p.device)
        return boxes_overlap(p, q, CUBE_HALF, center, self.plane.pose.q[:, None, None], half)

    def evaluate(self):
        counts = self._in_layers().sum(1)
        built = (counts >= torch.tensor(LAYER_NEEDS, device=counts.device)).all(-1)
        return dict(
            success=self.unless_grasped(built, lambda: self.agent.grasped(self.cubes).any(-1)), layer_counts=counts
        )

    # ------------------------------------------------------------------------------------------ dense reward
    def slot_positions(self) -> torch.Tensor:
        """The world positions of the six slots' cube centres, (num_envs, 6, 3): the four the robot fills, in
        the solver's order (base middle, middle -y, middle +y, top), then the two pre-placed base cubes'."""
        local = torch.tensor([[x, y, PLANE_HALF[2] + z] for x, y, z in SLOTS], device=self.device)
        return points_to_world(self.plane.pose, local)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per slot the robot fills (a target cube not held within 1.5 cm horizontally and 1 cm vertically of
        its centre; the two pre-placed base cubes are not counted, so no stage is done at reset), plus, for the
        next empty slot in order: 0 before a free target cube (in no slot) is grasped (distance: the TCP to the
        nearest one), 1 one held (the cube to the slot), 2 held within 3 cm of the slot horizontally and above
        it; 12 success (0), 11 at most otherwise."""
        grasped = self.agent.grasped(self.cubes)
        held = grasped[:, :NUM_TARGETS]
        p = torch.stack([c.pose.p for c in self.targets], 1)  # (B, 6, 3)
        slots = self.slot_positions()
        near = (torch.linalg.norm(p[:, :, None, :2] - slots[:, None, :, :2], dim=-1) < IN_SLOT_XY) & (
            (p[:, :, None, 2] - slots[:, None, :, 2]).abs() < IN_SLOT_Z
        )  # (B, cube, slot)
        near &= ~held[:, :, None]
        filled = near[:, :, :NUM_PLACED].any(1)  # (B, 4)
        n = filled.sum(-1)
        counts = self._in_layers().sum(1)
        success = (counts >= torch.tensor(LAYER_NEEDS, device=counts.device)).all(-1) & ~grasped.any(-1)
        slot_next = slots.gather(1, (~filled).float().argmax(-1)[:, None, None].expand(-1, 1, 3))[:, 0]
        carrying = held.any(-1)
        carried = p.gather(1, held.float().argmax(-1)[:, None, None].expand(-1, 1, 3))[:, 0]
        to_slot = torch.linalg.norm(carried - slot_next, dim=-1)
        over = (torch.linalg.norm(carried[:, :2] - slot_next[:, :2], dim=-1) < 0.03) & (
            carried[:, 2] > slot_next[:, 2] - 0.01
        )
        free = ~near.any(-1)
        reach = torch.linalg.norm(self.agent.tcp.pose.p[:, None] - p, dim=-1).masked_fill(~free, torch.inf)
        to_next = reach.min(-1).values.nan_to_num(posinf=0.0)
        stage = 3 * n + torch.where(carrying, torch.where(over, 2, 1), 0)
        stages = torch.where(success, 12.0, stage.clamp(max=11).float())
        return stages, torch.where(success, 0.0, torch.where(carrying, to_slot, to_next))

    # ------------------------------------------------------------------------------------------- near misses
    def near_misses(self) -> list[NearMiss]:
        """The pyramid built of targets, exactly or with each cube turned and 3 mm off its slot (True); the top
        target on the plane against the base's end instead (4 in layer 0, the top empty), a distractor on top
        instead of the target, the pyramid 2.5 cm clear of the detectors in x (False). Each edit reads env 0's
        plane when it is made."""
        targets = [c.name for c in self.targets]
        # targets 0..3 in the robot's slots, 4 and 5 in the pre-placed ones
        full = {name: SLOTS[k] for k, name in enumerate(targets)}
        # the top target on the plane against the base's +y end, 0.5 mm clear of it: layer 0's detector counts 4
        base_instead = dict(full, **{targets[3]: (0.0, PITCH + CUBE_EDGE + 0.0005, CUBE_HALF)})
        distractor_top = {name: xyz for name, xyz in full.items() if name != targets[3]}
        distractor_top[self.distractors[0].name] = SLOTS[3]
        clear = LAYER_HALF_X + CUBE_HALF + 0.025
        return [
            NearMiss("pyramid_built", pyramid(full), True),
            NearMiss("pyramid_built_turned_and_3mm_off", pyramid(full, turn=0.1, wobble=0.003), True),
            NearMiss("top_target_in_the_base_instead", pyramid(base_instead), False),
            NearMiss("distractor_on_top", pyramid(distractor_top), False),
            NearMiss("pyramid_2.5cm_clear_of_the_detectors", pyramid(full, dx=clear), False),
        ]

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        boxes = [Box("target_plane", PLANE_HALF, np_pose(self.plane, env_index))]
        return super().planning_obstacles(env_index) + boxes + self.cube_boxes(env_index)

    def task_state(self) -> dict:
        return dict(
            targets=[np_pose(c) for c in self.targets],
            cubes={c.name: np_pose(c) for c in self.cubes},
            plane=np_pose(self.plane),
        )


def pyramid(layout: dict[str, tuple[float, float, float]], dx: float = 0.0, turn: float = 0.0, wobble: float = 0.0):
    """An edit standing env 0's cubes named in ``layout`` at their slot positions (x, y, z above the plane's top,
    in its frame), ``dx`` further along its x, the k-th turned by (-1)^k ``turn`` about the vertical and shifted
    by (-1)^k ``wobble`` along y."""

    def edit(env: BlockPyramidEnv) -> None:
        by_name = {c.name: c for c in env.cubes}
        plane = env.plane.pose
        plane_yaw = yaw_of(plane.q[0].tolist())
        for k, (name, (x, y, z)) in enumerate(layout.items()):
            local = torch.tensor([[x + dx, y + (-1) ** k * wobble, PLANE_HALF[2] + z]], device=env.device)
            p = points_to_world(plane, local)[0, 0]
            yaw = plane_yaw + (-1) ** k * turn
            raw = by_name[name].pose.raw_pose.clone()
            raw[0] = torch.tensor([*p.tolist(), math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
            by_name[name].set_pose(Pose.create(raw))

    return edit


def _reachable_grasp(ex, xyz, yaw: float, above_z: float) -> tuple[sapien.Pose, sapien.Pose, float]:
    """The top-down grasp at ``xyz`` across the face pair of ``yaw`` and its pre-grasp pose ``above_z`` high,
    the flip nearest the hand's orientation first, whose approach and straight line down can be planned from
    where the arm is; else the same across the other face pair (near the robot's base the line down meets a
    singularity or the arm itself for one wrist turn, and reaching the other from there may too); else the
    first. Returns the grasp, its pre-grasp pose and the face pair's yaw."""
    ex.planner.set_obstacles(ex.base.planning_obstacles())
    q0, hand = ex.qpos(), ex.base.agent.tcp.pose.q[0].cpu().numpy()
    other = yaw + math.pi / 2 if yaw < 0 else yaw - math.pi / 2
    pairs = []
    for face in (yaw, other):
        flips = zip(top_down_grasps(xyz, face), top_down_grasps([*xyz[:2], above_z], face), strict=True)
        pairs += [(*pair, face) for pair in sorted(flips, key=lambda pair: -abs(float(np.dot(pair[0].q, hand))))]
    for grasp, above, face in pairs:
        moves = [Move("above", above), Move("grasp", grasp, collision=False, linear=True)]
        if feasible(ex.planner, q0, moves, straight=False):
            return grasp, above, face
    return pairs[0]


@register_solver("ManiLong-BlockPyramid-v1")
def solve_block_pyramid(env: BlockPyramidEnv, ex) -> None:
    """RLBench's six waypoints per cube, for the four cubes the robot places: above, grasp, lift, above the slot,
    lower and release, retreat. The cube is carried with the fingers closing along the plane's x, so that they
    stay clear of the neighbours in its layer (1.25 cm gaps along y). It is grasped across the face pair that
    keeps the hand's long side from its nearest neighbour, or, where the approach and straight line down onto it
    cannot be planned so, across the other (``_reachable_grasp``)."""
    state = env.task_state()
    plane = state["plane"]
    plane_top = plane.p[2] + PLANE_HALF[2]
    place_yaw = yaw_of(plane.q) + math.pi / 2  # fingers closing along the plane's x
    for k in range(NUM_PLACED):
        state = env.task_state()
        cube = state["targets"][k]
        others = [c.p[:2] for name, c in state["cubes"].items() if name != env.targets[k].name]
        nearest = min(others, key=lambda xy: float(np.linalg.norm(xy - cube.p[:2])))
        yaw = grasp_yaw(cube, nearest)
        slot = env.slot_positions()[0, k].cpu().numpy()
        # every horizontal move happens high enough for a carried cube to clear the layers built so far
        transit_z = plane_top + CUBE_EDGE * (SLOT_LAYERS[k] + 1) + 0.10
        grasp, above, yaw = _reachable_grasp(ex, cube.p, yaw, transit_z)
        approach_and_grasp(ex, grasp, above, f"cube_{k}")
        lift(ex, top_down_grasps([*cube.p[:2], transit_z], yaw), f"cube_{k}")
        place_held(ex, env.targets[k], slot + [0.0, 0.0, 0.004], place_yaw, transit_z, f"slot_{k}")
        release_and_retreat(ex, [0.0, 0.0, 0.08], str(k), release=False)
