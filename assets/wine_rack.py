"""RLBench's wine rack and wine bottle (``place_wine_at_rack_location``), built from primitives.

Rack frame: the origin is on the table under RLBench's ``rack`` dummy, +y along the slots (the way a bottle slides
in, bottom first, towards the back board), +x across them, +z up. The rack is kinematic (RLBench's is static) so it
can be re-posed per episode on the GPU too. It is RLBench's two crate layers (0.33 x 0.24 m, 0.13 m tall):

- two layers of 6 dowels (1.3 cm across, 18 cm long, along y) at RLBench's x positions, about 6 cm apart, with
  their tops 0.042 and 0.113 m above the table; a bottle lies along y in the groove between two top-layer dowels;
- a back board at y 0.109 that stops the bottle, a front rail under the dowels' front ends per layer, and two
  side boards at x -0.153 and 0.160. RLBench's 5 cm side boards reach about its layer's top, 1.9 cm above the
  dowel tops, which leaves a bottle in the right-hand groove 1 mm of play against the board at its widest point
  (1.4 cm above the dowels); here they end level with the dowel tops, so that a bottle lowered into an outer
  groove cannot jam on them.

Bottle frame: the origin is at the centre of the bottle's bottom face, +z along its axis towards the neck. The
bottle is RLBench's pair of cylinders in one dynamic body: the body 6 cm across and 18 cm tall, the neck 2.4 cm
across and 7.3 cm long, sunk 6.5 mm into the body (24.65 cm in all, RLBench's bounding box); 0.3 kg (RLBench: 0.54
kg, carried by a weld, not by friction), friction 1.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import UPRIGHT

DOWEL_X = (-0.1472, -0.0872, -0.0272, 0.0308, 0.0898, 0.1508)  # RLBench's, less the rack's x (0.0502)
DOWEL_PITCH = 0.06
DOWEL_RADIUS = 0.0065
DOWEL_TOP_Z = (0.042, 0.113)  # bottom layer, top layer
DOWEL_Y = (-0.072, 0.108)  # from the front rail to the back board: 18 cm
BOARD = 0.01  # thickness of every board
RACK_Y = (-0.121, 0.121)  # the side boards' length: the rack's 0.242 m depth
RACK_X = (-0.164, 0.165)
SIDE_X = (-0.1532, 0.1598)
BACK_Y = 0.109
BACK_TOP = 0.132  # RLBench's top layer ends 0.132 m above the table
FRONT_Y = -0.073
SLOT_NAMES = ("middle", "left", "right")
SLOT_X = (0.001, 0.120, -0.115)  # RLBench's success_{middle,left,right} sensors, less the rack's x
SLOT_Z = 0.1131  # the sensors' axis height
SLOT_RADIUS = 0.02
SLOT_Y = (-0.1, 0.1)  # the sensors run 0.2 m from y 0.1 (0.375 in RLBench's task frame) towards -y
RACK_COLOR = (0.78, 0.6, 0.42)

BOTTLE_RADIUS = 0.03
BOTTLE_BODY_HEIGHT = 0.18
NECK_RADIUS = 0.012
NECK_Z = (0.1735, 0.2465)
BOTTLE_HEIGHT = NECK_Z[1]
BOTTLE_MASS = 0.3
BOTTLE_FRICTION = 1.0
BOTTLE_COLOR = (0.08, 0.3, 0.12)
BOTTLE_REST_Z = math.sqrt((BOTTLE_RADIUS + DOWEL_RADIUS) ** 2 - (DOWEL_PITCH / 2) ** 2) + DOWEL_TOP_Z[1] - DOWEL_RADIUS
"""Height of the axis of a bottle lying in a top-layer groove, on the two dowels 6 cm apart (about 0.127 m)."""


def _board(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]):
    half = ((x[1] - x[0]) / 2, (y[1] - y[0]) / 2, (z[1] - z[0]) / 2)
    return half, sapien.Pose(p=[(x[0] + x[1]) / 2, (y[0] + y[1]) / 2, (z[0] + z[1]) / 2])


def rack_boxes() -> list[tuple[tuple[float, float, float], sapien.Pose]]:
    """(half size, pose in the rack frame) of the rack's boards: two side boards, the back board and the two
    front rails (each up to its layer's dowel axes)."""
    boxes = [_board((x - BOARD / 2, x + BOARD / 2), RACK_Y, (0.0, DOWEL_TOP_Z[1])) for x in SIDE_X]
    boxes.append(_board(RACK_X, (BACK_Y - BOARD / 2, BACK_Y + BOARD / 2), (0.0, BACK_TOP)))
    for top in DOWEL_TOP_Z:
        boxes.append(_board(RACK_X, (FRONT_Y - BOARD / 2, FRONT_Y + BOARD / 2), (top - 0.03, top - DOWEL_RADIUS)))
    return boxes


def dowel_poses() -> list[sapien.Pose]:
    """Poses (rack frame) of the 12 dowels' centres, x axis along the dowel (rack y), as SAPIEN cylinders lie."""
    along_y = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    y = (DOWEL_Y[0] + DOWEL_Y[1]) / 2
    return [sapien.Pose(p=[x, y, top - DOWEL_RADIUS], q=along_y) for top in DOWEL_TOP_Z for x in DOWEL_X]


def build_wine_rack(scene: ManiSkillScene, name: str = "wine_rack") -> Actor:
    """The kinematic rack in every sub-scene."""
    builder = scene.create_actor_builder()
    look = sapien.render.RenderMaterial(base_color=[*RACK_COLOR, 1.0])
    for half, pose in rack_boxes():
        builder.add_box_collision(pose, half)
        builder.add_box_visual(pose, half, material=look)
    half_length = (DOWEL_Y[1] - DOWEL_Y[0]) / 2
    for pose in dowel_poses():
        builder.add_cylinder_collision(pose, DOWEL_RADIUS, half_length)
        builder.add_cylinder_visual(pose, DOWEL_RADIUS, half_length, material=look)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


def _bottle_parts() -> list[tuple[float, float, float]]:
    """(radius, bottom z, top z) of the bottle's body and neck, bottle frame."""
    return [(BOTTLE_RADIUS, 0.0, BOTTLE_BODY_HEIGHT), (NECK_RADIUS, *NECK_Z)]


def build_bottle(scene: ManiSkillScene, name: str = "wine_bottle") -> Actor:
    """The dynamic bottle: body and neck cylinders in one body, 0.3 kg in all, friction 1."""
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(BOTTLE_FRICTION, BOTTLE_FRICTION, 0.0)
    look = sapien.render.RenderMaterial(base_color=[*BOTTLE_COLOR, 1.0])
    parts = _bottle_parts()
    density = BOTTLE_MASS / sum(math.pi * r**2 * (z1 - z0) for r, z0, z1 in parts)
    for r, z0, z1 in parts:
        pose = sapien.Pose(p=[0.0, 0.0, (z0 + z1) / 2], q=UPRIGHT)
        builder.add_cylinder_collision(pose, r, (z1 - z0) / 2, material=physics, density=density)
        builder.add_cylinder_visual(pose, r, (z1 - z0) / 2, material=look)
    builder.initial_pose = sapien.Pose()
    return builder.build(name=name)


def bottle_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points filling the bottle (bottle frame) no more than ``spacing`` apart: concentric rings in discs
    every ``spacing`` along the body and the neck, for overlap tests of the bottle against a volume."""
    out = []
    for radius, z0, z1 in _bottle_parts():
        rings = [np.zeros((1, 2))]
        for r in np.linspace(0.0, radius, math.ceil(radius / spacing) + 1)[1:]:
            n = math.ceil(2 * math.pi * r / spacing)
            a = np.arange(n) * 2 * math.pi / n
            rings.append(np.stack([r * np.cos(a), r * np.sin(a)], -1))
        disc = np.concatenate(rings)
        for z in np.linspace(z0, z1, math.ceil((z1 - z0) / spacing) + 1):
            out.append(np.hstack([disc, np.full((len(disc), 1), z)]))
    return np.concatenate(out)
