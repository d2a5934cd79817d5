"""ManiLong-EmptyContainer-v1: move the objects out of the large tray into the small tray of the variation's colour
(RLBench's ``empty_container``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import COLOR_NAMES, COLORS, PALETTE
from manilong_ms.assets.containers import (
    LARGE_COLOR,
    PLATE,
    SMALL_WALL_HEIGHT,
    build_tray,
    large_tray_plates,
    small_tray_plates,
)
from manilong_ms.assets.primitives import set_color
from manilong_ms.assets.procedural_objects import (
    LIBRARY_SIZE,
    MAX_FOOTPRINT_DIAGONAL,
    build_procedural_objects,
    procedural_object,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps, yaw_of, yaw_quat
from manilong_ms.tasks.skills import aim_held_turned, carry, insert_along, lift, release_and_retreat, top_down_grasp

NUM_OBJECTS = 2  # the paper's count (6 interactions); RLBench spawns 3
SMALL_TRAY_Y = 0.25  # the small trays' centres, -y (container 0) and +y (container 1) of the large tray's
LAYOUT_LOW, LAYOUT_HIGH = (-0.06, -0.03), (0.02, 0.03)
LAYOUT_YAW = math.radians(10)
SPAWN_HALF = 0.065
"""object origins within this of the large tray's centre along its axes: an object (footprint radius <= 5 cm) and
the open finger beside it stay clear of the flared walls"""
OBJECT_GAP = 0.005  # between the footprints' circles: the objects never touch
SPAWN_CANDIDATES = 1024
"""pairs drawn per layout: of the widest footprints (5 cm radius) about 3 % of the pairs fit"""
SENSOR_HALF = (0.10, 0.06)  # RLBench's success sensor over each small tray: 0.20 x 0.12 x 0.05 m from its floor
SENSOR_TOP = PLATE + SMALL_WALL_HEIGHT
TRANSIT_Z = 0.194  # RLBench waypoints 0, 2 and 3
PLACE_X = 0.05  # the objects go down side by side, this far either way along the small tray
RELEASE_DROP = 0.025
"""an object's lowest point this far over the small tray's floor when it is released: as far as the objects'
heights differ, so that a placement carried over from another object's never presses one into the floor"""
GRASP_DEPTH = 0.0125
"""the TCP this far below an object's top (its origin): the fingertips, 1.1 cm below the TCP, stay 1.5 mm over the
floor under the shortest object (2.5 cm); the pads close on the object's middle, where a pebble resting on its
broadest face is widest (1 cm below the top, 4 of 100 seeds slipped off the sloped top)"""


