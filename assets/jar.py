"""RLBench's jar and jar lid (``close_jar``), built from primitives.

Jar frame: the origin is on the table under the jar's axis, +z up. The jar is an open-top shell, 9 cm across
and 11 cm tall, of convex boxes: a bottom disc, a 4 mm wall of ``JAR_SEGMENTS`` slats up to the shoulder, a flat
shoulder ring and a short neck (6.8 cm across, 6 cm opening) that the lid (7.4 cm across) rests on, as a screw lid
sits over a jar's neck. RLBench's jar (a compound of five convex meshes, 9.1 x 9.4 x 11.0 cm) is static; this one
is kinematic so that it can be re-posed per episode on the GPU too.

Lid frame: the lid's centre, +z along its axis.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import PART_SEPARATOR, UPRIGHT

JAR_RADIUS = 0.045
JAR_HEIGHT = 0.11
JAR_WALL = 0.004
JAR_SEGMENTS = 20
SHOULDER_Z = 0.096  # top of the body wall, bottom of the shoulder ring
NECK_RADIUS = 0.034  # outer radius of the neck; the opening is NECK_RADIUS - JAR_WALL
LID_RADIUS = 0.037
LID_HALF_HEIGHT = 0.01
LID_MASS = 0.05
LID_FRICTION = 1.0
LID_COLOR = (0.85, 0.85, 0.85)


def _ring(radius: float, z0: float, z1: float, radial: float):
    """(half size, pose) of ``JAR_SEGMENTS`` boxes around the jar axis: ``radial`` thick, outer face at ``radius``,
    from ``z0`` to ``z1``, each wide enough to close the ring at its outer face."""
    half_width = radius * math.tan(math.pi / JAR_SEGMENTS)
    half = (radial / 2, half_width, (z1 - z0) / 2)
    boxes = []
    for k in range(JAR_SEGMENTS):
        a = 2 * math.pi * k / JAR_SEGMENTS
        r = radius - radial / 2
        q = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        boxes.append((half, sapien.Pose(p=[r * math.cos(a), r * math.sin(a), (z0 + z1) / 2], q=q)))
    return boxes


def jar_boxes() -> list[tuple[tuple[float, float, float], sapien.Pose]]:
    """(half size, pose in the jar frame) of the jar's wall, shoulder and neck boxes (the bottom is a disc)."""
    return (
        _ring(JAR_RADIUS, JAR_WALL, SHOULDER_Z, JAR_WALL)
        + _ring(JAR_RADIUS, SHOULDER_Z, SHOULDER_Z + JAR_WALL, JAR_RADIUS - NECK_RADIUS + JAR_WALL)
        + _ring(NECK_RADIUS, SHOULDER_Z + JAR_WALL, JAR_HEIGHT, JAR_WALL)
    )


def build_jar(scene: ManiSkillScene, name: str) -> Actor:
    """A kinematic jar in every sub-scene, each with its own render material (per-env colours with
    ``set_color``), merged into one actor."""
    parts = []
    for i in range(scene.num_envs):
        builder = scene.create_actor_builder()
        material = sapien.render.RenderMaterial(base_color=[0.5, 0.5, 0.5, 1.0])
        bottom = sapien.Pose(p=[0.0, 0.0, JAR_WALL / 2], q=UPRIGHT)
        builder.add_cylinder_collision(bottom, JAR_RADIUS, JAR_WALL / 2)
        builder.add_cylinder_visual(bottom, JAR_RADIUS, JAR_WALL / 2, material=material)
        for half, pose in jar_boxes():
            builder.add_box_collision(pose, half)
            builder.add_box_visual(pose, half, material=material)
        builder.initial_pose = sapien.Pose()
        builder.set_scene_idxs([i])
        parts.append(builder.build_kinematic(name=f"{name}{PART_SEPARATOR}{i}"))
    return Actor.merge(parts, name=name)


def build_lid(scene: ManiSkillScene, name: str = "jar_lid") -> Actor:
    """The dynamic lid: a solid cylinder 7.4 cm across and 2 cm tall, 0.05 kg, friction 1."""
    builder = scene.create_actor_builder()
    material = sapien.physx.PhysxMaterial(LID_FRICTION, LID_FRICTION, 0.0)
    density = LID_MASS / (math.pi * LID_RADIUS**2 * 2 * LID_HALF_HEIGHT)
    axis = sapien.Pose(q=UPRIGHT)
    builder.add_cylinder_collision(axis, LID_RADIUS, LID_HALF_HEIGHT, material=material, density=density)
    builder.add_cylinder_visual(
        axis, LID_RADIUS, LID_HALF_HEIGHT, material=sapien.render.RenderMaterial(base_color=[*LID_COLOR, 1.0])
    )
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, LID_HALF_HEIGHT])
    return builder.build(name=name)


def lid_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points filling the lid (lid frame) no more than ``spacing`` apart: rings on its bottom, middle and
    top faces, for overlap tests of the lid against a volume."""
    rings = [np.zeros((1, 2))]
    for r in np.linspace(0.0, LID_RADIUS, math.ceil(LID_RADIUS / spacing) + 1)[1:]:
        n = math.ceil(2 * math.pi * r / spacing)
        a = np.arange(n) * 2 * math.pi / n
        rings.append(np.stack([r * np.cos(a), r * np.sin(a)], -1))
    disc = np.concatenate(rings)
    layers = [np.hstack([disc, np.full((len(disc), 1), z)]) for z in (-LID_HALF_HEIGHT, 0.0, LID_HALF_HEIGHT)]
    return np.concatenate(layers)
