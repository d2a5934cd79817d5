"""The shoebox and the two shoes of PutShoesInBox / TakeShoesOutOfBox (RLBench's models are missing: both are
invented here, to the estimates of ``docs/RLBENCH_TASKS.md`` 4.15).

Box frame: the origin on the table under the centre of the box's footprint, +x from the front (the side facing
the robot) to the back, where the lid is hinged, +y to the box's left seen from the front, +z up.

- Root link ``shoebox_base`` (fixed): RLBench's ``open_box`` base, 0.25 deep x 0.35 wide x 0.15 tall, built from
  ``PLATE`` (6 mm) box plates: a floor and four walls, open at the top.
- Revolute link ``shoebox_lid``: a 0.268 x 0.35 x 0.01 m plate lying on the walls (RLBench's lid), hinged along
  the top of the back wall's outer edge, overhanging the front wall by 1.8 cm, with two tabs (3 x 6 x 1 cm) out of
  its front edge, 10 cm either side of its middle, to lift it by (the xArm7 cannot fold its arm to push a tab
  straight in front of its base, low and 0.3 m away: it pushes the one to the side it reaches). The joint
  ``shoebox_lid_joint`` turns about the box's +y through the hinge line (SAPIEN's joint x turned onto y):
  positive angles lift the front edge, towards the back. Its limits are [0, 2.37] rad: 0 is closed, resting on
  its limit (RLBench's lower limit, -0.25, would let the lid sink into the box, whose walls PhysX does not
  collide with their own child link); 2.37 is RLBench's upper limit, 46 deg past vertical, where an opened lid
  comes to rest on its own weight; short of vertical it falls shut. 0.15 kg (a cardboard lid), with a little
  damping and friction.

Lid link frame: on the hinge line, parallel to the box frame with the lid closed; the plate lies on its x-y plane
from x = -``LID_DEPTH`` to 0, z from 0 to ``LID_THICKNESS``.

Shoe frame: the origin on the sole's underside, under the centre of the shoe's footprint's bounding box, +x from the
heel to the toe, +y to the shoe's left, +z up. A shoe (``shoe_mesh``) is one procedural, closed, concave mesh: a
sole 1.2 cm thick standing 1.5 mm out round the upper, the upper's outer wall rising from it and rounding over
into a domed toe box, and, over the back half, the foot opening: a pocket 1.5 cm above the underside, 4.5 cm
across and 10 cm long, inside the collar. The left shoe is the right one mirrored (its arch on the other side).
It is decomposed once with coacd and the pieces are cached (``assets/convex.py``); 0.2 kg, friction 1.

RLBench's shoes (est. 0.25 x 0.09 x 0.09 m) are scaled to 0.213 x 0.068 x 0.074 m: the xArm7's hand opens 8 cm,
so the shoe it grasps across must be narrower than that with room for the fingers (5.5 cm where it is gripped,
top-down across the upper's walls by the front of the opening, over its centre of mass), and two shoes must lie
side by side in the box, their length along its 0.238 m inner depth (1.25 cm to spare at either end), the hand
(20 cm along its fingers' closing axis) between the side walls.
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import sapien
import trimesh
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.articulation import Articulation

from manilong_ms.assets.appliance import Boxes, box_density, jointed_link, material, restore_joint_friction
from manilong_ms.assets.convex import convex_parts
from manilong_ms.cache import atomic_path, cache_dir

# ------------------------------------------------------------------------------------------------ the box
BOX_DEPTH = 0.25
BOX_WIDTH = 0.35
BOX_HEIGHT = 0.15
PLATE = 0.006
INNER_HALF = (BOX_DEPTH / 2 - PLATE, BOX_WIDTH / 2 - PLATE)
"""half the inner depth and width (box frame x, y)"""
FLOOR_TOP = PLATE

LID_DEPTH = 0.268
LID_THICKNESS = 0.01
LID_MASS = 0.15
TAB_DEPTH, TAB_WIDTH = 0.03, 0.06
TAB_Y = 0.1  # the tabs' middles either side of the lid's middle
HINGE = (BOX_DEPTH / 2, 0.0, BOX_HEIGHT)
"""the hinge line's point in the box frame (the top of the back wall's outer edge)"""
LID_LIMITS = (0.0, 2.37)
LID_DAMPING = 0.02  # N m s / rad
LID_FRICTION = 0.01  # PhysX's joint friction coefficient

BOX_COLOR = (0.78, 0.55, 0.32)
INSIDE_COLOR = (0.88, 0.8, 0.68)
LID_COLOR = (0.72, 0.5, 0.3)
TAB_COLOR = (0.9, 0.9, 0.88)


def base_boxes() -> Boxes:
    """(part, half size, centre in the box frame) of the base's plates: the floor and four walls."""
    d, w, t, h = BOX_DEPTH / 2, BOX_WIDTH / 2, PLATE / 2, BOX_HEIGHT
    wall_h = (h - PLATE) / 2
    wall_z = PLATE + wall_h
    return [
        ("floor", (d, w, t), (0.0, 0.0, t)),
        ("front", (t, w, wall_h), (-d + t, 0.0, wall_z)),
        ("back", (t, w, wall_h), (d - t, 0.0, wall_z)),
        ("left", (d - PLATE, t, wall_h), (0.0, w - t, wall_z)),
        ("right", (d - PLATE, t, wall_h), (0.0, -w + t, wall_z)),
    ]


