"""RLBench's grill and the two meats of ``meat_off_grill``, built from primitives and one generated convex mesh.

RLBench's model of this task is missing; the grill follows the body of ``open_grill`` (about 0.30 x 0.55 x
0.30 m) and the meats the estimates of the task spec (see ``tasks/short_horizon/meat_off_grill.py``).

Grill frame: the origin is on the table under the body's centre, +x across the grill (its depth), +y along its
long side, +z up. The grill is one kinematic actor: an open-topped box (bottom plate and four walls) with a grate
of round bars along +y on top, whose tops are at ``GrillParams.height``; the grate collides as a plate between
the walls whose top is level with the bars' tops.

Meat frames: the origin is at the centre of the part a top-down grasp holds, +x along the meat's long axis, +z
up; a meat lying flat rests with its origin ``rest_height`` above its support.

- Chicken (a drumstick, about 10 x 4.2 x 4.2 cm): a capsule of meat along x, a thin capsule of bone from its +x
  end down to a knuckle sphere; the meat capsule and the knuckle touch the support.
- Steak (about 10 x 6.5 x 1.5 cm): a flat superellipse slab with rounded edges, one convex mesh (generated
  once and cached on disk, keyed by its parameters).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

import numpy as np
import sapien
import trimesh
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.cache import atomic_write_text, cache_dir

BODY_COLOR = (0.12, 0.12, 0.13)
GRATE_COLOR = (0.45, 0.45, 0.47)
CHICKEN_COLOR = (0.82, 0.55, 0.24)
BONE_COLOR = (0.93, 0.9, 0.82)
STEAK_COLOR = (0.55, 0.16, 0.12)
MEAT_MASS = 0.1
MEAT_FRICTION = 1.0


@dataclass(frozen=True)
class GrillParams:
    """Dimensions of the grill in metres: outer depth (x), length (y), height to the top of the grate."""

    depth: float = 0.30
    length: float = 0.55
    height: float = 0.30
    wall: float = 0.01
    bar_radius: float = 0.004
    bar_pitch: float = 0.025

    def bar_xs(self) -> np.ndarray:
        """x of the grate bars' axes, evenly spread between the long walls."""
        inner = self.depth / 2 - self.wall - self.bar_radius
        n = int(2 * inner / self.bar_pitch)
        return (np.arange(n + 1) - n / 2) * (2 * inner / n)


def grill_body_boxes(params: GrillParams) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(half size, centre) of the body's bottom plate and four walls in the grill frame; the walls end at the
    bars' axes, so the bars sit half sunk in them."""
    d, ln, w = params.depth / 2, params.length / 2, params.wall / 2
    top = params.height - params.bar_radius
    return [
        ((d, ln, w), (0.0, 0.0, w)),  # bottom
        ((w, ln, top / 2), (-d + w, 0.0, top / 2)),  # long walls
        ((w, ln, top / 2), (d - w, 0.0, top / 2)),
        ((d - 2 * w, w, top / 2), (0.0, -ln + w, top / 2)),  # short walls, between the long ones
        ((d - 2 * w, w, top / 2), (0.0, ln - w, top / 2)),
    ]


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def build_grill(scene: ManiSkillScene, name: str = "grill", params: GrillParams = GrillParams()) -> Actor:
    """The grill as a kinematic actor (re-posable per env on CPU and GPU), in every sub-scene."""
    builder = scene.create_actor_builder()
    for half, center in grill_body_boxes(params):
        builder.add_box_collision(sapien.Pose(p=center), half)
        builder.add_box_visual(sapien.Pose(p=center), half, material=_material(BODY_COLOR))
    # The grate collides as one plate level with the bars' tops: meats then lie flat where they are put, as on
    # RLBench's grill, instead of rolling until a knuckle or an edge drops between two bars.
    plate_half = (params.depth / 2 - params.wall, params.length / 2 - params.wall, params.bar_radius)
    builder.add_box_collision(sapien.Pose(p=[0.0, 0.0, params.height - params.bar_radius]), plate_half)
    along_y = sapien.Pose(q=[math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])  # cylinders lie along x
    for x in params.bar_xs():
        pose = sapien.Pose(p=[x, 0.0, params.height - params.bar_radius]) * along_y
        builder.add_cylinder_visual(pose, params.bar_radius, plate_half[1], material=_material(GRATE_COLOR))
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


# ------------------------------------------------------------------------------------------------- meats
@dataclass(frozen=True)
class Capsule:
    """A capsule along the local x axis of ``pose`` (SAPIEN's convention)."""

    radius: float
    half_length: float
    pose: sapien.Pose

    def mesh(self) -> trimesh.Trimesh:
        z_to_x = sapien.Pose(q=[math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])
        mesh = trimesh.creation.capsule(height=2 * self.half_length, radius=self.radius, count=[16, 16])
        return mesh.apply_transform((self.pose * z_to_x).to_transformation_matrix())

    @property
    def volume(self) -> float:
        return math.pi * self.radius**2 * 2 * self.half_length + 4 / 3 * math.pi * self.radius**3


@dataclass(frozen=True)
class Sphere:
    radius: float
    center: tuple[float, float, float]

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.creation.icosphere(subdivisions=2, radius=self.radius).apply_translation(self.center)

    @property
    def volume(self) -> float:
        return 4 / 3 * math.pi * self.radius**3


CHICKEN_RADIUS = 0.021
CHICKEN_HALF_LENGTH = 0.012
KNUCKLE_RADIUS = 0.011
KNUCKLE_CENTER = (0.056, 0.0, KNUCKLE_RADIUS - CHICKEN_RADIUS)
BONE_RADIUS = 0.007
BONE_START = (0.025, 0.0, -0.008)


