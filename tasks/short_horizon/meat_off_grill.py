"""ManiLong-MeatOffGrill-v1: take the chosen meat off the grill and put it on the table (RLBench ``meat_off_grill``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.grill import (
    GrillParams,
    build_chicken,
    build_grill,
    build_steak,
    chicken_shape,
    steak_shape,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps, yaw_of, yaw_quat
from manilong_ms.tasks.skills import carry, lift, top_down_grasp

MEATS = ("chicken", "steak")
GRILL = GrillParams(height=0.22)
GRILL_XY = (0.10, 0.0)
GRILL_XY_RANGE = (0.03, 0.07)  # half widths of the uniform grill position
GRILL_YAW_RANGE = math.pi / 6
MEAT_XY = ((0.0, 0.11), (0.0, -0.11))  # chicken, steak on the grate, grill frame; long axes along grill x
MEAT_XY_NOISE = 0.02
MEAT_YAW_NOISE = math.pi / 12
VOLUME_HALF = (0.10, 0.15, 0.05)  # the "success" sensor: 0.2 x 0.3 m footprint, 10 cm high
VOLUME_GAP = 0.02  # between the grill's front face and the volume
VOLUME_CENTER = (-(GRILL.depth / 2 + VOLUME_GAP + VOLUME_HALF[0]), 0.0, VOLUME_HALF[2])  # grill frame
GRASP_ABOVE_ORIGIN = (0.0, 0.0045)  # TCP above each meat's origin; fingertips end 9.5 mm below the TCP, over the grate
LIFT = 0.10  # the carried meat's lift above the grate, to clear the grill on the way to the volume
PLACE_DROP = 0.01  # the meat is released this high above the table


@register_task("ManiLong-MeatOffGrill-v1", max_episode_steps=600)
class MeatOffGrillEnv(ManiLongEnv):
    """
    **Task Description:**
    A chicken drumstick and a steak lie on the grate of a grill. Pick the chosen meat up and put it down on the
    table in front of the grill (3 physical interactions: pre-contact, grasp, post-contact).

    The grill has the footprint of RLBench's ``open_grill`` body (0.30 x 0.55 m) and no lid, but its grate is
    0.22 m above the table instead of 0.30 m: the xArm7's rest pose holds the fingertips 0.265 m above the
    table just in front of the grill's face, and its reach shrinks with height. The meats are about
    10 x 4.2 x 4.2 cm (chicken) and 10 x 6.5 x 1.5 cm (steak), 0.1 kg each (RLBench's model is missing).

    **Randomizations:**
    - variation 0 takes the chicken off, variation 1 the steak;
    - the whole layout (grill, meats and the target volume) is placed by the grill's pose: its centre uniform in
      x in [0.07, 0.13], y in [-0.07, 0.07] and its yaw uniform in +-pi/6. RLBench allows any yaw; the xArm7
      (base at (-0.45, 0, 0), about 0.65 m of top-down reach at the height of the carried meat) reaches the
      meats and the volume only with the grill's long side roughly facing it;
    - each meat lies flat on the grate with its long axis across the grill, the chicken 11 cm to the grill's
      left (+y), the steak 11 cm to its right, both offset by up to +-2 cm in x and y and turned by up to
      +-pi/12. RLBench keeps the meats fixed on the grill.

    **Success Conditions:**
    - the chosen meat overlaps the "off grill" volume (some of the points sampled on its collision surfaces
      lie inside it): a 0.2 x 0.3 x 0.1 m box on the table, 2 cm in front of the grill's face toward the robot
      (grill frame x in [-0.37, -0.17], y in [-0.15, 0.15]; RLBench's sensor pose is unknown, and the
      robot's side is the one the xArm7 reaches), and
    - no meat is grasped.
    """

    level = "SH"
    num_interactions = 3
    in_slice = True
    variation_names = MEATS

    def _load_task(self, options: dict):
        self.grill = build_grill(self.scene, "grill", GRILL)
        self.meats = [build_chicken(self.scene, "chicken"), build_steak(self.scene, "steak")]
        self.meat_shapes = [chicken_shape(), steak_shape()]
        self.meat_points = torch.stack([torch.from_numpy(s.surface_points) for s in self.meat_shapes]).to(self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(GRILL_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(GRILL_XY_RANGE)
        yaw = (2 * torch.rand(b) - 1) * GRILL_YAW_RANGE
        self.grill.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw)))
        c, s = torch.cos(yaw), torch.sin(yaw)
        for meat, shape, local in zip(self.meats, self.meat_shapes, MEAT_XY, strict=True):
            dx, dy = (torch.tensor(local) + (2 * torch.rand(b, 2) - 1) * MEAT_XY_NOISE).unbind(-1)
            meat_xy = xy + torch.stack([c * dx - s * dy, s * dx + c * dy], -1)
            z = torch.full((b, 1), GRILL.height + shape.rest_height)
            meat_yaw = yaw + (2 * torch.rand(b) - 1) * MEAT_YAW_NOISE
            meat.set_pose(Pose.create_from_pq(torch.cat([meat_xy, z], -1), yaw_quat(meat_yaw)))
            meat.set_linear_velocity(torch.zeros(b, 3))
            meat.set_angular_velocity(torch.zeros(b, 3))

    def meats_in_volume(self) -> torch.Tensor:
        """Whether each meat overlaps the off-grill volume, (num_envs, 2): chicken, steak."""
        grill_p, grill_q = self.grill.pose.p, self.grill.pose.q
        center = grill_p + quaternion_apply(grill_q, torch.tensor(VOLUME_CENTER, device=self.device).expand_as(grill_p))
        half = torch.tensor(VOLUME_HALF, device=self.device)
        inside = []
        volume = Pose.create_from_pq(center, grill_q)
        for meat, points in zip(self.meats, self.meat_points, strict=True):
            local = points_in_frame(volume, points_to_world(meat.pose, points))
            inside.append((local.abs() <= half).all(-1).any(-1))
        return torch.stack(inside, -1)

    def evaluate(self):
        in_volume = self.meats_in_volume().gather(1, self.variation[:, None])[:, 0]
        return dict(
            success=self.unless_grasped(in_volume, lambda: self.agent.grasped(self.meats).any(-1)),
            meat_in_volume=in_volume,
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the chosen meat is grasped (distance: the TCP to the meat's origin), 1 grasped (the meat to
        where it lies flat in the middle of the volume), 2 grasped and in the volume or within 3 cm of that spot
        horizontally, 3 success (0)."""
        k = self.variation[:, None]
        in_volume = self.meats_in_volume().gather(1, k)[:, 0]
        grasped_any = self.agent.grasped(self.meats)
        grasped = grasped_any.gather(1, k)[:, 0]
        meat = torch.stack([m.pose.p for m in self.meats], 1).gather(1, k[..., None].expand(-1, -1, 3))[:, 0]
        rest = torch.tensor([s.rest_height for s in self.meat_shapes], device=meat.device)[self.variation]
        local = torch.tensor([VOLUME_CENTER[0], VOLUME_CENTER[1], 0.0], device=meat.device).expand_as(meat)
        spot = self.grill.pose.p + quaternion_apply(self.grill.pose.q, local)
        spot[:, 2] = spot[:, 2] + rest
        to_spot = torch.linalg.norm(meat - spot, dim=-1)
        to_meat = torch.linalg.norm(self.agent.tcp.pose.p - meat, dim=-1)
        success = in_volume & ~grasped_any.any(-1)
        at_volume = grasped & (in_volume | (torch.linalg.norm(meat[:, :2] - spot[:, :2], dim=-1) < 0.03))
        stages = torch.where(success, 3.0, torch.where(at_volume, 2.0, torch.where(grasped, 1.0, 0.0)))
        return stages, torch.where(success, 0.0, torch.where(grasped, to_spot, to_meat))

    def near_misses(self) -> list[NearMiss]:
        """The chosen meat lying flat in the volume, or overlapping its side by 1 cm (its centre outside); 2.5 cm
        beside or above it (the meat's edge that far from the volume's); the other meat in the volume instead.
        Each edit reads env 0's layout when it is made."""
        vx, vy = VOLUME_CENTER[:2]

        def lay(other: bool = False, beside: float | None = None, above: float | None = None):
            """Lays the chosen (or the other) meat of env 0 flat at (vx, vy) of the grill frame, turned as the grill;
            with ``beside``, its -y side that far beyond the volume's +y side, with ``above`` its underside that
            far above the volume's top."""

            def edit(env: MeatOffGrillEnv) -> None:
                k = (int(env.variation[0]) + int(other)) % len(MEATS)
                shape = env.meat_shapes[k]
                side, under = shape.center[1] - shape.half_size[1], shape.center[2] - shape.half_size[2]  # -y, -z
                y = vy if beside is None else vy + VOLUME_HALF[1] + beside - side
                z = shape.rest_height if above is None else 2 * VOLUME_HALF[2] + above - under
                world = Pose.create(env.grill.pose.raw_pose[:1]) * sapien.Pose(p=[vx, y, z])
                raw = env.meats[k].pose.raw_pose.clone()
                raw[0] = world.raw_pose[0]
                env.meats[k].set_pose(Pose.create(raw))

            return edit

        return [
            NearMiss("chosen_meat_flat_in_the_volume", lay(), True),
            NearMiss("chosen_meat_overlapping_the_volume_by_1cm", lay(beside=-0.01), True),
            NearMiss("chosen_meat_2.5cm_beside_the_volume", lay(beside=0.025), False),
            NearMiss("chosen_meat_2.5cm_above_the_volume", lay(above=0.025), False),
            NearMiss("other_meat_in_the_volume", lay(other=True), False),
        ]

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        grill = np_pose(self.grill, env_index)
        half = (GRILL.depth / 2, GRILL.length / 2, GRILL.height / 2)
        boxes = [Box("grill", half, grill * sapien.Pose(p=[0.0, 0.0, GRILL.height / 2]))]
        for meat, shape in zip(self.meats, self.meat_shapes, strict=True):
            boxes.append(Box(meat.name, shape.half_size, np_pose(meat, env_index) * sapien.Pose(p=shape.center)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen meat (index, name, pose), the TCP height above its origin for a grasp, the height of its
        origin above a flat support, the volume's centre on the table (a pose with the grill's yaw) and the
        grill's pose, for env 0."""
        k = int(self.variation[0])
        grill = np_pose(self.grill)
        volume = grill * sapien.Pose(p=[VOLUME_CENTER[0], VOLUME_CENTER[1], 0.0])
        return dict(
            meat=k,
            name=self.meats[k].name,
            meat_pose=np_pose(self.meats[k]),
            grasp_above_origin=GRASP_ABOVE_ORIGIN[k],
            rest_height=self.meat_shapes[k].rest_height,
            volume=volume,
            grill=grill,
        )


@register_solver("ManiLong-MeatOffGrill-v1")
def solve_meat_off_grill(env: MeatOffGrillEnv, ex) -> None:
    """Above the meat, down onto it (RLBench's waypoint1; the fingers close across the meat's long axis), close,
    lift, over the volume, lower, release, retreat."""
    state = env.task_state()
    meat, held = state["meat_pose"], env.meats[state["meat"]]
    grasp = np.add(meat.p, [0.0, 0.0, state["grasp_above_origin"]])
    yaw = yaw_of(meat.q)  # top_down_quat(yaw) closes the fingers along the meat's y axis, across it
    carry_z = GRILL.height + LIFT + state["rest_height"] + state["grasp_above_origin"]
    place_z = state["rest_height"] + state["grasp_above_origin"] + PLACE_DROP
    target = state["volume"].p
    top_down_grasp(ex, grasp, yaw, carry_z, "meat")
    lift(ex, top_down_grasps([*grasp[:2], carry_z], yaw), "meat")
    carry(ex, held, top_down_grasps([*target[:2], carry_z], yaw), "volume")
    ex.move(top_down_grasps([*target[:2], place_z], yaw), linear=True, collision=False, label="lower")
    ex.open_gripper(label="release")
