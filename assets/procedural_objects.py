"""Procedural objects for EmptyContainer: a library of ``LIBRARY_SIZE`` small rigid shapes of varied form, each
generated reproducibly from its index, convex-decomposed with coacd and cached (``assets/convex.py``).

RLBench draws three of the 1000 Google "procedural objects" meshes (typically 3.3 x 6.9 x 3.4 cm, 0.1 kg) per
episode; those meshes do not ship here, so the library generates its own, three kinds in turn:

- ``hull``: the convex hull of 8-20 random points in a random ellipsoid (a pebble, a faceted stone);
- ``superquadric``: a superellipsoid with random axes and shape exponents in [0.25, 1.0] (from a rounded box to
  an ellipsoid);
- ``star_prism``: a random star-shaped polygon of 4-7 points extruded (concave: coacd splits it).

Object frame (the same for every shape, so that a grasp or placement relative to one object carries over to
another, as one-shot imitation across episodes needs): +z up, the object resting in its most probable stable pose
(trimesh's stable poses of its convex hull) with its lowest point on z = -height; the origin at the height of its
top, over the centre of its horizontal bounding box; +x across its narrowest horizontal width (a top-down grasp
closes the fingers along x). Every object is 2.5-5 cm tall, at most 6 cm across its narrowest horizontal width
(the open hand spans 8 cm) and at most 10 cm across its footprint's diagonal.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import sapien
import trimesh
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.convex import convex_parts
from manilong_ms.assets.primitives import PART_SEPARATOR
from manilong_ms.cache import atomic_write_text, cache_dir

LIBRARY_SIZE = 1000
KINDS = ("hull", "superquadric", "star_prism")
OBJECT_MASS = 0.1  # RLBench's
OBJECT_FRICTION = 1.0
HEIGHT_RANGE = (0.025, 0.05)
MAX_NARROW_WIDTH = 0.06
MAX_FOOTPRINT_DIAGONAL = 0.10
GENERATOR_VERSION = 2  # bump when the generators or the size limits change: it keys the cache
_SALT = 0x0B1EC7  # keeps the library's draws apart from other seeded generators


@dataclass(frozen=True)
class ProceduralObject:
    """One library object: its index, kind, convex pieces (object frame), colour and the geometry the task and its
    solver read: the vertices of its pieces, its centre of mass and its horizontal extents."""

    index: int
    kind: str
    parts: tuple[Path, ...]
    color: tuple[float, float, float]
    vertices: np.ndarray
    center_of_mass: np.ndarray
    volume: float

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3): the object's axis-aligned bounds in its frame."""
        return np.stack([self.vertices.min(0), self.vertices.max(0)])

    @property
    def height(self) -> float:
        return float(-self.vertices[:, 2].min())

    @property
    def footprint_radius(self) -> float:
        """The radius of the smallest circle about the origin that holds the footprint."""
        return float(np.linalg.norm(self.vertices[:, :2], axis=1).max())


def _rng(index: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng([_SALT, index, attempt])


def _hull(rng: np.random.Generator) -> trimesh.Trimesh:
    axes = rng.uniform([0.02, 0.015, 0.012], [0.045, 0.03, 0.025])
    direction = rng.normal(size=(int(rng.integers(8, 21)), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    points = direction * rng.uniform(0.7, 1.0, size=(len(direction), 1)) * axes
    return trimesh.convex.convex_hull(points)


def _superquadric(rng: np.random.Generator) -> trimesh.Trimesh:
    a = rng.uniform([0.02, 0.015, 0.01], [0.045, 0.03, 0.025])
    e1, e2 = rng.uniform(0.25, 1.0, size=2)

    def f(w: np.ndarray, e: float) -> np.ndarray:  # signed power of the superellipsoid's parametrisation
        return np.sign(w) * np.abs(w) ** e

    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[24, 24])
    v = mesh.vertices
    eta = np.arcsin(np.clip(v[:, 2], -1, 1))
    omega = np.arctan2(v[:, 1], v[:, 0])
    ce, se, cw, sw = np.cos(eta), np.sin(eta), np.cos(omega), np.sin(omega)
    mesh.vertices = np.stack([a[0] * f(ce, e1) * f(cw, e2), a[1] * f(ce, e1) * f(sw, e2), a[2] * f(se, e1)], -1)
    mesh.merge_vertices()
    return mesh


def _star_prism(rng: np.random.Generator) -> trimesh.Trimesh:
    n = int(rng.integers(4, 8))
    outer = rng.uniform(0.025, 0.045, size=n)
    inner = outer * rng.uniform(0.4, 0.75, size=n)
    stretch = rng.uniform(0.6, 1.0)  # squashed along y: the hand needs a narrow side
    angles = (np.arange(2 * n) + rng.uniform(0, 1)) * math.pi / n
    radii = np.stack([outer, inner], 1).reshape(-1)
    polygon = np.stack([radii * np.cos(angles), stretch * radii * np.sin(angles)], 1)
    height = rng.uniform(*HEIGHT_RANGE)
    # a star polygon is fan-triangulated from its centre (vertex 0)
    verts2d = np.concatenate([[[0.0, 0.0]], polygon])
    m = len(polygon)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % m] for i in range(m)])
    return trimesh.creation.extrude_triangulation(verts2d, faces, height)