def lid_boxes() -> Boxes:
    """(part, half size, centre in the lid link frame) of the lid: its plate and the two tabs out of its front
    edge (``tab_left`` at +y)."""
    t = LID_THICKNESS / 2
    tab = (TAB_DEPTH / 2, TAB_WIDTH / 2, t)
    return [
        ("plate", (LID_DEPTH / 2, BOX_WIDTH / 2, t), (-LID_DEPTH / 2, 0.0, t)),
        ("tab_left", tab, (-LID_DEPTH - TAB_DEPTH / 2, TAB_Y, t)),
        ("tab_right", tab, (-LID_DEPTH - TAB_DEPTH / 2, -TAB_Y, t)),
    ]


TAB_RADIUS = LID_DEPTH + TAB_DEPTH / 2
"""the tabs' middles from the hinge line, along the lid"""


def build_shoebox(scene: ManiSkillScene, name: str = "shoebox") -> Articulation:
    """The shoebox in every sub-scene: a fixed-root articulation (its base re-posed per env with ``set_pose``)
    whose lid joint is passive."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = sapien.Pose()
    base = builder.create_link_builder()
    base.set_name(f"{name}_base")
    for part, half, center in base_boxes():
        base.add_box_collision(sapien.Pose(p=center), half)
        color = INSIDE_COLOR if part == "floor" else BOX_COLOR
        base.add_box_visual(sapien.Pose(p=center), half, material=material(color))
    lid = jointed_link(
        builder, base, f"{name}_lid", "revolute", LID_LIMITS, HINGE, math.pi / 2, LID_FRICTION, LID_DAMPING
    )
    boxes = lid_boxes()
    density = box_density(boxes, LID_MASS)
    grip = sapien.physx.PhysxMaterial(1.0, 1.0, 0.0)
    for part, half, center in boxes:
        lid.add_box_collision(sapien.Pose(p=center), half, material=grip, density=density)
        lid.add_box_visual(
            sapien.Pose(p=center), half, material=material(TAB_COLOR if part.startswith("tab") else LID_COLOR)
        )
    box = builder.build(name=name, fix_root_link=True)
    restore_joint_friction(box, LID_FRICTION)
    return box


# ------------------------------------------------------------------------------------------------ the shoes
SHOE_LENGTH = 0.21
SHOE_MASS = 0.2
SHOE_FRICTION = 1.0
SOLE_THICKNESS = 0.012
SOLE_FLARE = 0.0015  # the sole stands out this far round the upper
INSOLE = 0.015  # the opening's floor above the underside
OPENING_CENTER = 0.067  # from the heel
OPENING_HALF = (0.05, 0.0225)  # half its length and width
SHOE_RING = 96  # points round each ring of the visual mesh
COLLISION_RING = 48  # and of the mesh coacd decomposes (7.5 deg apart: within 0.3 mm of the visual one)
SHOE_GENERATOR_VERSION = 1  # bump when the shape changes: it keys the cache
SHOE_SIDES = ("left", "right")
UPPER_COLOR = (0.16, 0.3, 0.6)
SOLE_COLOR = (0.93, 0.93, 0.9)

_KNOTS = np.array([0.0, 0.12, 0.3, 0.48, 0.66, 0.74, 1.0])
_LATERAL = np.array([0.026, 0.027, 0.028, 0.029, 0.0335, 0.0335, 0.03])
_MEDIAL = np.array([0.026, 0.027, 0.027, 0.025, 0.033, 0.034, 0.032])
"""the right shoe's half widths (outer side -y, arch side +y) along its length (0 heel .. 1 toe), before the ends are
rounded off"""
_TOP_KNOTS = np.array([0.0, 0.3, 0.55, 0.75, 1.0])
_TOP = np.array([0.075, 0.072, 0.064, 0.052, 0.042])
"""the upper's crown height along the shoe (the collar round the opening, the instep, the toe box)"""
_SHOULDER_DROP = np.array([0.012, 0.012, 0.012, 0.014, 0.016])
"""how far below the crown the outer wall's vertical part ends and the upper rounds over"""
_DOME = (1.0, 0.8, 0.55, 0.3, 0.12, 0.0)
"""the rings of the upper between the opening (0) and the outer wall's top (1)"""


