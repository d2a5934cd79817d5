"""RLBench's nine groceries and the open-front cupboard of ``put_groceries_in_cupboard``, built from primitives.

RLBench's model of this task is missing; the groceries are boxes and cylinders of the nominal sizes of the YCB
objects the task names (see ``tasks/short_horizon/put_groceries_in_cupboard.py`` for the deviations).

Grocery frame: the origin is at the item's centre, +z up as it stands on the table, +y along its narrowest
horizontal side (a top-down grasp closes the fingers along +y), +x along the other one. Cylinders stand on a cap.

Cupboard frame: the origin is on the table under the centre of the footprint, +x points into the cupboard from
its open front (the front plane is x = -depth / 2), +z up. The cupboard is one kinematic actor: two side walls,
a back wall, a closed plinth whose top is the bottom shelf, a middle shelf and a top plate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import UPRIGHT

GROCERY_FRICTION = 1.0
CUPBOARD_COLOR = (0.55, 0.37, 0.22)
SHELF_COLOR = (0.72, 0.56, 0.38)


@dataclass(frozen=True)
class Grocery:
    """One grocery item: its name (the actor's), its size in its frame (x, y, z; a cylinder's x and y are its
    diameter), whether it is a cylinder, its mass in kg and its colour."""

    name: str
    size: tuple[float, float, float]
    cylinder: bool
    mass: float
    color: tuple[float, float, float]

    @property
    def half_size(self) -> tuple[float, float, float]:
        return (self.size[0] / 2, self.size[1] / 2, self.size[2] / 2)

    @property
    def footprint_radius(self) -> float:
        """The radius of the smallest circle about the origin that holds the footprint."""
        return self.size[0] / 2 if self.cylinder else math.hypot(self.size[0], self.size[1]) / 2


GROCERIES = (
    Grocery("crackers", (0.16, 0.06, 0.21), False, 0.40, (0.80, 0.14, 0.10)),  # YCB cracker box
    Grocery("chocolate_jello", (0.11, 0.035, 0.089), False, 0.19, (0.36, 0.20, 0.10)),  # pudding box, on edge
    Grocery("strawberry_jello", (0.085, 0.028, 0.073), False, 0.10, (0.90, 0.30, 0.40)),  # gelatin box, on edge
    Grocery("soup", (0.066, 0.066, 0.101), True, 0.35, (0.75, 0.10, 0.12)),  # tomato soup can
    Grocery("tuna", (0.07, 0.07, 0.0335), True, 0.17, (0.25, 0.45, 0.75)),  # tuna fish can, 7 cm across
    Grocery("spam", (0.10, 0.05, 0.08), False, 0.37, (0.15, 0.25, 0.60)),  # potted meat can
    Grocery("coffee", (0.07, 0.07, 0.14), True, 0.40, (0.10, 0.15, 0.35)),  # master chef can, 7 cm across
    Grocery("mustard", (0.095, 0.058, 0.19), False, 0.40, (0.95, 0.80, 0.10)),  # mustard bottle, as a box
    Grocery("sugar", (0.09, 0.04, 0.175), False, 0.40, (0.93, 0.93, 0.88)),  # sugar box
)
"""RLBench's nine groceries, in its variation order."""


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def build_grocery(scene: ManiSkillScene, item: Grocery) -> Actor:
    """A dynamic grocery of ``item.mass`` kg and friction ``GROCERY_FRICTION``, in every sub-scene."""
    builder = scene.create_actor_builder()
    material = sapien.physx.PhysxMaterial(GROCERY_FRICTION, GROCERY_FRICTION, 0.0)
    hx, hy, hz = item.half_size
    if item.cylinder:
        density = item.mass / (math.pi * hx**2 * item.size[2])
        upright = sapien.Pose(q=UPRIGHT)
        builder.add_cylinder_collision(upright, hx, hz, material=material, density=density)
        builder.add_cylinder_visual(upright, hx, hz, material=_material(item.color))
    else:
        density = item.mass / float(np.prod(item.size))
        builder.add_box_collision(half_size=item.half_size, material=material, density=density)
        builder.add_box_visual(half_size=item.half_size, material=_material(item.color))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, hz])
    return builder.build(name=item.name)


