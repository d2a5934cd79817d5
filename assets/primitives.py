"""Builders for simple rigid objects (cubes, pads) and per-env colouring of their render material."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

CUBE_FRICTION = 1.0
UPRIGHT = [math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4), 0.0]  # turns a SAPIEN cylinder's x axis onto z
PART_SEPARATOR = "#"  # per-env parts of a merged actor are named "<name>#<env index>"
MARK_BAR = (0.002, 0.004)
"""half width and half height of a visual-only bar marking a place on the table: 8 mm tall, so that the point
cloud keeps it (it takes what lies within ``PointCloudConfig.table_clearance``, 5 mm, of the table top for the
table)"""


def build_cube(scene: ManiSkillScene, name: str, half_size: float, mass: float, color=(0.5, 0.5, 0.5)) -> Actor:
    """A dynamic cube with realistic mass and friction >= 1 (physical grasping, no welding).

    Built once per sub-scene, each with its own render material, and merged: a material is shared by every
    entity built from one builder, so per-env colours (``set_color``) need one builder per env."""
    parts = []
    for i in range(scene.num_envs):
        builder = scene.create_actor_builder()
        material = sapien.pysapien.physx.PhysxMaterial(CUBE_FRICTION, CUBE_FRICTION, 0.0)
        builder.add_box_collision(half_size=[half_size] * 3, material=material, density=mass / (2 * half_size) ** 3)
        builder.add_box_visual(half_size=[half_size] * 3, material=sapien.render.RenderMaterial(base_color=[*color, 1]))
        builder.initial_pose = sapien.Pose(p=[0, 0, half_size])
        builder.set_scene_idxs([i])
        parts.append(builder.build(name=f"{name}{PART_SEPARATOR}{i}"))
    return Actor.merge(parts, name=name)


def build_pad(scene: ManiSkillScene, name: str, half_size: tuple[float, float, float], color) -> Actor:
    """A kinematic box fixture (kinematic, not static, so it can be re-posed per episode on the GPU too)."""
    builder = scene.create_actor_builder()
    builder.add_box_collision(half_size=half_size)
    builder.add_box_visual(half_size=half_size, material=sapien.render.RenderMaterial(base_color=[*color, 1]))
    builder.initial_pose = sapien.Pose(p=[0, 0, half_size[2]])
    return builder.build_kinematic(name=name)


def set_color(actor: Actor, env_idx: torch.Tensor, rgb: torch.Tensor) -> None:
    """Sets the base colour of ``actor`` in the envs ``env_idx`` to the rows of ``rgb`` (len(env_idx), 3)."""
    for i, color in zip(env_idx.tolist(), rgb.tolist(), strict=True):
        render = actor._objs[i].find_component_by_type(sapien.render.RenderBodyComponent)
        for shape in render.render_shapes:
            for part in shape.parts if hasattr(shape, "parts") else [shape]:
                part.material.set_base_color([*color, 1.0])


def outline_bars(
    half: tuple[float, float], centre: tuple[float, float] = (0.0, 0.0), sides: str = "xy"
) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(centre, half size) of ``MARK_BAR`` bars standing on the table just outside a rectangle of half sizes
    ``half`` about ``centre``: along its two sides at -y and +y ("y" in ``sides``, corners included) and its two at
    -x and +x ("x")."""
    (hx, hy), (w, h), (cx, cy) = half, MARK_BAR, centre
    bars = []
    if "y" in sides:
        bars += [((cx, cy + sy * (hy + w), h), (hx + 2 * w, w, h)) for sy in (-1, 1)]
    if "x" in sides:
        bars += [((cx + sx * (hx + w), cy, h), (w, hy, h)) for sx in (-1, 1)]
    return bars