_MAKERS = dict(hull=_hull, superquadric=_superquadric, star_prism=_star_prism)


def narrowest_width(points_xy: np.ndarray, steps: int = 90) -> tuple[float, float]:
    """(width, angle): the narrowest width of a 2-D point set over directions in [0, pi), and that direction."""
    angles = np.arange(steps) * math.pi / steps
    u = np.stack([np.cos(angles), np.sin(angles)], 1)
    proj = points_xy @ u.T
    widths = proj.max(0) - proj.min(0)
    k = int(widths.argmin())
    return float(widths[k]), float(angles[k])


def _rested(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` in the object frame: in its most probable stable pose (deterministic: no perturbation of the centre
    of mass), turned about z to put its narrowest horizontal width along x, the origin at its top over the centre
    of its horizontal bounding box."""
    transforms, _ = trimesh.poses.compute_stable_poses(mesh, sigma=0.0, n_samples=1)
    mesh = mesh.copy()
    mesh.apply_transform(transforms[0])
    _, angle = narrowest_width(mesh.vertices[:, :2])
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-angle, [0.0, 0.0, 1.0]))
    lo, hi = mesh.bounds
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -hi[2]])
    return mesh


def _acceptable(mesh: trimesh.Trimesh) -> bool:
    v = mesh.vertices
    width = v[:, 0].max() - v[:, 0].min()
    diagonal = 2 * np.linalg.norm(v[:, :2], axis=1).max()
    return (
        HEIGHT_RANGE[0] <= -v[:, 2].min() <= HEIGHT_RANGE[1]
        and width <= MAX_NARROW_WIDTH
        and diagonal <= MAX_FOOTPRINT_DIAGONAL
    )


def object_mesh(index: int) -> tuple[str, trimesh.Trimesh, tuple[float, float, float]]:
    """(kind, mesh resting in the object frame, colour) of library object ``index``: the first draw of its
    generator that passes the size limits."""
    if not 0 <= index < LIBRARY_SIZE:
        raise ValueError(f"procedural object index {index} out of range 0..{LIBRARY_SIZE - 1}")
    kind = KINDS[index % len(KINDS)]
    for attempt in range(100):
        rng = _rng(index, attempt)
        mesh = _rested(_MAKERS[kind](rng))
        if mesh.is_watertight and _acceptable(mesh):
            color = tuple(float(c) for c in rng.uniform(0.15, 0.95, size=3))
            return kind, mesh, color
    raise RuntimeError(f"procedural object {index}: no draw of {kind} within the size limits")


@lru_cache(maxsize=LIBRARY_SIZE)
def procedural_object(index: int) -> ProceduralObject:
    """Library object ``index``: generated, decomposed and described once, then read from the cache."""
    meta_path = cache_dir() / "procedural_objects" / f"v{GENERATOR_VERSION}" / f"{index:04d}.json"
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        make = lambda: object_mesh(index)[1]  # noqa: E731 (only when the pieces' cache was cleared alone)
    else:
        kind, mesh, color = object_mesh(index)
        meta = dict(kind=kind, color=color, center_of_mass=np.asarray(mesh.center_mass).tolist())
        make = lambda: mesh  # noqa: E731
    key = dict(index=index, generator=GENERATOR_VERSION)
    parts = tuple(convex_parts(f"procedural_{index:04d}", key, make))
    if not meta_path.is_file():
        atomic_write_text(meta_path, json.dumps(meta))
    pieces = [trimesh.load(p, force="mesh") for p in parts]
    return ProceduralObject(
        index=index,
        kind=meta["kind"],
        parts=parts,
        color=tuple(meta["color"]),
        vertices=np.concatenate([p.vertices for p in pieces]).astype(np.float32),
        center_of_mass=np.asarray(meta["center_of_mass"], dtype=np.float32),
        volume=float(sum(p.volume for p in pieces)),
    )


def build_procedural_objects(scene: ManiSkillScene, name: str, indices: list[int]) -> Actor:
    """One dynamic actor ``name`` that is library object ``indices[i]`` in sub-scene i (each its own shape and
    colour), mass ``OBJECT_MASS``, merged."""
    parts = []
    for i, index in enumerate(indices):
        obj = procedural_object(index)
        builder = scene.create_actor_builder()
        physics = sapien.physx.PhysxMaterial(OBJECT_FRICTION, OBJECT_FRICTION, 0.0)
        look = sapien.render.RenderMaterial(base_color=[*obj.color, 1.0])
        for part in obj.parts:
            builder.add_convex_collision_from_file(str(part), material=physics, density=OBJECT_MASS / obj.volume)
            builder.add_visual_from_file(str(part), material=look)
        builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 0.1])
        builder.set_scene_idxs([i])
        parts.append(builder.build(name=f"{name}{PART_SEPARATOR}{i}"))
    return Actor.merge(parts, name=name)
