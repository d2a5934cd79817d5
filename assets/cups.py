"""RLBench's tapered, thin-walled cups (``stack_cups``), built from convex boxes so that they really nest.

Cup frame: the origin is on the table under the cup's axis, +z up. A cup is one dynamic rigid body: a bottom
disc and ``CUP_SLATS`` thin box slats leaning outwards around a truncated cone (outer radius ``CUP_BOTTOM_RADIUS``
at the base, ``CUP_TOP_RADIUS`` at the rim, ``CUP_HEIGHT`` tall). RLBench's cup has 18 slats 1 mm x 2 cm x 14 cm
and a 6 cm disc, 0.053 kg. These slats are as wide as the rim needs to be closed, so they overlap towards the
base. A cup lowered into another one settles ``NEST_STEP`` higher than it, the lower corners of its slats
resting on the other's inner faces.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import PART_SEPARATOR, UPRIGHT

CUP_BOTTOM_RADIUS = 0.03
CUP_TOP_RADIUS = 0.0465
CUP_HEIGHT = 0.14
CUP_WALL = 0.002
CUP_BOTTOM = 0.003  # bottom disc thickness
CUP_SLATS = 24
CUP_MASS = 0.05
CUP_FRICTION = 1.0
CUP_TAPER = math.atan2(CUP_TOP_RADIUS - CUP_BOTTOM_RADIUS, CUP_HEIGHT)  # the wall's lean from vertical
SLAT_HALF_WIDTH = CUP_TOP_RADIUS * math.tan(math.pi / CUP_SLATS)  # the slats close the ring at the rim
# Towards the base the wide slats overlap and each one's outer corner stands out of its neighbour's face by this
# much; a nested cup's corners rest on the other cup's inner faces.
_CORNER = (
    CUP_BOTTOM_RADIUS * math.cos(2 * math.pi / CUP_SLATS)
    + SLAT_HALF_WIDTH * math.sin(2 * math.pi / CUP_SLATS)
    - CUP_BOTTOM_RADIUS
)
NEST_STEP = (CUP_WALL / math.cos(CUP_TAPER) + _CORNER) / math.tan(CUP_TAPER)
"""How much higher a cup nested in another stands: 2.19 cm (2.18 cm measured in simulation)."""


def outer_radius(z: float | np.ndarray) -> float | np.ndarray:
    """The radius of the cup's outer surface at height ``z`` above its base."""
    return CUP_BOTTOM_RADIUS + (CUP_TOP_RADIUS - CUP_BOTTOM_RADIUS) * np.asarray(z) / CUP_HEIGHT


def wall_radius(z: float) -> float:
    """The radius of the middle of the wall at height ``z`` (where a pinch of the rim closes on it)."""
    return float(outer_radius(z)) - CUP_WALL / (2 * math.cos(CUP_TAPER))


def slat_boxes() -> list[tuple[tuple[float, float, float], sapien.Pose]]:
    """(half size, pose in the cup frame) of the slats: box x radial (the wall's thickness), y tangential, z along
    the wall; the outer face runs from the base's outer edge to the rim."""
    length = CUP_HEIGHT / math.cos(CUP_TAPER)
    half = (CUP_WALL / 2, SLAT_HALF_WIDTH, length / 2)
    r = (CUP_BOTTOM_RADIUS + CUP_TOP_RADIUS) / 2 - CUP_WALL / 2 * math.cos(CUP_TAPER)
    z = CUP_HEIGHT / 2 + CUP_WALL / 2 * math.sin(CUP_TAPER)
    lean = sapien.Pose(q=[math.cos(CUP_TAPER / 2), 0.0, math.sin(CUP_TAPER / 2), 0.0])  # tilts local z to +x
    boxes = []
    for k in range(CUP_SLATS):
        a = 2 * math.pi * k / CUP_SLATS
        around = sapien.Pose(p=[r * math.cos(a), r * math.sin(a), z], q=[math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])
        boxes.append((half, around * lean))
    return boxes


def _density() -> float:
    slats = sum(8 * math.prod(half) for half, _ in slat_boxes())
    disc = math.pi * (CUP_BOTTOM_RADIUS - CUP_WALL) ** 2 * CUP_BOTTOM
    return CUP_MASS / (slats + disc)


def build_cup(scene: ManiSkillScene, name: str) -> Actor:
    """A dynamic cup in every sub-scene, each with its own render material (per-env colours with ``set_color``),
    merged into one actor."""
    density = _density()
    bottom = sapien.Pose(p=[0.0, 0.0, CUP_BOTTOM / 2], q=UPRIGHT)
    parts = []
    for i in range(scene.num_envs):
        builder = scene.create_actor_builder()
        physics = sapien.physx.PhysxMaterial(CUP_FRICTION, CUP_FRICTION, 0.0)
        look = sapien.render.RenderMaterial(base_color=[0.5, 0.5, 0.5, 1.0])
        builder.add_cylinder_collision(
            bottom, CUP_BOTTOM_RADIUS - CUP_WALL, CUP_BOTTOM / 2, material=physics, density=density
        )
        builder.add_cylinder_visual(bottom, CUP_BOTTOM_RADIUS - CUP_WALL, CUP_BOTTOM / 2, material=look)
        for half, pose in slat_boxes():
            builder.add_box_collision(pose, half, material=physics, density=density)
            builder.add_box_visual(pose, half, material=look)
        builder.initial_pose = sapien.Pose()
        builder.set_scene_idxs([i])
        parts.append(builder.build(name=f"{name}{PART_SEPARATOR}{i}"))
    return Actor.merge(parts, name=name)


def cup_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points on the cup (cup frame) no more than ``spacing`` apart: rings filling the bottom disc and
    rings on the outer wall every ``spacing`` up to the rim, for overlap tests of the cup against a volume."""
    rings = []
    for r in np.linspace(0.0, CUP_BOTTOM_RADIUS, math.ceil(CUP_BOTTOM_RADIUS / spacing) + 1):
        n = max(1, math.ceil(2 * math.pi * r / spacing))
        a = np.arange(n) * 2 * math.pi / n
        rings.append(np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], -1))
    for z in np.linspace(0.0, CUP_HEIGHT, math.ceil(CUP_HEIGHT / spacing) + 1)[1:]:
        r = float(outer_radius(z))
        n = math.ceil(2 * math.pi * r / spacing)
        a = np.arange(n) * 2 * math.pi / n
        rings.append(np.stack([r * np.cos(a), r * np.sin(a), np.full(n, z)], -1))
    return np.concatenate(rings)
