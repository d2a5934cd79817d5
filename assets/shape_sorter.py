"""RLBench's shape sorter and its five shapes (``place_shape_in_shape_sorter``, PerAct's x2 scale).

Shapes are extruded 2-D outlines. A shape's frame has its origin at the centre of its rotational symmetry
(mid-height, the outline's bounding-box centre for the moon, which has none), +z along the extrusion; a top-down
grasp closes the fingers along the frame's x axis through ``ShapeSpec.grasp``:

- cube: 4.18 cm;
- cylinder: 4.55 cm across, 4.18 cm tall (a SAPIEN cylinder; a 24-gon circumscribing it where an outline is
  needed);
- triangular prism: an equilateral triangle of 4.56 cm sides (a corner on +x), 3.92 cm tall;
- star: five points, 2.875 cm outer and 1.44 cm inner radius (5.2 x 5.5 cm, a point on +x), 3.5 cm tall;
- moon: a crescent cut from a 3 cm radius disc by a 2.91 cm one 1.41 cm to its +x, horns towards +x
  (3.9 x 6.0 cm, 1.5 cm thick in the middle), 3.5 cm tall.

Each is dynamic, ``SHAPE_MASS`` kg, friction ``SHAPE_FRICTION``, in RLBench's colour. The star collides as its
five kites (centre, inner corner, point, inner corner; RLBench's star is five convex pieces too), the moon as
twelve convex pieces cut across it along rays from its outer disc's centre: exact, where coacd's hulls would
fill their concave sides by up to its threshold, a millimetre or more, out of a 2 mm clearance.

Sorter frame: the origin is on the table under the sorter's centre, +z up. The sorter is one kinematic actor: a
floor and four 1 cm walls (outer 17.8 x 17.8 cm, up to ``WALL_TOP``) under a 20 x 20 x 1.2 cm top plate
(``PLATE_BOTTOM`` to ``SORTER_TOP``) with a hole for every shape at ``HOLES``: the shape's outline offset outward
by ``CLEARANCE`` on every side (corners sharper than a right angle cut square), cut out of the plate exactly by
``convex_partition``. Its interior (RLBench's ``success`` sensor) is ``INTERIOR_HALF`` around the centre, from
the table to ``INTERIOR_TOP``. RLBench's sorter stands 4.6 cm sunk into the table; this one stands on it, its
plate as high as RLBench's.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import sapien
import trimesh
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import UPRIGHT
from manilong_ms.cache import atomic_write_text, cache_dir

SHAPE_NAMES = ("cube", "cylinder", "triangular_prism", "star", "moon")
SHAPE_MASS = 0.05
SHAPE_FRICTION = 1.0
CLEARANCE = 0.002  # per side: every hole is 4 mm wider than its shape
MIN_COLLISION_WIDTH = 0.001
CONTACT_OFFSET = 0.001  # of the plate's pieces and the shapes' collision shapes (ManiSkill's default: 0.02)
PLATE_HALF = 0.10
PLATE_THICKNESS = 0.012
SORTER_TOP = 0.1425
PLATE_BOTTOM = SORTER_TOP - PLATE_THICKNESS
WALL_TOP = PLATE_BOTTOM
WALL_HALF_OUTER = 0.089
WALL_THICKNESS = 0.01
FLOOR_THICKNESS = 0.005
INTERIOR_HALF = 0.08  # RLBench's 16 x 16 x 10 cm sensor
INTERIOR_TOP = 0.10
SORTER_COLOR = (0.894, 0.788, 0.666)
# shape -> (x, y, yaw) of its hole in the sorter frame: RLBench's drop points (PerAct scale), but the moon's 1 cm
# nearer the centre so that its hole opens 4 mm inside the walls; the yaws fit the holes apart from each other
# (RLBench's moon drop point is turned by 130 degrees; the others' holes' yaws are unknown)
HOLES = {
    "cube": (-0.05, 0.05, 0.0),
    "cylinder": (-0.05, -0.05, 0.0),
    "triangular_prism": (0.05, 0.055, -math.pi / 2),
    "star": (0.0, 0.0, math.pi / 2),
    "moon": (0.049, -0.05, math.radians(130)),
}


@dataclass(frozen=True)
class ShapeSpec:
    """A shape: its outline (n, 2), counter-clockwise, in its frame, and the convex polygons that tile it; height;
    order of its rotational symmetry about its frame's z axis (0: any angle); the top-down grasp centre (x, y)
    in its frame; colour."""

    name: str
    outline: np.ndarray
    pieces: tuple[np.ndarray, ...]
    height: float
    symmetry: int
    grasp: tuple[float, float]
    color: tuple[float, float, float]

    @property
    def radius(self) -> float:
        """The largest distance of the outline from the frame's origin."""
        return float(np.linalg.norm(self.outline, axis=1).max())