@register_task("ManiLong-EmptyContainer-v1", max_episode_steps=1200)
class EmptyContainerEnv(ManiLongEnv):
    """
    **Task Description:**
    RLBench's ``empty_container``: two procedurally generated objects lie in a large grey tray between two small
    trays. Pick both up and put them in the small tray of the variation's colour (6 physical interactions:
    2 x pre-contact, grasp, post-contact). The objects differ from episode to episode: each is one of the
    ``LIBRARY_SIZE`` shapes of ``assets/procedural_objects.py`` (faceted pebbles, rounded boxes and ellipsoids,
    star-shaped prisms; 2-5 cm tall, at most 6 cm across their narrowest side), convex-decomposed with coacd.

    **Randomizations:**
    - the layout: the large tray's centre uniformly in x in [-0.06, 0.02], y in [-0.03, 0.03], its yaw in
      [-10, 10] deg; the small trays 0.25 m to either side of it along its y axis, turned with it (RLBench turns
      its base freely; the xArm7's shorter reach keeps the far tray within reach only so);
    - the objects: each sub-scene draws two different library shapes from its episode RNG when the scene is
      built (``reconfigure``, as ManiSkill's YCB tasks draw their models), so a seed gives the same shapes;
      each rests in its most stable pose, yaw uniform in [0, 2 pi), uniformly within 6.5 cm of the large tray's
      centre along its axes, their footprints' circles at least 5 mm apart (RLBench drops three objects from
      0.2 m with a minimum distance of 5 cm);
    - variation v in 0..19: the target tray gets RLBench colour v; even v make small tray 0 (-y) the target,
      odd v small tray 1 (+y); the other small tray gets a random other colour.

    **Success Conditions:**
    - every object's centre of mass is inside the target tray's sensor volume (RLBench's: 0.20 x 0.12 m over
      the tray's centre, from its floor to its rim, 5 cm up), and
    - no object is grasped (RLBench has no such condition; without it an object held low in the tray would do).
    """

    level = "LH-1"
    num_interactions = 6
    variation_names = COLOR_NAMES
    interchangeable = ("object_*",)

    def _load_task(self, options: dict):
        self.large_tray = build_tray(self.scene, "large_container", large_tray_plates(), LARGE_COLOR)
        self.small_trays = [build_tray(self.scene, f"small_container{k}", small_tray_plates()) for k in (0, 1)]
        shapes = [
            self._batched_episode_rng[i].choice(LIBRARY_SIZE, NUM_OBJECTS, replace=False) for i in range(self.num_envs)
        ]
        self.shape_indices = [[int(s[k]) for s in shapes] for k in range(NUM_OBJECTS)]
        self.objects = [
            build_procedural_objects(self.scene, f"object_{k}", indices) for k, indices in enumerate(self.shape_indices)
        ]
        com = [[procedural_object(i).center_of_mass for i in indices] for indices in self.shape_indices]
        self.centers_of_mass = torch.tensor(np.array(com), dtype=torch.float32, device=self.device)  # (k, envs, 3)
        radii = [[procedural_object(i).footprint_radius for i in indices] for indices in self.shape_indices]
        self.footprint_radii = torch.tensor(radii, device=self.device)  # (k, envs)
        heights = [[procedural_object(i).height for i in indices] for indices in self.shape_indices]
        self.heights = torch.tensor(heights, device=self.device)  # (k, envs)

    @property
    def target_side(self) -> torch.Tensor:
        """The target small tray of every env: 0 (-y) for even variations, 1 (+y) for odd ones."""
        return self.variation % 2

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        low, high = torch.tensor(LAYOUT_LOW), torch.tensor(LAYOUT_HIGH)
        center = low + (high - low) * torch.rand(b, 2)
        yaw = (2 * torch.rand(b) - 1) * LAYOUT_YAW
        cos, sin = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]

        def at(local: torch.Tensor, z: float | torch.Tensor = 0.0) -> torch.Tensor:
            """Positions (b, 3) of layout-frame xy (b, 2)."""
            x = center[:, 0:1] + cos * local[:, 0:1] - sin * local[:, 1:2]
            y = center[:, 1:2] + sin * local[:, 0:1] + cos * local[:, 1:2]
            return torch.cat([x, y, torch.as_tensor(z).expand(b, 1)], -1)

        q = yaw_quat(yaw)
        self.large_tray.set_pose(Pose.create_from_pq(at(torch.zeros(b, 2)), q))
        for k, tray in enumerate(self.small_trays):
            offset = torch.tensor([[0.0, (2 * k - 1) * SMALL_TRAY_Y]]).expand(b, -1)
            tray.set_pose(Pose.create_from_pq(at(offset), q))
        # pairs of positions, the first pair whose footprints keep OBJECT_GAP apart
        pairs = (2 * torch.rand(b, SPAWN_CANDIDATES, NUM_OBJECTS, 2) - 1) * SPAWN_HALF
        need = self.footprint_radii[:, env_idx].sum(0) + OBJECT_GAP
        ok = torch.linalg.norm(pairs[:, :, 0] - pairs[:, :, 1], dim=-1) >= need[:, None]
        if not bool(ok.any(1).all()):
            raise RuntimeError("could not place the objects apart in the large tray")
        xy = pairs[torch.arange(b), ok.to(torch.uint8).argmax(1)]
        for k, obj in enumerate(self.objects):
            turn = 2 * math.pi * torch.rand(b)
            obj.set_pose(
                Pose.create_from_pq(at(xy[:, k], PLATE + self.heights[k, env_idx, None]), yaw_quat(yaw + turn))
            )
            obj.set_linear_velocity(torch.zeros(b, 3))
            obj.set_angular_velocity(torch.zeros(b, 3))
        target = self.variation[env_idx]
        other = (target + torch.randint(1, len(COLORS), (b,))) % len(COLORS)
        side = target % 2
        for k, tray in enumerate(self.small_trays):
            set_color(tray, env_idx, PALETTE[torch.where(side == k, target, other)])

    # ------------------------------------------------------------------ success
    def target_tray_pose(self) -> Pose:
        """Every env's target small tray's pose."""
        raw = torch.where(
            (self.target_side == 0)[:, None], self.small_trays[0].pose.raw_pose, self.small_trays[1].pose.raw_pose
        )
        return Pose.create(raw)

    def object_centers(self) -> torch.Tensor:
        """(num_envs, NUM_OBJECTS, 3): the objects' centres of mass in the world."""
        return torch.stack(
            [points_to_world(obj.pose, self.centers_of_mass[k][:, None])[:, 0] for k, obj in enumerate(self.objects)],
            1,
        )

    def objects_in_target(self) -> torch.Tensor:
        """(num_envs, NUM_OBJECTS): whether each object's centre of mass is in the target tray's sensor volume."""
        local = points_in_frame(self.target_tray_pose(), self.object_centers())
        half = torch.tensor(SENSOR_HALF, device=self.device)
        return (local[..., :2].abs() <= half).all(-1) & (local[..., 2] >= 0) & (local[..., 2] <= SENSOR_TOP)

    def evaluate(self):
        inside = self.objects_in_target()
        every = inside.all(-1)
        return dict(
            success=self.unless_grasped(every, lambda: self.agent.grasped(self.objects).any(-1)),
            num_in_target=inside.sum(-1),
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per object in the target tray and not held, plus, for the next one: 0 before one is grasped
        (distance: the TCP to the nearest such object's centre of mass), 1 one held (its centre of mass to the
        point over the tray's centre at the rim's height), 2 held over the sensor; 6 success (0), 5 at most
        otherwise."""
        held = self.agent.grasped(self.objects)
        inside = self.objects_in_target()
        placed = inside & ~held
        n = placed.sum(-1)
        success = inside.all(-1) & ~held.any(-1)
        centers = self.object_centers()
        carrying = held.any(-1)
        carried = centers.gather(1, held.float().argmax(-1)[:, None, None].expand(-1, 1, 3))[:, 0]
        tray = self.target_tray_pose()
        goal = tray.p.clone()
        goal[:, 2] = goal[:, 2] + SENSOR_TOP
        local = points_in_frame(tray, carried[:, None])[:, 0]
        over = (local[:, :2].abs() <= torch.tensor(SENSOR_HALF, device=self.device)).all(-1)
        reach = torch.linalg.norm(self.agent.tcp.pose.p[:, None] - centers, dim=-1).masked_fill(placed, torch.inf)
        to_next = reach.min(-1).values.nan_to_num(posinf=0.0)
        stage = 3 * n + torch.where(carrying, torch.where(over, 2, 1), 0)
        stages = torch.where(success, 6.0, stage.clamp(max=5).float())
        to_goal = torch.linalg.norm(carried - goal, dim=-1)
        return stages, torch.where(success, 0.0, torch.where(carrying, to_goal, to_next))

    def near_misses(self) -> list[NearMiss]:
        """Both objects resting side by side in the target tray (True); only object 0 there; both in the other
        small tray; object 1 over the target tray with its lowest point 2 cm above the rim; object 1 on the table
        2 cm outside the target tray's end wall (False). Each edit reads env 0's layout when it is made."""

        def put(side: int | None, placed: dict[int, tuple[float, float]]):
            """Each object k of ``placed`` (k: (x, z) in the tray frame) on small tray ``side`` (None: the target)
            of env 0, its lowest point at height z over the tray's base, upright as it rests, its x along the
            tray's."""

            def edit(env: EmptyContainerEnv) -> None:
                k_side = int(env.target_side[0]) if side is None else side
                tray = np_pose(env.small_trays[k_side])
                for k, (x, z) in placed.items():
                    p = tray * sapien.Pose(p=[x, 0.0, z + float(env.heights[k, 0])])
                    raw = env.objects[k].pose.raw_pose.clone()
                    raw[0] = torch.tensor([*p.p, *tray.q], dtype=raw.dtype)
                    env.objects[k].set_pose(Pose.create(raw))

            return edit

        both = {0: (-PLACE_X, PLATE), 1: (PLACE_X, PLATE)}
        hover = {0: (-PLACE_X, PLATE), 1: (PLACE_X, SENSOR_TOP + 0.02)}
        beside = {0: (-PLACE_X, PLATE), 1: (SENSOR_HALF[0] + PLATE + 0.02 + MAX_FOOTPRINT_DIAGONAL / 2, 0.0)}
        return [
            NearMiss("both_objects_in_the_target_tray", put(None, both), True),
            NearMiss("only_object_0_in_the_target_tray", put(None, {0: both[0]}), False),
            NearMiss("both_objects_in_the_other_tray", lambda env: put(1 - int(env.target_side[0]), both)(env), False),
            NearMiss("object_1_2cm_above_the_target_trays_rim", put(None, hover), False),
            NearMiss("object_1_on_the_table_2cm_beyond_the_target_tray", put(None, beside), False),
        ]

    # ---------------------------------------------------------------- planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        boxes = []
        for tray, plates in [(self.large_tray, large_tray_plates())] + [
            (t, small_tray_plates()) for t in self.small_trays
        ]:
            pose = np_pose(tray, env_index)
            boxes += [
                Box(f"{tray.name}_{i}", half, pose * local, part_of=tray.name) for i, (half, local) in enumerate(plates)
            ]
        for k, obj in enumerate(self.objects):
            lo, hi = procedural_object(self.shape_indices[k][env_index]).bounds
            center = sapien.Pose(p=((lo + hi) / 2).tolist())
            boxes.append(Box(obj.name, tuple(((hi - lo) / 2).tolist()), np_pose(obj, env_index) * center))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        side = int(self.target_side[0])
        return dict(
            objects=[np_pose(o) for o in self.objects],
            target_tray=np_pose(self.small_trays[side]),
        )


@register_solver("ManiLong-EmptyContainer-v1")
def solve_empty_container(env: EmptyContainerEnv, ex) -> None:
    """RLBench's four waypoints per object: onto the object (top-down, across its narrowest side: its x, 1.25 cm
    below its top), close, lift to 0.194 m, over the target tray and open; here each object is lowered into its
    half of the tray (its lowest point 2.5 cm over the floor, its long side along the tray's) before the hand
    opens, instead of dropped from the waypoint's height."""
    for k, obj in enumerate(env.objects):
        state = env.task_state()
        pose = state["objects"][k]
        yaw = yaw_of(pose.q) + math.pi / 2  # top_down_quat(yaw) closes the fingers along yaw - pi/2
        top_down_grasp(ex, [*pose.p[:2], pose.p[2] - GRASP_DEPTH], yaw, TRANSIT_Z, obj.name)
        here = np_pose(env.agent.tcp)
        lift(ex, top_down_grasps([*here.p[:2], TRANSIT_Z], yaw), obj.name)
        tray = state["target_tray"]
        place = tray * sapien.Pose(p=[(2 * k - 1) * PLACE_X, 0.0, 0.0])
        hanging = TRANSIT_Z - float(np_pose(obj).p[2])  # the object's origin (its top) under the TCP
        # the fingers close across the tray: the object's narrow side across the tray's narrow side
        turn = (yaw_of(tray.q) - yaw_of(np_pose(env.agent.tcp).q) + math.pi / 2) % math.pi - math.pi / 2
        over = aim_held_turned(ex, obj, [*place.p[:2], TRANSIT_Z - hanging], [turn, turn - math.pi])
        carry(ex, obj, over, f"target_tray_{k}")
        top = PLATE + RELEASE_DROP + float(env.heights[k, 0])
        insert_along(ex, [0.0, 0.0, -1.0], TRANSIT_Z - hanging - top, obj.name)
        release_and_retreat(ex, [0.0, 0.0, TRANSIT_Z - float(np_pose(env.agent.tcp).p[2])], obj.name)
