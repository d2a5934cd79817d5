"""RLBench's lamp, bulb holders and light bulbs (``light_bulb_in``), built from primitives.

Lamp frame: the origin is on the table under the lamp's axis, +z up. The lamp is one kinematic actor: a foot
disc, a stem and, on top, RLBench's socket: a disc 1.7 cm thick (z 0.276-0.293) and a ring of ``SOCKET_SLATS``
slats, 0.6 x 1.9 cm across and 5.2 cm tall (z 0.281-0.333), whose inner faces stand ``SOCKET_INNER_RADIUS`` from
the axis (RLBench: about 1.8 cm). A bulb's screw base drops in with ``SOCKET_CLEARANCE`` to spare all round and
stands on the disc (the seat, ``SOCKET_SEAT_Z``); seated, its glass is 2.6 mm above the slats. RLBench's lamp
(a 9.4 x 9.4 x 27.3 cm mesh under the socket) is static; this one is kinematic so that it can be re-posed per
episode on the GPU too.

Holder frame: the origin is on the table under the holder's axis. A holder is a kinematic disc, 9.9 cm across and
2.2 cm thick, with a cage of ``HOLDER_SLATS`` slats, 0.8 x 2.5 cm across and 5.2 cm tall, inner faces 2.3 cm from
the axis, 7.4 cm tall in all (RLBench's, which sinks 9 mm into its table). A bulb hangs in it by its glass, which
rests on the slats' upper inner edges, its base free inside the cage.

Bulb frame: the origin is at the centre of the bottom of the screw base, +z along the bulb's axis towards the
glass. A bulb is one dynamic rigid body of RLBench's physics shape: a glass sphere 6.84 cm across on a screw base
3.32 cm across and 4.92 cm tall, 10.58 cm in all; 0.05 kg (RLBench: 1 kg, which only its welded grasp can carry),
friction 1 on the glass and base alike. The glass also collides as a band 1.6 cm tall round its equator (a
cylinder as wide as the sphere, standing out of it by at most 1 mm at its edges), where the fingers hold it: rigid
flat pads touch a sphere at one point each, about which it rolls and swings freely in the grasp (tilts of 4-7
degrees after a carry, seen in simulation, jam its base on the socket), whereas real pads flatten against the
glass and hold it by an area.
"""

from __future__ import annotations

import math

import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import PART_SEPARATOR, UPRIGHT

LAMP_FOOT_RADIUS = 0.047
LAMP_FOOT_HEIGHT = 0.02
LAMP_STEM_RADIUS = 0.012
SOCKET_BOTTOM_Z = 0.276  # the socket disc's underside, on the stem
SOCKET_SEAT_Z = 0.293  # the disc's top: a seated bulb's origin
SOCKET_TOP_Z = 0.333  # the slats' tops
SOCKET_SLAT_BOTTOM_Z = 0.281
SOCKET_DISC_RADIUS = 0.0255
SOCKET_SLATS = 8
SOCKET_SLAT_RADIAL = 0.006
SOCKET_SLAT_WIDTH = 0.019
SOCKET_CLEARANCE = 0.0015  # radial, between the bulb's base and the slats' inner faces
HOLDER_RADIUS = 0.0497
HOLDER_DISC_HEIGHT = 0.022
HOLDER_HEIGHT = 0.074
HOLDER_INNER_RADIUS = 0.023
HOLDER_SLATS = 8
HOLDER_SLAT_RADIAL = 0.008
HOLDER_SLAT_WIDTH = 0.025
BULB_GLASS_RADIUS = 0.0342
BULB_BASE_RADIUS = 0.0166
BULB_BASE_HEIGHT = 0.0492
BULB_HEIGHT = 0.1058
BULB_GLASS_Z = BULB_HEIGHT - BULB_GLASS_RADIUS  # the glass sphere's centre above the bulb's origin
BULB_BAND_HALF_HEIGHT = 0.008
BULB_MASS = 0.05
BULB_FRICTION = 1.0
SOCKET_INNER_RADIUS = BULB_BASE_RADIUS + SOCKET_CLEARANCE
SOCKET_RADIUS = math.hypot(SOCKET_INNER_RADIUS + SOCKET_SLAT_RADIAL, SOCKET_SLAT_WIDTH / 2)  # the slats' outer corners
BULB_REST_Z = HOLDER_HEIGHT + math.sqrt(BULB_GLASS_RADIUS**2 - HOLDER_INNER_RADIUS**2) - BULB_GLASS_Z
"""the height of a bulb's origin hanging in a holder (holder frame)"""
LAMP_COLOR = (0.85, 0.85, 0.8)
SOCKET_COLOR = (0.1, 0.1, 0.1)
GLASS_COLOR = (0.95, 0.95, 0.9)
BASE_COLOR = (0.6, 0.6, 0.6)

Boxes = list[tuple[tuple[float, float, float], sapien.Pose]]