def _regular(n: int, radius: float, phase: float = 0.0) -> np.ndarray:
    a = phase + 2 * math.pi * np.arange(n) / n
    return radius * np.stack([np.cos(a), np.sin(a)], -1)


def _star(outer: float, inner: float) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """A five-pointed star, a point on +x, and its five kites (centre, inner corner, point, inner corner)."""
    a = math.pi * np.arange(10) / 5
    r = np.where(np.arange(10) % 2 == 0, outer, inner)
    o = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    return o, tuple(np.array([[0.0, 0.0], o[2 * k - 1], o[2 * k], o[2 * k + 1]]) for k in range(5))


def _moon(outer: float, thickness: float, depth: float, n: int = 12) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """A crescent ``depth`` deep along x and ``2 outer`` tall, ``thickness`` thick on the x axis, horns towards
    +x: the disc of radius ``outer`` less a disc centred on +x through its horn tips. Every ray from the outer
    disc's centre crosses it once, so it is cut along ``n + 1`` such rays into ``n`` convex pieces across it
    (strips along it are long thin wedges, on which PhysX's PCM contacts misbehave)."""
    x_horn = depth - outer
    left = -outer + thickness  # the inner disc's leftmost point
    d = (outer**2 - left**2) / (2 * (x_horn - left))  # its centre, on the x axis
    inner = d - left
    horn = math.acos(x_horn / outer)
    u = np.stack([np.cos(a := np.linspace(horn, 2 * math.pi - horn, n + 1)), np.sin(a)], -1)
    t = u[:, 0] * d + np.sqrt((u[:, 0] * d) ** 2 - d**2 + inner**2)  # where each ray leaves the inner disc
    shift = np.array([(x_horn - outer) / 2, 0.0])  # centres the bounding box
    out, into = outer * u - shift, t[:, None] * u - shift
    loop = np.vstack([out, into[-2:0:-1]])
    pieces = tuple(_dedup([into[k], out[k], out[k + 1], into[k + 1]]) for k in range(n))
    return loop, tuple(np.asarray(p) for p in pieces)


MOON_GRASP = (-0.0113, 0.0)
"""across the moon's back: midway between its back (x -19.5 mm) and where the Franka finger's 17.5 mm wide pad,
in its bite, meets the inner arc (x -3.1 mm), so that closing fingers do not push the moon along the table"""


@cache
def shape_specs() -> dict[str, ShapeSpec]:
    """The five shapes by name, in RLBench's order."""
    cube = _regular(4, 0.0209 * math.sqrt(2), math.pi / 4)
    cylinder = _regular(24, 0.02275 / math.cos(math.pi / 24))
    side = 0.0456
    prism = _regular(3, side / math.sqrt(3))
    star_r = 0.02875
    star, kites = _star(star_r, 0.5 * star_r)
    moon, bands = _moon(0.03, 0.015, 0.039)
    specs = [
        ShapeSpec("cube", cube, (cube,), 0.0418, 4, (0.0, 0.0), (0.0, 0.85, 1.0)),
        ShapeSpec("cylinder", cylinder, (cylinder,), 0.0418, 0, (0.0, 0.0), (1.0, 0.41, 1.0)),
        ShapeSpec("triangular_prism", prism, (prism,), 0.0392, 3, (side / math.sqrt(3) / 4, 0.0), (1.0, 0.7, 0.7)),
        ShapeSpec("star", star, kites, 0.035, 5, (star_r * (1 - math.cos(math.pi / 5)) / 2, 0.0), (1.0, 0.988, 0.0)),
        ShapeSpec("moon", moon, bands, 0.035, 1, MOON_GRASP, (0.621, 0.988, 0.605)),
    ]
    return {spec.name: spec for spec in specs}