def _half_widths(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The right shoe's half widths (outer side, arch side) at ``u`` along its length (0 heel, 1 toe), the heel
    rounded over its first 12 % and the toe over its last 28 %."""
    heel = np.sqrt(np.clip(1 - ((0.12 - np.minimum(u, 0.12)) / 0.12) ** 2, 0.0, 1.0))
    toe = np.sqrt(np.clip(1 - ((np.maximum(u, 0.72) - 0.72) / 0.28) ** 2, 0.0, 1.0))
    cap = heel * toe
    return np.interp(u, _KNOTS, _LATERAL) * cap, np.interp(u, _KNOTS, _MEDIAL) * cap


def footprint(n: int = 400) -> np.ndarray:
    """(2n, 2) the right shoe's outline (shoe frame before centring: the heel at x = 0), counter-clockwise."""
    u = 0.5 - 0.5 * np.cos(np.linspace(0.0, math.pi, n))  # denser at the rounded ends
    lateral, medial = _half_widths(u)
    x = u * SHOE_LENGTH
    right = np.stack([x, -lateral], 1)  # heel to toe along the outer side
    left = np.stack([x, medial], 1)[::-1]  # back along the arch side
    return np.concatenate([right, left])


def _radii(outline: np.ndarray, center: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """The distance from ``center`` to the outline (star-shaped about it) along each of ``angles``."""
    rel = outline - center
    a = np.arctan2(rel[:, 1], rel[:, 0])
    r = np.linalg.norm(rel, axis=1)
    order = np.argsort(a)
    a, r = a[order], r[order]
    return np.interp(angles, np.concatenate([a - 2 * np.pi, a, a + 2 * np.pi]), np.tile(r, 3))


def _ring_faces(a: int, b: int, n: int) -> list[list[int]]:
    """Quads (as two triangles) joining ring ``a`` (vertices a..a+n-1) to ring ``b``."""
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[a + i, a + j, b + j], [a + i, b + j, b + i]]
    return faces


def _fan(center: int, ring: int, n: int) -> list[list[int]]:
    return [[center, ring + (i + 1) % n, ring + i] for i in range(n)]


def _rings_plan(side: str, ring: int = SHOE_RING) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The opening's centre (2,) and the plan-view rings of ``side``'s shoe, ``ring`` points each at the same
    angles about that centre: the upper's outer wall (n, 2) and the opening's edge (n, 2), before centring."""
    if side not in SHOE_SIDES:
        raise ValueError(f"shoe side {side!r} is not one of {SHOE_SIDES}")
    angles = np.linspace(-math.pi, math.pi, ring, endpoint=False)
    center = np.array([OPENING_CENTER, 0.0])
    direction = np.stack([np.cos(angles), np.sin(angles)], 1)
    outer = center + _radii(footprint(), center, angles)[:, None] * direction
    ax, ay = OPENING_HALF
    opening = center + (ax * ay / np.hypot(ay * np.cos(angles), ax * np.sin(angles)))[:, None] * direction
    return center, outer, opening


def _flared(ring: np.ndarray, center: np.ndarray, by: float) -> np.ndarray:
    """``ring`` moved ``by`` outward from ``center``."""
    rel = ring - center
    return ring + by * rel / np.linalg.norm(rel, axis=1, keepdims=True)


def _closed(rings: list[np.ndarray], bottom: np.ndarray, top: np.ndarray, side: str) -> trimesh.Trimesh:
    """The closed mesh of ``rings`` ((n, 3) each, joined in order) capped by fans from the points ``bottom`` (to
    the first ring) and ``top`` (to the last), in the shoe frame: centred on the footprint, mirrored for the left
    shoe."""
    n = len(rings[0])
    vertices = np.concatenate([*rings, [bottom, top]])
    faces = _fan(len(vertices) - 2, 0, n)
    for k in range(len(rings) - 1):
        faces += _ring_faces(k * n, (k + 1) * n, n)
    faces += [f[::-1] for f in _fan(len(vertices) - 1, (len(rings) - 1) * n, n)]
    vertices[:, 0] -= SHOE_LENGTH / 2
    if side == "left":
        vertices[:, 1] *= -1
    mesh = trimesh.Trimesh(vertices, np.asarray(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def _footprint_center(side: str) -> np.ndarray:
    """The centre of ``side``'s footprint's bounding box (sole included), heel at x = 0 before mirroring."""
    center, outer, _ = _rings_plan(side)
    sole = _flared(outer, center, SOLE_FLARE)
    lo, hi = sole.min(0), sole.max(0)
    c = (lo + hi) / 2 - [SHOE_LENGTH / 2, 0.0]
    return np.array([c[0], -c[1] if side == "left" else c[1], 0.0])


def shoe_mesh(side: str, ring: int = SHOE_RING) -> trimesh.Trimesh:
    """The ``side`` ("left" or "right") shoe's closed mesh in the shoe frame (see the module's docstring): the sole,
    the upper's outer wall, its rounded top in rings from the wall's top to the opening's edge, the opening's wall
    down to the insole and the insole; ``ring`` points round each ring."""
    center, outer, opening = _rings_plan(side, ring)
    sole = _flared(outer, center, SOLE_FLARE)
    n = len(outer)

    def heights(points: np.ndarray, table: np.ndarray) -> np.ndarray:
        return np.interp(points[:, 0] / SHOE_LENGTH, _TOP_KNOTS, table)

    shoulder = heights(outer, _TOP) - heights(outer, _SHOULDER_DROP)
    rings = [
        np.column_stack([sole, np.zeros(n)]),
        np.column_stack([sole, np.full(n, SOLE_THICKNESS)]),
        np.column_stack([outer, np.full(n, SOLE_THICKNESS)]),
        np.column_stack([outer, shoulder]),
    ]
    for t in _DOME[1:-1]:  # from the wall's top up and in, over the dome of the upper, to the opening's edge
        p = opening + t * (outer - opening)
        rings.append(np.column_stack([p, heights(p, _TOP) - heights(p, _SHOULDER_DROP) * (1 - math.sqrt(1 - t**2))]))
    rings.append(np.column_stack([opening, heights(opening, _TOP)]))
    rings.append(np.column_stack([opening, np.full(n, INSOLE)]))
    mesh = _closed(rings, np.array([*center, 0.0]), np.array([*center, INSOLE]), side)
    mesh.apply_translation(-_footprint_center(side))
    return mesh


def sole_mesh(side: str) -> trimesh.Trimesh:
    """The sole drawn in its own colour: its outline 0.5 mm out, from the underside to 0.5 mm over its top (shoe
    frame)."""
    center, outer, _ = _rings_plan(side)
    sole = _flared(outer, center, SOLE_FLARE + 0.0005)
    n = len(sole)
    top = SOLE_THICKNESS + 0.0005
    rings = [np.column_stack([sole, np.zeros(n)]), np.column_stack([sole, np.full(n, top)])]
    mesh = _closed(rings, np.array([*center, 0.0]), np.array([*center, top]), side)
    mesh.apply_translation(-_footprint_center(side))
    return mesh


@dataclass(frozen=True)
class Shoe:
    """One shoe as the tasks read it: its convex pieces and visual meshes (files), its pieces' vertices, centre of
    mass, volume and bounds (shoe frame), and where it is grasped."""

    side: str
    parts: tuple[Path, ...]
    visuals: tuple[Path, Path]
    """the visual meshes of the upper and of the sole"""
    vertices: np.ndarray
    center_of_mass: np.ndarray
    volume: float

    grasp: np.ndarray
    """the TCP of a top-down grasp across the shoe (shoe frame): at its centre of mass's x, midway across the upper
    there, the finger pads' top edges 2 mm under the top of the upper's vertical outer wall"""
    grasp_width: float
    """the shoe's width between the pads there"""

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3): the shoe's axis-aligned bounds in its frame."""
        return np.stack([self.vertices.min(0), self.vertices.max(0)])


