"""RLBench's trays of ``empty_container``: the large grey tray with flared walls and the two small coloured ones,
built from box plates.

Tray frame: the origin is on the table under the centre of the floor, +z up; a small tray's long side runs along
+x. RLBench's plates are 1.5 mm thick; these are ``PLATE`` thick so that PhysX keeps small objects dropped onto
them from tunnelling through, with the inside sizes kept.
"""

from __future__ import annotations

import math

import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import PART_SEPARATOR

PLATE = 0.003
LARGE_FLOOR = 0.25  # the large tray's square floor
LARGE_WALL = (0.30, 0.06)  # length, slant height
LARGE_OUTER = 0.318  # outer size at the rim: the walls flare outward
LARGE_COLOR = (0.74, 0.74, 0.74)
SMALL_FLOOR = (0.20, 0.125)
SMALL_WALL_HEIGHT = 0.05
_FLARE = math.asin((LARGE_OUTER - LARGE_FLOOR) / 2 / LARGE_WALL[1])  # the walls' lean from vertical
LARGE_HEIGHT = LARGE_WALL[1] * math.cos(_FLARE)


def _plate(center, half, angle: float = 0.0, axis: str = "x") -> tuple[tuple[float, float, float], sapien.Pose]:
    """(half size, pose in the tray frame) of a plate centred at ``center``, turned by ``angle`` about ``axis``."""
    c, s = math.cos(angle / 2), math.sin(angle / 2)
    q = [c, s, 0.0, 0.0] if axis == "x" else [c, 0.0, s, 0.0]
    return half, sapien.Pose(p=list(center), q=q)


def large_tray_plates() -> list[tuple[tuple[float, float, float], sapien.Pose]]:
    """The floor and the four flared walls: each wall's bottom edge on the floor's edge, its top edge at the rim."""
    h = LARGE_FLOOR / 2
    plates = [_plate((0.0, 0.0, PLATE / 2), (h, h, PLATE / 2))]
    run = (LARGE_OUTER - LARGE_FLOOR) / 2  # how far out the top edge leans
    mid_r, mid_z = h + run / 2, LARGE_HEIGHT / 2 + PLATE
    half = (LARGE_WALL[0] / 2, PLATE / 2, LARGE_WALL[1] / 2)
    for sign in (-1.0, 1.0):
        # walls along x lean out in +-y (a turn about x); walls along y lean out in +-x (a turn about y)
        plates.append(_plate((0.0, sign * mid_r, mid_z), half, -sign * _FLARE, "x"))
        plates.append(_plate((sign * mid_r, 0.0, mid_z), (PLATE / 2, half[0], half[2]), sign * _FLARE, "y"))
    return plates


def small_tray_plates() -> list[tuple[tuple[float, float, float], sapien.Pose]]:
    """The floor and four upright walls around it, the floor ``SMALL_FLOOR`` inside the walls."""
    hx, hy, hz = SMALL_FLOOR[0] / 2, SMALL_FLOOR[1] / 2, SMALL_WALL_HEIGHT / 2
    t = PLATE / 2
    return [
        _plate((0.0, 0.0, t), (hx + PLATE, hy + PLATE, t)),
        _plate((0.0, hy + t, hz), (hx + PLATE, t, hz)),
        _plate((0.0, -hy - t, hz), (hx + PLATE, t, hz)),
        _plate((hx + t, 0.0, hz), (t, hy, hz)),
        _plate((-hx - t, 0.0, hz), (t, hy, hz)),
    ]


def build_tray(scene: ManiSkillScene, name: str, plates, color=(0.5, 0.5, 0.5)) -> Actor:
    """A kinematic tray of ``plates`` in every sub-scene, each with its own render material (per-env colours with
    ``set_color``), merged into one actor."""
    parts = []
    for i in range(scene.num_envs):
        builder = scene.create_actor_builder()
        look = sapien.render.RenderMaterial(base_color=[*color, 1.0])
        for half, pose in plates:
            builder.add_box_collision(pose, half)
            builder.add_box_visual(pose, half, material=look)
        builder.initial_pose = sapien.Pose()
        builder.set_scene_idxs([i])
        parts.append(builder.build_kinematic(name=f"{name}{PART_SEPARATOR}{i}"))
    return Actor.merge(parts, name=name)