# --------------------------------------------------------------------------------------------- geometry
def offset_polygon(points: np.ndarray, distance: float) -> np.ndarray:
    """The counter-clockwise polygon ``points`` with every edge moved ``distance`` outward: mitred corners, except
    that corners sharper than a right angle (the star's points, the moon's horns) are cut square ``distance``
    beyond the corner, so that no point of the offset is further than needed from the polygon."""
    edges = np.roll(points, -1, 0) - points
    normals = np.stack([edges[:, 1], -edges[:, 0]], -1) / np.linalg.norm(edges, axis=1, keepdims=True)
    out = []
    for p, before, after in zip(points, np.roll(normals, 1, 0), normals, strict=True):
        cos_turn = float(before @ after)
        if cos_turn >= -1e-9 or before[0] * after[1] - before[1] * after[0] < 0:  # at most a right angle, or reflex
            out.append(p + distance * (before + after) / (1 + cos_turn))
            continue
        bisector = (before + after) / np.linalg.norm(before + after)
        side = np.array([-bisector[1], bisector[0]]) * distance * math.tan(math.acos(cos_turn) / 4)
        out += [p + distance * bisector - side, p + distance * bisector + side]
    return np.asarray(out)


def _convex(poly: list[np.ndarray], tol: float = 1e-12) -> bool:
    p = np.asarray(poly)
    a, b = np.roll(p, -1, 0) - p, np.roll(p, -2, 0) - np.roll(p, -1, 0)
    return bool((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] >= -tol).all())


def _dedup(points: list[np.ndarray], tol: float = 1e-12) -> list[np.ndarray]:
    out = [p for i, p in enumerate(points) if np.abs(p - points[i - 1]).max() > tol]
    return out or points[:1]


def convex_partition(loops: list[np.ndarray]) -> list[np.ndarray]:
    """Convex polygons (counter-clockwise) that exactly tile the region bounded by ``loops`` (even-odd rule:
    an outline, or an outline and the holes in it). The region is cut into horizontal strips at every vertex,
    where each stretch inside it is a trapezoid between two edges; a strip's trapezoid is merged into the one
    below it where they share their whole side and the union stays convex."""
    ys = np.sort(np.concatenate([loop[:, 1] for loop in loops]))
    ys = ys[np.r_[True, np.diff(ys) > 1e-9]]
    # vertices meant to be level (a regular polygon's) differ by rounding: snap them to the same strip boundary
    loops = [np.stack([loop[:, 0], ys[np.abs(loop[:, 1, None] - ys).argmin(1)]], -1) for loop in loops]
    edges = [(a, b) for loop in loops for a, b in zip(loop, np.roll(loop, -1, 0), strict=True) if a[1] != b[1]]

    def x_at(edge, y: float) -> float:
        (ax, ay), (bx, by) = edge
        return ax + (bx - ax) * (y - ay) / (by - ay)

    pieces, growing = [], []  # growing: (left chain, right chain), each bottom to top
    for y0, y1 in zip(ys[:-1], ys[1:], strict=True):
        mid = (y0 + y1) / 2
        crossing = sorted(
            (x_at(e, mid), i) for i, e in enumerate(edges) if min(e[0][1], e[1][1]) < mid < max(e[0][1], e[1][1])
        )
        nxt = []
        for (_, li), (_, ri) in zip(crossing[::2], crossing[1::2], strict=True):
            bottom = np.array([x_at(edges[li], y0), y0]), np.array([x_at(edges[ri], y0), y0])
            top = np.array([x_at(edges[li], y1), y1]), np.array([x_at(edges[ri], y1), y1])
            for k, (left, right) in enumerate(growing):
                shared = np.allclose(left[-1], bottom[0], atol=1e-12) and np.allclose(right[-1], bottom[1], atol=1e-12)
                if shared and _convex(_polygon(left + [top[0]], right + [top[1]])):
                    growing.pop(k)
                    nxt.append((left + [top[0]], right + [top[1]]))
                    break
            else:
                nxt.append(([bottom[0], top[0]], [bottom[1], top[1]]))
        pieces += [_polygon(*chains) for chains in growing]
        growing = nxt
    pieces += [_polygon(*chains) for chains in growing]
    return [np.asarray(p) for p in pieces]