def slat_ring(n: int, inner_radius: float, radial: float, width: float, z0: float, z1: float) -> Boxes:
    """(half size, pose) of ``n`` upright slats around the z axis, ``radial`` x ``width`` across, inner faces at
    ``inner_radius``, from ``z0`` to ``z1``."""
    half = (radial / 2, width / 2, (z1 - z0) / 2)
    r = inner_radius + radial / 2
    boxes = []
    for k in range(n):
        a = 2 * math.pi * k / n
        q = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        boxes.append((half, sapien.Pose(p=[r * math.cos(a), r * math.sin(a), (z0 + z1) / 2], q=q)))
    return boxes


def socket_slats() -> Boxes:
    """The socket's slats in the lamp frame."""
    return slat_ring(
        SOCKET_SLATS, SOCKET_INNER_RADIUS, SOCKET_SLAT_RADIAL, SOCKET_SLAT_WIDTH, SOCKET_SLAT_BOTTOM_Z, SOCKET_TOP_Z
    )


def holder_slats() -> Boxes:
    """The holder's cage in the holder frame."""
    return slat_ring(
        HOLDER_SLATS, HOLDER_INNER_RADIUS, HOLDER_SLAT_RADIAL, HOLDER_SLAT_WIDTH, HOLDER_DISC_HEIGHT, HOLDER_HEIGHT
    )


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def _add_cylinder(builder, radius: float, z0: float, z1: float, material) -> None:
    pose = sapien.Pose(p=[0.0, 0.0, (z0 + z1) / 2], q=UPRIGHT)
    builder.add_cylinder_collision(pose, radius, (z1 - z0) / 2)
    builder.add_cylinder_visual(pose, radius, (z1 - z0) / 2, material=material)


def build_lamp(scene: ManiSkillScene, name: str = "lamp") -> Actor:
    """The kinematic lamp with its socket, in every sub-scene."""
    builder = scene.create_actor_builder()
    body, socket = _material(LAMP_COLOR), _material(SOCKET_COLOR)
    _add_cylinder(builder, LAMP_FOOT_RADIUS, 0.0, LAMP_FOOT_HEIGHT, body)
    _add_cylinder(builder, LAMP_STEM_RADIUS, LAMP_FOOT_HEIGHT, SOCKET_BOTTOM_Z, body)
    _add_cylinder(builder, SOCKET_DISC_RADIUS, SOCKET_BOTTOM_Z, SOCKET_SEAT_Z, socket)
    for half, pose in socket_slats():
        builder.add_box_collision(pose, half)
        builder.add_box_visual(pose, half, material=socket)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


def build_holder(scene: ManiSkillScene, name: str) -> Actor:
    """A kinematic bulb holder in every sub-scene, each with its own render material (per-env colours with
    ``set_color``), merged into one actor."""
    parts = []
    for i in range(scene.num_envs):
        builder = scene.create_actor_builder()
        material = _material((0.5, 0.5, 0.5))
        _add_cylinder(builder, HOLDER_RADIUS, 0.0, HOLDER_DISC_HEIGHT, material)
        for half, pose in holder_slats():
            builder.add_box_collision(pose, half)
            builder.add_box_visual(pose, half, material=material)
        builder.initial_pose = sapien.Pose()
        builder.set_scene_idxs([i])
        parts.append(builder.build_kinematic(name=f"{name}{PART_SEPARATOR}{i}"))
    return Actor.merge(parts, name=name)


def build_bulb(scene: ManiSkillScene, name: str) -> Actor:
    """A dynamic light bulb (glass sphere on a screw base, one rigid body) in every sub-scene."""
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(BULB_FRICTION, BULB_FRICTION, 0.0)
    volume = (
        4 / 3 * math.pi * BULB_GLASS_RADIUS**3
        + math.pi * BULB_GLASS_RADIUS**2 * 2 * BULB_BAND_HALF_HEIGHT
        + math.pi * BULB_BASE_RADIUS**2 * BULB_BASE_HEIGHT
    )
    density = BULB_MASS / volume  # PhysX adds up overlapping shapes
    glass = sapien.Pose(p=[0.0, 0.0, BULB_GLASS_Z])
    builder.add_sphere_collision(glass, BULB_GLASS_RADIUS, material=physics, density=density)
    builder.add_sphere_visual(glass, BULB_GLASS_RADIUS, material=_material(GLASS_COLOR))
    band = sapien.Pose(p=[0.0, 0.0, BULB_GLASS_Z], q=UPRIGHT)
    builder.add_cylinder_collision(band, BULB_GLASS_RADIUS, BULB_BAND_HALF_HEIGHT, material=physics, density=density)
    base = sapien.Pose(p=[0.0, 0.0, BULB_BASE_HEIGHT / 2], q=UPRIGHT)
    builder.add_cylinder_collision(base, BULB_BASE_RADIUS, BULB_BASE_HEIGHT / 2, material=physics, density=density)
    builder.add_cylinder_visual(base, BULB_BASE_RADIUS, BULB_BASE_HEIGHT / 2, material=_material(BASE_COLOR))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, BULB_REST_Z])
    return builder.build(name=name)