def grocery_surface_points(item: Grocery, spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points on the item's surface (its frame), no more than ``spacing`` apart, for overlap tests."""
    hx, hy, hz = item.half_size

    def steps(half: float) -> np.ndarray:
        return np.linspace(-half, half, math.ceil(2 * half / spacing) + 1)

    z = steps(hz)
    if item.cylinder:
        rings = [np.zeros((1, 2))]
        for r in np.linspace(0.0, hx, math.ceil(hx / spacing) + 1)[1:]:
            n = math.ceil(2 * math.pi * r / spacing)
            a = np.arange(n) * (2 * math.pi / n)
            rings.append(np.stack([r * np.cos(a), r * np.sin(a)], -1))
        disc, rim = np.concatenate(rings), rings[-1]
        caps = [np.hstack([disc, np.full((len(disc), 1), s * hz)]) for s in (-1, 1)]
        side = np.concatenate([np.hstack([rim, np.full((len(rim), 1), zi)]) for zi in z])
        return np.concatenate([*caps, side])
    x, y = steps(hx), steps(hy)
    faces = []
    for axis, (u, v) in ((0, (y, z)), (1, (x, z)), (2, (x, y))):
        uu, vv = (g.ravel() for g in np.meshgrid(u, v))
        for s in (-1, 1):
            face = np.zeros((len(uu), 3))
            face[:, axis] = s * item.half_size[axis]
            face[:, [a for a in range(3) if a != axis]] = np.stack([uu, vv], -1)
            faces.append(face)
    return np.unique(np.concatenate(faces).round(6), axis=0)


# ----------------------------------------------------------------------------------------------- cupboard
@dataclass(frozen=True)
class CupboardParams:
    """Dimensions of the cupboard in metres: outer width (y), depth (x), height, plate thickness, the height of
    the bottom shelf's top (the plinth's) and of the middle shelf's underside above the table."""

    width: float = 0.30
    depth: float = 0.25
    height: float = 0.62
    plate: float = 0.015
    bottom_shelf: float = 0.22
    middle_shelf: float = 0.47

    def boxes(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
        """(half size, centre) of the cupboard's plates in its frame."""
        d, w, h, t = self.depth / 2, self.width / 2, self.height, self.plate
        inner_w = w - t
        return [
            ((d, inner_w, self.bottom_shelf / 2), (0.0, 0.0, self.bottom_shelf / 2)),  # plinth
            ((d, t / 2, h / 2), (0.0, w - t / 2, h / 2)),  # side walls
            ((d, t / 2, h / 2), (0.0, -w + t / 2, h / 2)),
            ((t / 2, inner_w, (h - self.bottom_shelf) / 2), (d - t / 2, 0.0, (h + self.bottom_shelf) / 2)),  # back
            (((2 * d - t) / 2, inner_w, t / 2), (-t / 2, 0.0, self.middle_shelf + t / 2)),  # middle shelf
            ((d, w, t / 2), (0.0, 0.0, h - t / 2)),  # top
        ]

    def bottom_compartment(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(half size, centre) of the open space above the bottom shelf, from the front plane to the back wall."""
        half = ((self.depth - self.plate) / 2, self.width / 2 - self.plate, (self.middle_shelf - self.bottom_shelf) / 2)
        return half, (-self.plate / 2, 0.0, (self.middle_shelf + self.bottom_shelf) / 2)


def build_cupboard(scene: ManiSkillScene, name: str = "cupboard", params: CupboardParams = CupboardParams()) -> Actor:
    """The cupboard as a kinematic actor (re-posable per env on CPU and GPU), in every sub-scene."""
    builder = scene.create_actor_builder()
    for k, (half, center) in enumerate(params.boxes()):
        builder.add_box_collision(sapien.Pose(p=center), half)
        color = SHELF_COLOR if k in (0, 4) else CUPBOARD_COLOR  # the plinth (the bottom shelf) and the middle shelf
        builder.add_box_visual(sapien.Pose(p=center), half, material=_material(color))
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)