def _polygon(left: list[np.ndarray], right: list[np.ndarray]) -> list[np.ndarray]:
    """The counter-clockwise polygon between a left and a right chain (both bottom to top)."""
    return _dedup(right + left[::-1])


def extrude(polygon: np.ndarray, z0: float, z1: float) -> trimesh.Trimesh:
    """The convex prism over a convex 2-D polygon, from ``z0`` to ``z1``."""
    n = len(polygon)
    points = np.vstack([np.hstack([polygon, np.full((n, 1), z0)]), np.hstack([polygon, np.full((n, 1), z1)])])
    return trimesh.convex.convex_hull(points)


def shape_pieces(spec: ShapeSpec) -> list[trimesh.Trimesh]:
    """The shape's convex pieces in its frame."""
    return [extrude(p, -spec.height / 2, spec.height / 2) for p in spec.pieces]


def hole_outline(name: str) -> np.ndarray:
    """The outline of a shape's hole in the sorter frame."""
    x, y, yaw = HOLES[name]
    c, s = math.cos(yaw), math.sin(yaw)
    return offset_polygon(shape_specs()[name].outline, CLEARANCE) @ np.array([[c, s], [-s, c]]) + [x, y]


def polygon_width(polygon: np.ndarray) -> float:
    """The smallest width of a convex polygon (its extent across the direction in which it is thinnest)."""
    edges = np.roll(polygon, -1, 0) - polygon
    normals = np.stack([-edges[:, 1], edges[:, 0]], -1) / np.linalg.norm(edges, axis=1, keepdims=True)
    extent = polygon @ normals.T
    return float((extent.max(0) - extent.min(0)).min())


def plate_pieces(collision: bool = False) -> list[trimesh.Trimesh]:
    """The top plate's convex pieces in the sorter frame. Where vertices of different holes lie at nearly the
    same height, some pieces are slivers, and PhysX cooks a hull thinner than 0.7 mm into one 0.7 mm thick that
    reaches into a hole; ``collision`` leaves out the pieces narrower than ``MIN_COLLISION_WIDTH`` (cracks far
    too narrow for any shape to catch on)."""
    square = PLATE_HALF * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    parts = convex_partition([square] + [hole_outline(name) for name in SHAPE_NAMES])
    if collision:
        parts = [p for p in parts if polygon_width(p) >= MIN_COLLISION_WIDTH]
    return [extrude(p, PLATE_BOTTOM, SORTER_TOP) for p in parts]