PAD_HALF = 0.0095  # the finger pads reach this far either side of the TCP along the hand's axis
PAD_CLEARANCE = 0.002


def _shoulder(x: float, side: str) -> float:
    """The top of the upper's vertical outer wall at shoe-frame ``x``."""
    u = (x + _footprint_center(side)[0] + SHOE_LENGTH / 2) / SHOE_LENGTH
    return float(np.interp(u, _TOP_KNOTS, _TOP) - np.interp(u, _TOP_KNOTS, _SHOULDER_DROP))


def _collision_parts(side: str) -> tuple[Path, ...]:
    """The convex pieces of ``side``'s shoe: the right shoe's are coacd's (``convex_parts``, cached); the left
    shoe's are them mirrored, written once beside them (one decomposition for the pair, 6 s)."""
    key = dict(side="right", generator=SHOE_GENERATOR_VERSION, ring=COLLISION_RING)
    right = convex_parts("shoe_right", key, lambda: shoe_mesh("right", COLLISION_RING))
    if side == "right":
        return tuple(right)
    out = right[0].parent.with_name(right[0].parent.name + "-mirrored")
    if not out.is_dir():
        tmp = out.with_name(out.name + f".tmp{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for path in right:
            piece = trimesh.load(path, force="mesh")
            trimesh.Trimesh(piece.vertices * [1.0, -1.0, 1.0], piece.faces[:, ::-1]).export(tmp / path.name)
        try:
            tmp.rename(out)
        except OSError:  # another process wrote them first
            shutil.rmtree(tmp, ignore_errors=True)
    return tuple(sorted(out.glob("part_*.obj")))


@lru_cache(maxsize=len(SHOE_SIDES))
def shoe(side: str) -> Shoe:
    """The ``side`` shoe: generated, decomposed and written out once, then read from the cache."""
    folder = cache_dir() / "shoes" / f"v{SHOE_GENERATOR_VERSION}"
    visuals = (folder / f"{side}_upper.obj", folder / f"{side}_sole.obj")
    for path, make in zip(visuals, (shoe_mesh, sole_mesh), strict=True):
        if not path.is_file():
            with atomic_path(path) as tmp:
                make(side).export(tmp, file_type="obj")
    parts = _collision_parts(side)
    pieces = [trimesh.load(p, force="mesh") for p in parts]
    volumes = np.array([p.volume for p in pieces])
    com = sum(v * p.center_mass for v, p in zip(volumes, pieces, strict=True)) / volumes.sum()
    vertices = np.concatenate([p.vertices for p in pieces])
    x = float(com[0])
    z = _shoulder(x, side) - PAD_HALF - PAD_CLEARANCE
    u = np.array([(x + _footprint_center(side)[0] + SHOE_LENGTH / 2) / SHOE_LENGTH])
    lateral, medial = (float(w[0]) for w in _half_widths(u))
    middle = (medial - lateral) / 2 * (-1 if side == "left" else 1) - _footprint_center(side)[1]
    return Shoe(
        side=side,
        parts=parts,
        visuals=visuals,
        vertices=vertices.astype(np.float32),
        center_of_mass=np.asarray(com, dtype=np.float32),
        volume=float(volumes.sum()),
        grasp=np.array([x, middle, z]),
        grasp_width=lateral + medial,
    )


def build_shoe(scene: ManiSkillScene, name: str, side: str) -> Actor:
    """The dynamic ``side`` shoe ``name`` in every sub-scene: its coacd pieces, ``SHOE_MASS`` kg in all,
    friction ``SHOE_FRICTION``."""
    s = shoe(side)
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(SHOE_FRICTION, SHOE_FRICTION, 0.0)
    for part in s.parts:
        builder.add_convex_collision_from_file(str(part), material=physics, density=SHOE_MASS / s.volume)
    for path, color in zip(s.visuals, (UPPER_COLOR, SOLE_COLOR), strict=True):
        builder.add_visual_from_file(str(path), material=material(color))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 0.1])
    return builder.build(name=name)
