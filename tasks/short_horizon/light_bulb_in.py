"""ManiLong-LightBulbIn-v1: put the bulb of the holder of the asked colour into the lamp (RLBench ``light_bulb_in``)."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import COLOR_NAMES, COLORS, PALETTE
from manilong_ms.assets.lamp import (
    BULB_GLASS_RADIUS,
    BULB_GLASS_Z,
    BULB_HEIGHT,
    BULB_REST_Z,
    HOLDER_HEIGHT,
    HOLDER_RADIUS,
    LAMP_FOOT_HEIGHT,
    LAMP_FOOT_RADIUS,
    LAMP_STEM_RADIUS,
    SOCKET_BOTTOM_Z,
    SOCKET_INNER_RADIUS,
    SOCKET_RADIUS,
    SOCKET_SEAT_Z,
    SOCKET_TOP_Z,
    build_bulb,
    build_holder,
    build_lamp,
)
from manilong_ms.assets.primitives import set_color
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import sample_separated_xy, top_down_grasps, yaw_quat
from manilong_ms.tasks.skills import aim_held, carry, insert_along, lift, release_and_retreat, top_down_grasp

NUM_HOLDERS = 2
LAMP_XY = (-0.03, -0.16)  # with the holders on the robot's left; mirrored in y for its right
LAMP_XY_RANGE = 0.02  # half width of the uniform jitter around it
# RLBench's 0.333 x 0.298 m spawn boundary beside the lamp, less a holder radius: offsets of the holders' centres
# from the lamp's along world x and y (on the robot's left; mirrored in y for its right)
HOLDER_SPAWN_LOW, HOLDER_SPAWN_HIGH = (-0.149, 0.154), (0.083, 0.352)
HOLDER_MIN_DIST = 0.12
SUCCESS_HALF = 0.01  # RLBench's proximity sensor: 2 x 2 cm on the lamp's axis, 3.5 cm tall (PerAct's model)
SUCCESS_Z = (0.2788, 0.3138)
ABOVE_GLASS = 0.08  # the pre-grasp: TCP this far above the glass centre
APPROACH_GAP = 0.03  # the bulb is carried with its base this far above the slats' tops,
ENTRY_GAP = 0.005  # aimed again on the way down to this far above them, then lowered in
RELEASE_GAP = 0.003  # the bulb is released with its base this far above the seat
RETREAT = 0.1


@register_task("ManiLong-LightBulbIn-v1", max_episode_steps=500)
class LightBulbInEnv(ManiLongEnv):
    """
    **Task Description:**
    A lamp stands on the table beside two bulb holders of different colours, each holding a light bulb upright.
    Take the bulb out of the holder of the asked colour and put it base down into the lamp's socket (3 physical
    interactions: pre-grasp, grasp, insert). The bulb is grasped top-down across its glass at the glass's
    equator (friction 1 against the fingers' 2), not by its base: the base hangs inside the holder's cage and is
    the part that goes into the socket. There the glass collides as a 1.6 cm band (see ``assets/lamp.py``: the
    rigid pads hold RLBench's bare sphere at one point each and it swings in the grasp). The socket leaves
    1.5 mm of radial clearance around the bulb's base (RLBench: about 1.4 mm); a bulb let go over it, upright
    and on its axis, drops onto the socket's bottom. RLBench's screw-in twist (166 degrees on the way down) is
    left out: nothing threads, so it would only be cosmetic.

    **Randomizations:**
    - variation v in 0..19: the target holder is holder v % 2, coloured with RLBench colour v; the other holder
      gets a random other colour;
    - the holders stand in RLBench's 0.333 x 0.298 m spawn boundary beside the lamp, their centres uniform in
      x in [-0.149, 0.083], |y| in [0.154, 0.352] from the lamp's (the boundary less a holder radius), at least
      12 cm apart (RLBench: 1 cm and non-overlapping bounding boxes; 12 cm keeps the open fingers clear of the
      other bulb), with uniform yaws; each bulb hangs in its holder with a uniform yaw; the lamp has a uniform
      yaw;
    - RLBench places this layout anywhere on the workspace at any yaw. Here it is RLBench's (holders on the
      robot's left of the lamp) or its mirror image in y (on its right), with equal probability, and the lamp
      stands at (-0.03, -0.16) (mirrored: (-0.03, 0.16)), jittered uniformly by +-2 cm in x and y. The bulb is
      carried with its base above the 33 cm tall socket, the TCP 0.435 m above the table, where the xArm7 (base
      at (-0.45, 0, 0)) reaches about 0.6 m from its base: so placed, the boundary's far corner stays within
      0.57 m of it and the socket 1 cm clear of the hand at the rest pose; turned, the boundary would leave its
      reach.

    **Success Conditions:**
    - the bottom centre of the target bulb's screw base lies in RLBench's success volume, a 2 x 2 cm box on the
      lamp's axis, z in [0.279, 0.314] (PerAct's 3.5 cm tall sensor; a seated bulb's base bottom is at 0.293),
      i.e. the base is down inside the socket. RLBench accepts any part of the bulb's shape in the box; with a
      1.66 cm base radius that would also count a bulb whose axis is 2.6 cm off the lamp's, which the slats
      (holding an inserted base within 1.5 mm of the axis) only allow for a bulb interpenetrating them; and
    - no bulb is grasped.
    """

    level = "SH"
    num_interactions = 3
    variation_names = COLOR_NAMES
    symmetries = {"light_bulb_*": 0, "bulb_holder_*": 0, "lamp": 0}

    def _load_task(self, options: dict):
        self.lamp = build_lamp(self.scene, "lamp")
        self.holders = [build_holder(self.scene, f"bulb_holder_{k}") for k in range(NUM_HOLDERS)]
        self.bulbs = [build_bulb(self.scene, f"light_bulb_{k}") for k in range(NUM_HOLDERS)]

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        # the layout as in RLBench (holders on the robot's left, 1) or mirrored in y (on its right, -1)
        mirror = torch.stack([torch.ones(b), torch.where(torch.rand(b) < 0.5, 1.0, -1.0)], -1)
        lamp_xy = torch.tensor(LAMP_XY) * mirror + (2 * torch.rand(b, 2) - 1) * LAMP_XY_RANGE
        zeros = torch.zeros(b, 1)
        self.lamp.set_pose(Pose.create_from_pq(torch.cat([lamp_xy, zeros], -1), yaw_quat(torch.rand(b) * 2 * math.pi)))
        local = sample_separated_xy(b, NUM_HOLDERS, HOLDER_SPAWN_LOW, HOLDER_SPAWN_HIGH, HOLDER_MIN_DIST)
        xy = lamp_xy[:, None] + local * mirror[:, None]
        yaw = torch.rand(b, 2 * NUM_HOLDERS) * (2 * math.pi)
        for k, (holder, bulb) in enumerate(zip(self.holders, self.bulbs, strict=True)):
            holder.set_pose(Pose.create_from_pq(torch.cat([xy[:, k], zeros], -1), yaw_quat(yaw[:, k])))
            bulb_p = torch.cat([xy[:, k], torch.full((b, 1), BULB_REST_Z)], -1)
            bulb.set_pose(Pose.create_from_pq(bulb_p, yaw_quat(yaw[:, NUM_HOLDERS + k])))
            bulb.set_linear_velocity(torch.zeros(b, 3))
            bulb.set_angular_velocity(torch.zeros(b, 3))
        target = self.variation[env_idx]
        other = (target + torch.randint(1, len(COLORS), (b,))) % len(COLORS)
        for k, holder in enumerate(self.holders):
            set_color(holder, env_idx, PALETTE[torch.where(target % NUM_HOLDERS == k, target, other)])

    def target_bulb(self) -> torch.Tensor:
        """The index of every env's target bulb (and holder), (num_envs,)."""
        return self.variation % NUM_HOLDERS

    def target_bulb_pose(self) -> Pose:
        """The pose of every env's target bulb (its origin at the bottom centre of its base)."""
        raw = torch.stack([bulb.pose.raw_pose for bulb in self.bulbs], 1)
        return Pose.create(raw[torch.arange(self.num_envs, device=raw.device), self.target_bulb()])

    def bulb_in_lamp_frame(self) -> torch.Tensor:
        """The origin of every env's target bulb in its lamp's frame, (num_envs, 3)."""
        return points_in_frame(self.lamp.pose, self.target_bulb_pose().p)

    def evaluate(self):
        local = self.bulb_in_lamp_frame()
        in_socket = (
            (local[:, :2].abs() <= SUCCESS_HALF).all(-1) & (local[:, 2] >= SUCCESS_Z[0]) & (local[:, 2] <= SUCCESS_Z[1])
        )
        return dict(
            success=self.unless_grasped(in_socket, lambda: self.agent.grasped(self.bulbs).any(-1)),
            bulb_in_socket=in_socket,
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        success = self.evaluate()["success"]
        rows = torch.arange(self.num_envs, device=self.device)
        grasped = self.agent.grasped(self.bulbs)[rows, self.target_bulb()]
        bulb = self.target_bulb_pose()
        glass = bulb.p + quaternion_apply(bulb.q, torch.tensor([0.0, 0.0, BULB_GLASS_Z], device=self.device))
        local = self.bulb_in_lamp_frame()
        approach_z = SOCKET_TOP_Z + APPROACH_GAP
        # over the socket: on its axis, between the approach height and the seat
        over = (torch.linalg.norm(local[:, :2], dim=-1) <= SOCKET_INNER_RADIUS) & (local[:, 2] <= approach_z + 0.01)
        to_glass = torch.linalg.norm(self.agent.tcp.pose.p - glass, dim=-1)
        to_approach = torch.linalg.norm(local - torch.tensor([0.0, 0.0, approach_z], device=self.device), dim=-1)
        to_seat = torch.linalg.norm(local - torch.tensor([0.0, 0.0, SOCKET_SEAT_Z], device=self.device), dim=-1)
        stages = torch.where(success, 3.0, torch.where(over, 2.0, torch.where(grasped, 1.0, 0.0)))
        distance = torch.where(success, 0.0, torch.where(over, to_seat, torch.where(grasped, to_approach, to_glass)))
        return stages, distance

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        lamp = np_pose(self.lamp, env_index)
        boxes = [
            Box("lamp_foot", (LAMP_FOOT_RADIUS,) * 2 + (LAMP_FOOT_HEIGHT / 2,), lamp * _up(LAMP_FOOT_HEIGHT / 2)),
            Box("lamp_stem", (LAMP_STEM_RADIUS,) * 2 + (SOCKET_BOTTOM_Z / 2,), lamp * _up(SOCKET_BOTTOM_Z / 2)),
            Box(
                "lamp_socket",
                (SOCKET_RADIUS, SOCKET_RADIUS, (SOCKET_TOP_Z - SOCKET_BOTTOM_Z) / 2),
                lamp * _up((SOCKET_TOP_Z + SOCKET_BOTTOM_Z) / 2),
            ),
        ]
        holder_half = (HOLDER_RADIUS, HOLDER_RADIUS, HOLDER_HEIGHT / 2)
        bulb_half = (BULB_GLASS_RADIUS, BULB_GLASS_RADIUS, BULB_HEIGHT / 2)
        for holder, bulb in zip(self.holders, self.bulbs, strict=True):
            boxes.append(Box(holder.name, holder_half, np_pose(holder, env_index) * _up(HOLDER_HEIGHT / 2)))
            boxes.append(Box(bulb.name, bulb_half, np_pose(bulb, env_index) * _up(BULB_HEIGHT / 2)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The target bulb's index, name and pose, its holder's pose and the lamp's pose, for env 0."""
        k = int(self.target_bulb()[0])
        return dict(
            target=k,
            name=self.bulbs[k].name,
            bulb=np_pose(self.bulbs[k]),
            holder=np_pose(self.holders[k]),
            lamp=np_pose(self.lamp),
        )

    def near_misses(self) -> list[NearMiss]:
        def put_bulb(other: bool = False, dx: float = 0.0, z: float = SOCKET_SEAT_Z, flip: bool = False):
            """Puts the target bulb (``other``: the other one) in env 0 with its origin at (``dx``, 0, ``z``) in
            the lamp frame, upright (``flip``: upside down)."""

            def edit(env: LightBulbInEnv) -> None:
                k = (int(env.target_bulb()[0]) + other) % NUM_HOLDERS
                lamp = env.lamp.pose
                p = env.bulbs[k].pose.p.clone()
                local = torch.tensor([[dx, 0.0, z]], device=p.device)
                p[0] = (lamp.p[:1] + quaternion_apply(lamp.q[:1], local))[0]
                q = env.bulbs[k].pose.q.clone()
                q[0] = torch.tensor([0.0, 1.0, 0.0, 0.0] if flip else [1.0, 0.0, 0.0, 0.0])
                env.bulbs[k].set_pose(Pose.create_from_pq(p, q))

            return edit

        # upside down, the glass rests on the slats' upper inner edges and the base points up
        upside_down_z = SOCKET_TOP_Z + math.sqrt(BULB_GLASS_RADIUS**2 - SOCKET_INNER_RADIUS**2) + BULB_GLASS_Z
        return [
            NearMiss("target_bulb_seated", put_bulb(), True),
            NearMiss("target_bulb_against_the_slats_1mm_up", put_bulb(dx=0.0015, z=SOCKET_SEAT_Z + 0.001), True),
            NearMiss("target_bulb_2.5cm_beside_the_socket", put_bulb(dx=0.025), False),
            NearMiss("target_bulb_3cm_above_the_seat", put_bulb(z=SOCKET_SEAT_Z + 0.03), False),
            NearMiss("target_bulb_upside_down_on_the_socket", put_bulb(z=upside_down_z, flip=True), False),
            NearMiss("other_bulb_seated", put_bulb(other=True), False),
        ]


def _up(z: float) -> sapien.Pose:
    return sapien.Pose(p=[0.0, 0.0, z])


@register_solver("ManiLong-LightBulbIn-v1")
def solve_light_bulb_in(env: LightBulbInEnv, ex) -> None:
    """RLBench's waypoints: above the target bulb, grasp its glass at the equator (top-down), lift it straight
    out of the holder to the carrying height (its base above the socket's top: the held bulb is no obstacle to
    the planner), over the socket, down to just above it, the base straight into the socket, release, retreat
    upwards. The moves over and down to the socket are collision-checked (not ``ignore_collisions``): the
    oracle's replay carries such moves by the object they lead to, here the lamp, and the others by the
    gripper."""
    state = env.task_state()
    bulb, lamp = state["bulb"], state["lamp"]
    held = env.bulbs[state["target"]]
    # fingers closing along the line from the robot base: the hand's long side points at the base
    dx, dy = bulb.p[:2] - ROBOT_BASE.p[:2]
    yaw = math.atan2(dy, dx) + math.pi / 2
    glass = bulb.p + [0.0, 0.0, BULB_GLASS_Z]
    top_down_grasp(ex, glass, yaw, glass[2] + ABOVE_GLASS, "bulb")
    approach = [*lamp.p[:2], SOCKET_TOP_Z + APPROACH_GAP]
    lift(ex, top_down_grasps([*glass[:2], aim_held(ex, held, approach)[2]], yaw), "bulb")
    carry(ex, held, top_down_grasps(aim_held(ex, held, approach), yaw), "socket")
    # aim again on the way down: the carry may have shifted the bulb in the grasp
    entry = aim_held(ex, held, [*lamp.p[:2], SOCKET_TOP_Z + ENTRY_GAP])
    ex.move(top_down_grasps(entry, yaw), linear=True, ignore=(held.name,), label="lower_bulb")
    insert_along(ex, [0.0, 0.0, -1.0], SOCKET_TOP_Z + ENTRY_GAP - SOCKET_SEAT_Z - RELEASE_GAP, "bulb")
    release_and_retreat(ex, [0.0, 0.0, RETREAT], "bulb")