def _chicken_parts() -> tuple[list[Capsule], list[Sphere]]:
    """(meat and bone capsules, knuckle sphere) of the drumstick in its frame."""
    bone = np.subtract(KNUCKLE_CENTER, BONE_START)
    pitch = -math.atan2(bone[2], bone[0])  # turns +x onto the bone, about +y
    bone_pose = sapien.Pose(p=np.add(BONE_START, bone / 2), q=[math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0])
    capsules = [
        Capsule(CHICKEN_RADIUS, CHICKEN_HALF_LENGTH, sapien.Pose()),
        Capsule(BONE_RADIUS, float(np.linalg.norm(bone)) / 2, bone_pose),
    ]
    return capsules, [Sphere(KNUCKLE_RADIUS, KNUCKLE_CENTER)]


@dataclass(frozen=True)
class SteakParams:
    """Half extents of the steak's outline (x, y), its thickness, the superellipse exponent of the outline and
    the radius of its rounded edges, in metres."""

    half_length: float = 0.05
    half_width: float = 0.0325
    thickness: float = 0.015
    exponent: float = 3.0
    edge_radius: float = 0.004


def steak_mesh(params: SteakParams = SteakParams()) -> trimesh.Trimesh:
    """The steak as a convex mesh centred at its frame's origin."""
    angles = np.linspace(0.0, 2 * math.pi, 48, endpoint=False)
    c, s = np.cos(angles), np.sin(angles)
    e = 2.0 / params.exponent
    unit = np.stack([np.sign(c) * np.abs(c) ** e, np.sign(s) * np.abs(s) ** e], -1)
    r, flat = params.edge_radius, params.thickness / 2 - params.edge_radius
    points = []
    for side in (-1.0, 1.0):  # the rounded edge's profile: a quarter circle above the top, one below the bottom
        for phi in np.linspace(0.0, math.pi / 2, 4):
            inset = r * (1 - math.cos(phi))
            ring = unit * [params.half_length - inset, params.half_width - inset]
            points.append(np.hstack([ring, np.full((len(ring), 1), side * (flat + r * math.sin(phi)))]))
    return trimesh.convex.convex_hull(np.vstack(points))


def steak_mesh_file(params: SteakParams = SteakParams()) -> str:
    """Path of the steak's mesh (.obj), generated once per parameter set."""
    key = hashlib.sha256(json.dumps(asdict(params), sort_keys=True).encode()).hexdigest()[:16]
    path = cache_dir() / "meshes" / f"steak-{key}.obj"
    if not path.is_file():
        atomic_write_text(path, trimesh.exchange.obj.export_obj(steak_mesh(params)))
    return str(path)


@dataclass(frozen=True)
class MeatShape:
    """What a task needs to know about a meat: its half extents (a box around it in its frame), the height of
    its origin above a flat support it lies on, and points on its collision surfaces in its frame."""

    half_size: tuple[float, float, float]
    center: tuple[float, float, float]
    rest_height: float
    surface_points: np.ndarray


def _meat_shape(mesh: trimesh.Trimesh, rest_height: float, num_points: int) -> MeatShape:
    lo, hi = mesh.bounds
    points, _ = trimesh.sample.sample_surface(mesh, num_points, seed=0)
    return MeatShape(tuple((hi - lo) / 2), tuple((hi + lo) / 2), rest_height, np.asarray(points, dtype=np.float32))


def chicken_shape(num_points: int = 256) -> MeatShape:
    capsules, spheres = _chicken_parts()
    mesh = trimesh.util.concatenate([part.mesh() for part in capsules + spheres])
    return _meat_shape(mesh, CHICKEN_RADIUS, num_points)


def steak_shape(params: SteakParams = SteakParams(), num_points: int = 256) -> MeatShape:
    return _meat_shape(steak_mesh(params), params.thickness / 2, num_points)


def _meat_builder(scene: ManiSkillScene, rest_height: float):
    builder = scene.create_actor_builder()
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, rest_height])
    return builder, sapien.physx.PhysxMaterial(MEAT_FRICTION, MEAT_FRICTION, 0.0)


def build_chicken(scene: ManiSkillScene, name: str = "chicken") -> Actor:
    """The drumstick, dynamic, ``MEAT_MASS`` kg, friction ``MEAT_FRICTION``, in every sub-scene."""
    capsules, spheres = _chicken_parts()
    density = MEAT_MASS / sum(part.volume for part in capsules + spheres)  # PhysX adds up overlapping shapes
    builder, material = _meat_builder(scene, CHICKEN_RADIUS)
    for part, color in zip(capsules, (CHICKEN_COLOR, BONE_COLOR), strict=True):
        builder.add_capsule_collision(part.pose, part.radius, part.half_length, material=material, density=density)
        builder.add_capsule_visual(part.pose, part.radius, part.half_length, material=_material(color))
    for part in spheres:
        pose = sapien.Pose(p=part.center)
        builder.add_sphere_collision(pose, part.radius, material=material, density=density)
        builder.add_sphere_visual(pose, part.radius, material=_material(BONE_COLOR))
    return builder.build(name=name)


def build_steak(scene: ManiSkillScene, name: str = "steak", params: SteakParams = SteakParams()) -> Actor:
    """The steak, dynamic, ``MEAT_MASS`` kg, friction ``MEAT_FRICTION``, in every sub-scene."""
    path = steak_mesh_file(params)
    builder, material = _meat_builder(scene, params.thickness / 2)
    density = MEAT_MASS / steak_mesh(params).volume
    builder.add_convex_collision_from_file(path, material=material, density=density)
    builder.add_visual_from_file(path, material=_material(STEAK_COLOR))
    return builder.build(name=name)
