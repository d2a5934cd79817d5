"""ManiLong-CloseJar-v1: put the lid on the jar of the asked colour (RLBench ``close_jar``)."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import COLOR_NAMES, COLORS, PALETTE
from manilong_ms.assets.jar import (
    JAR_HEIGHT,
    JAR_RADIUS,
    LID_HALF_HEIGHT,
    LID_RADIUS,
    build_jar,
    build_lid,
    lid_sample_points,
)
from manilong_ms.assets.primitives import set_color
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import sample_separated_xy, top_down_grasps, yaw_quat
from manilong_ms.tasks.skills import aim_held, carry, lift, release_and_retreat, top_down_grasp

NUM_JARS = 2
JAR_SPAWN_LOW, JAR_SPAWN_HIGH = (-0.121, -0.230), (0.121, 0.052)  # RLBench's spawn boundary, less a jar radius
JAR_MIN_DIST = 0.12
LID_XY = (0.043, 0.277)  # RLBench's fixed lid position
LID_XY_RANGE = 0.02  # half width of the uniform jitter around it
SUCCESS_HALF = (0.025, 0.025)  # RLBench's proximity sensor: 5 x 5 cm, 2 cm tall, from 5 mm below the rim
SUCCESS_Z = (JAR_HEIGHT - 0.005, JAR_HEIGHT + 0.015)
GRASP_DZ = 0.003  # TCP above the lid centre: fingertips reach 9.5 mm below the TCP, the table is 10 mm below it
TRANSIT_Z = 0.177  # RLBench waypoints 0, 2 and 3
PLACE_CLEARANCE = 0.003  # the lid is released this far above the jar's neck


@register_task("ManiLong-CloseJar-v1", max_episode_steps=500)
class CloseJarEnv(ManiLongEnv):
    """
    **Task Description:**
    Two jars of different colours stand on the table and a lid lies beside them. Pick up the lid and put it on
    the jar of the asked colour (3 physical interactions: pre-grasp, grasp, place; RLBench's 90 degree twist on
    the jar is kept in the demonstrations but not needed).

    **Randomizations:**
    - variation v in 0..19: the target jar is jar v % 2, coloured with RLBench colour v; the other jar gets a
      random other colour;
    - both jars are placed uniformly with their centres in x in [-0.121, 0.121], y in [-0.230, 0.052] (RLBench's
      0.333 x 0.373 m spawn boundary centred at (0, -0.089), less a jar radius so that the jar stays inside it),
      at least 12 cm apart (RLBench: 1 cm and non-overlapping bounding boxes; 12 cm keeps the fingers clear of
      the other jar), with uniform yaw. RLBench's random base yaw (+-0.6 pi about the workspace centre) is
      dropped: it would carry the lid out of the xArm7's reach;
    - the lid lies upright at RLBench's fixed position (0.043, 0.277), jittered uniformly by +-2 cm in x and y.

    **Success Conditions:**
    - the lid overlaps the target jar's 5 x 5 x 2 cm volume (RLBench's proximity sensor: centred on the jar's
      axis, from 5 mm below its rim to 15 mm above, turned with the jar), tested with points filling the lid
      at most 1 cm apart, and
    - the lid is not grasped.
    """

    level = "SH"
    num_interactions = 3
    in_slice = True
    variation_names = COLOR_NAMES
    symmetries = {"jar_*": 0}

    def _load_task(self, options: dict):
        self.jars = [build_jar(self.scene, f"jar_{k}") for k in range(NUM_JARS)]
        self.lid = build_lid(self.scene, "jar_lid")
        self.lid_points = torch.tensor(lid_sample_points(), dtype=torch.float32, device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = sample_separated_xy(b, NUM_JARS, JAR_SPAWN_LOW, JAR_SPAWN_HIGH, JAR_MIN_DIST)
        yaw = torch.rand(b, NUM_JARS) * (2 * math.pi)
        for k, jar in enumerate(self.jars):
            jar.set_pose(Pose.create_from_pq(torch.cat([xy[:, k], torch.zeros(b, 1)], -1), yaw_quat(yaw[:, k])))
        lid_xy = torch.tensor(LID_XY) + (2 * torch.rand(b, 2) - 1) * LID_XY_RANGE
        lid_p = torch.cat([lid_xy, torch.full((b, 1), LID_HALF_HEIGHT)], -1)
        self.lid.set_pose(Pose.create_from_pq(lid_p, torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(b, -1)))
        self.lid.set_linear_velocity(torch.zeros(b, 3))
        self.lid.set_angular_velocity(torch.zeros(b, 3))
        target = self.variation[env_idx]
        other = (target + torch.randint(1, len(COLORS), (b,))) % len(COLORS)
        is_target = torch.stack([target % NUM_JARS == k for k in range(NUM_JARS)], -1)
        for k, jar in enumerate(self.jars):
            set_color(jar, env_idx, PALETTE[torch.where(is_target[:, k], target, other)])

    def target_jar_pose(self) -> Pose:
        """The pose of every env's target jar."""
        first = (self.variation % NUM_JARS == 0)[:, None]
        raw = torch.where(first, self.jars[0].pose.raw_pose, self.jars[1].pose.raw_pose)
        return Pose.create(raw)

    def lid_on_target(self) -> torch.Tensor:
        """Whether any of the lid's sample points lies in the target jar's success volume, (num_envs,)."""
        jar = self.target_jar_pose()
        local = points_in_frame(jar, points_to_world(self.lid.pose, self.lid_points))
        half = torch.tensor(SUCCESS_HALF, device=local.device)
        inside = (
            (local[..., :2].abs() <= half).all(-1) & (local[..., 2] >= SUCCESS_Z[0]) & (local[..., 2] <= SUCCESS_Z[1])
        )
        return inside.any(-1)

    def evaluate(self):
        on_jar = self.lid_on_target()
        return dict(success=self.unless_grasped(on_jar, lambda: self.agent.is_grasping(self.lid)), lid_on_jar=on_jar)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the lid is grasped (distance: the TCP to the lid's centre), 1 grasped (the lid to its place
        on the target jar's neck), 2 grasped and on the jar or within 3 cm of that place, 3 success (0)."""
        on_jar = self.lid_on_target()
        grasped = self.agent.is_grasping(self.lid)
        lid = self.lid.pose.p
        place = self.target_jar_pose().p + torch.tensor([0.0, 0.0, JAR_HEIGHT + LID_HALF_HEIGHT], device=lid.device)
        to_place = torch.linalg.norm(lid - place, dim=-1)
        to_lid = torch.linalg.norm(self.agent.tcp.pose.p - lid, dim=-1)
        success = on_jar & ~grasped
        at_jar = grasped & (on_jar | (to_place < 0.03))
        stages = torch.where(success, 3.0, torch.where(at_jar, 2.0, torch.where(grasped, 1.0, 0.0)))
        return stages, torch.where(success, 0.0, torch.where(grasped, to_place, to_lid))

    def near_misses(self) -> list[NearMiss]:
        """The lid on the target jar's neck (turned or not); 2.5 cm beside or above the success volume (its edge
        that far from the volume's); on the other jar; tilted 40 degrees and sliding off the target jar's rim
        (its underside on the neck's outer edge, its centre 6.5 cm off the axis). Each edit reads env 0's
        layout when it is made."""
        neck_z = JAR_HEIGHT + LID_HALF_HEIGHT
        beside = SUCCESS_HALF[0] + LID_RADIUS + 0.025
        tilt = math.radians(40)

        def put_lid(other: bool = False, x: float = 0.0, z: float = neck_z, q=(1.0, 0.0, 0.0, 0.0)):
            """Puts the lid of env 0 at (x, 0, z) in the target (or the other) jar's frame, turned by ``q`` in it."""

            def edit(env: CloseJarEnv) -> None:
                jar = env.jars[(int(env.variation[0]) + int(other)) % NUM_JARS]
                world = Pose.create(jar.pose.raw_pose[:1]) * sapien.Pose(p=[x, 0.0, z], q=list(q))
                raw = env.lid.pose.raw_pose.clone()
                raw[0] = world.raw_pose[0]
                env.lid.set_pose(Pose.create(raw))

            return edit

        return [
            NearMiss("lid_on_the_target_jar", put_lid(), True),
            NearMiss("lid_on_the_target_jar_turned_90deg", put_lid(q=(0.5**0.5, 0.0, 0.0, 0.5**0.5)), True),
            NearMiss("lid_2.5cm_beside_the_volume", put_lid(x=beside), False),
            NearMiss("lid_2.5cm_above_the_volume", put_lid(z=SUCCESS_Z[1] + 0.025 + LID_HALF_HEIGHT), False),
            NearMiss("lid_on_the_other_jar", put_lid(other=True), False),
            NearMiss(
                "lid_tilted_40deg_sliding_off_the_target_rim",
                put_lid(x=0.065, z=0.097, q=(math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0)),
                False,
            ),
        ]

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        jar_half = (JAR_RADIUS, JAR_RADIUS, JAR_HEIGHT / 2)
        boxes = [
            Box(jar.name, jar_half, np_pose(jar, env_index) * sapien.Pose(p=[0, 0, JAR_HEIGHT / 2]))
            for jar in self.jars
        ]
        boxes.append(Box(self.lid.name, (LID_RADIUS, LID_RADIUS, LID_HALF_HEIGHT), np_pose(self.lid, env_index)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        k = int(self.variation[0]) % NUM_JARS
        return dict(target_jar=np_pose(self.jars[k]), lid=np_pose(self.lid))


@register_solver("ManiLong-CloseJar-v1")
def solve_close_jar(env: CloseJarEnv, ex) -> None:
    """RLBench's six waypoints: above the lid, grasp it across its diameter (top-down), lift, above the target
    jar, lower onto the neck, twist by 90 degrees and release; then retreat upwards."""
    state = env.task_state()
    lid, jar = state["lid"], state["target_jar"]
    # fingers closing along the line from the robot base: the hand's long side points at the base
    dx, dy = lid.p[:2] - ROBOT_BASE.p[:2]
    yaw = math.atan2(dy, dx) + math.pi / 2
    top_down_grasp(ex, [*lid.p[:2], lid.p[2] + GRASP_DZ], yaw, TRANSIT_Z, "lid")
    lift(ex, top_down_grasps([*lid.p[:2], TRANSIT_Z], yaw), "lid")
    target = aim_held(ex, env.lid, jar.p + [0.0, 0.0, JAR_HEIGHT + LID_HALF_HEIGHT + PLACE_CLEARANCE])
    carry(ex, env.lid, top_down_grasps([*target[:2], TRANSIT_Z], yaw), "jar")
    ex.move(top_down_grasps(target, yaw), linear=True, collision=False, label="lower")
    ex.move(top_down_grasps(target, yaw + math.pi / 2), linear=True, collision=False, label="twist")
    release_and_retreat(ex, [0.0, 0.0, TRANSIT_Z - target[2]], "lid")