def sorter_boxes() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(half size, centre in the sorter frame) of the floor and the four walls."""
    h, t = WALL_HALF_OUTER, WALL_THICKNESS
    inner = h - t
    mid = h - t / 2
    return [
        ((inner, inner, FLOOR_THICKNESS / 2), (0.0, 0.0, FLOOR_THICKNESS / 2)),
        ((t / 2, h, WALL_TOP / 2), (mid, 0.0, WALL_TOP / 2)),
        ((t / 2, h, WALL_TOP / 2), (-mid, 0.0, WALL_TOP / 2)),
        ((inner, t / 2, WALL_TOP / 2), (0.0, mid, WALL_TOP / 2)),
        ((inner, t / 2, WALL_TOP / 2), (0.0, -mid, WALL_TOP / 2)),
    ]


def _mesh_file(name: str, pieces: list[trimesh.Trimesh]) -> str:
    """A .obj with one object per convex piece (SAPIEN loads each as one convex collision shape), written once
    per geometry: the file's name holds a hash of the pieces' vertices."""
    digest = hashlib.sha256(b"".join(piece.vertices.tobytes() for piece in pieces)).hexdigest()[:16]
    path = cache_dir() / "shape_sorter" / f"{name}-{digest}.obj"
    if not path.is_file():
        scene = trimesh.Scene()
        for i, piece in enumerate(pieces):
            scene.add_geometry(piece, geom_name=f"piece_{i:03d}")
        atomic_write_text(path, scene.export(file_type="obj"))
    return str(path)


def shape_sample_points(name: str, num_points: int = 256) -> np.ndarray:
    """(num_points, 3) points on the shape's surface (shape frame), for overlap tests against a volume."""
    spec = shape_specs()[name]
    mesh = trimesh.util.concatenate(shape_pieces(spec))
    points, _ = trimesh.sample.sample_surface(mesh, num_points, seed=0)
    return np.asarray(points, dtype=np.float32)


# ---------------------------------------------------------------------------------------------- builders
def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def build_sorter(scene: ManiSkillScene, name: str = "shape_sorter") -> Actor:
    """The kinematic sorter (re-posable per env on CPU and GPU), in every sub-scene."""
    builder = scene.create_actor_builder()
    for half, center in sorter_boxes():
        builder.add_box_collision(sapien.Pose(p=center), half)
        builder.add_box_visual(sapien.Pose(p=center), half, material=_material(SORTER_COLOR))
    builder.add_multiple_convex_collisions_from_file(_mesh_file("plate", plate_pieces(collision=True)))
    builder.add_visual_from_file(_mesh_file("plate_visual", plate_pieces()), material=_material(SORTER_COLOR))
    builder.initial_pose = sapien.Pose()
    sorter = builder.build_kinematic(name=name)
    _set_contact_offset(sorter, sapien.physx.PhysxCollisionShapeConvexMesh)
    return sorter


def build_shape(scene: ManiSkillScene, name: str) -> Actor:
    """One of the five shapes, dynamic, in every sub-scene, standing on the table at the origin."""
    spec = shape_specs()[name]
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(SHAPE_FRICTION, SHAPE_FRICTION, 0.0)
    look = _material(spec.color)
    half = spec.height / 2
    if name == "cube":
        size = [0.0209, 0.0209, half]
        builder.add_box_collision(half_size=size, material=physics, density=SHAPE_MASS / (8 * math.prod(size)))
        builder.add_box_visual(half_size=size, material=look)
    elif name == "cylinder":
        radius, axis = 0.02275, sapien.Pose(q=UPRIGHT)
        density = SHAPE_MASS / (math.pi * radius**2 * spec.height)
        builder.add_cylinder_collision(axis, radius, half, material=physics, density=density)
        builder.add_cylinder_visual(axis, radius, half, material=look)
    else:
        pieces = shape_pieces(spec)
        path = _mesh_file(name, pieces)
        density = SHAPE_MASS / sum(piece.volume for piece in pieces)
        builder.add_multiple_convex_collisions_from_file(path, material=physics, density=density)
        builder.add_visual_from_file(path, material=look)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, half])
    shape = builder.build(name=name)
    _set_contact_offset(shape, sapien.physx.PhysxCollisionShape)
    return shape


def _set_contact_offset(actor: Actor, kind: type) -> None:
    """Sets ``CONTACT_OFFSET`` on the actor's collision shapes of type ``kind``. With ManiSkill's 2 cm, PhysX's
    PCM contacts between a shape lowered into its hole and the plate's pieces beside it were seen to read as
    centimetres of penetration and throw the shape out; generated only within 2 mm of each other (the holes'
    clearance), they are not."""
    for obj in actor._objs:
        body = obj.find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
        for shape in body.collision_shapes:
            if isinstance(shape, kind):
                shape.set_contact_offset(CONTACT_OFFSET)
