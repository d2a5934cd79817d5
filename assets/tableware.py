"""RLBench's ``set_the_table`` items (model missing there), built from boxes and cylinders: a plate with a rim
ring of boxes, a fork, a knife and a spoon of thin boxes, a glass (a solid cylinder), the holder board the glass
and the cutlery start on, and the place mat's outlines of the five detectors (visual only).

Item frame: the origin on the item's underside, under the centre of its bounding box, +z up; cutlery lies flat
with its long side along +x, the handle towards +x. Every part is listed as (half size, centre) in that frame,
so that the builders, the grasp points and the planner's boxes read the same numbers.

The cutlery's handles are ``HANDLE_HEIGHT`` (1 cm) thick, the blade, tines and bowl thinner (3-8 mm): the
xArm7's finger pads end 9.5 mm past the TCP, so a top-down hand with its TCP 1.1 cm above the handle's underside
keeps its fingertips 1.5 mm off the surface and pinches the handle over its lower 8.5 mm. Friction 1 (rubber
finger pads on metal with a good grip; PhysX needs it for a pinch this shallow to hold).
"""

from __future__ import annotations

import math

import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import UPRIGHT

FRICTION = 1.0
Part = tuple[tuple[float, float, float], tuple[float, float, float]]  # (half size, centre) in the item frame

# ------------------------------------------------------------------------------------------------ plate
PLATE_RADIUS = 0.105  # 21 cm across (RLBench's estimate: 20-22 cm)
PLATE_FLOOR = 0.003  # the floor disc's thickness
PLATE_HEIGHT = 0.015  # to the rim's top
RIM_WALL = 0.005  # the rim ring's radial thickness: what the fingers pinch
RIM_SEGMENTS = 16
RIM_MID = PLATE_RADIUS - RIM_WALL / 2
PLATE_MASS = 0.14  # a melamine plate: a 0.3 kg china one, held by its rim alone, tips out of the fingers
# ------------------------------------------------------------------------------------------------ cutlery
HANDLE_HEIGHT = 0.010
HANDLE_WIDTH = 0.018
FORK_PARTS: list[Part] = [
    ((0.055, HANDLE_WIDTH / 2, HANDLE_HEIGHT / 2), (0.035, 0.0, HANDLE_HEIGHT / 2)),  # handle, x -0.02..0.09
    ((0.015, 0.0125, 0.002), (-0.035, 0.0, 0.002)),  # head, 2.5 cm wide
    *(((0.02, 0.002, 0.002), (-0.07, y, 0.002)) for y in (-0.0105, -0.0035, 0.0035, 0.0105)),  # 4 tines
]
KNIFE_PARTS: list[Part] = [
    ((0.045, HANDLE_WIDTH / 2, HANDLE_HEIGHT / 2), (0.055, 0.0, HANDLE_HEIGHT / 2)),  # handle, x 0.01..0.10
    ((0.055, 0.01, 0.0015), (-0.045, 0.0, 0.0015)),  # blade, 2 cm wide, 3 mm thick
]
SPOON_PARTS: list[Part] = [
    ((0.055, 0.006, 0.003), (0.03, 0.0, 0.003)),  # handle, x -0.025..0.085
    ((0.03, 0.02, 0.004), (-0.055, 0.0, 0.004)),  # bowl, 6 x 4 cm
]
CUTLERY_PARTS = dict(fork=FORK_PARTS, knife=KNIFE_PARTS, spoon=SPOON_PARTS)
CUTLERY_MASS = dict(fork=0.045, knife=0.07, spoon=0.04)
CUTLERY_COLOR = (0.78, 0.8, 0.82)
HANDLE_CENTRE = dict(fork=0.035, knife=0.055)  # x of the handle's centre: where the fingers pinch
# ------------------------------------------------------------------------------------------------ glass
GLASS_RADIUS = 0.0325  # 6.5 cm across (RLBench's estimate: 7 cm; the open fingers span 8 cm)
GLASS_HEIGHT = 0.10
GLASS_MASS = 0.2
# ------------------------------------------------------------------------------------------------ holder
HOLDER_HALF = (0.125, 0.10, 0.005)  # a wooden board, 25 x 20 x 1 cm
HOLDER_TOP = 2 * HOLDER_HALF[2]


def plate_parts() -> list[tuple[str, tuple[float, float, float], sapien.Pose]]:
    """The plate's floor disc (``cylinder``: radius, half length, pose) and its rim boxes (``box``)."""
    parts = [("cylinder", (PLATE_RADIUS, PLATE_FLOOR / 2, 0.0), sapien.Pose([0, 0, PLATE_FLOOR / 2], UPRIGHT))]
    rim_half = (RIM_WALL / 2, RIM_MID * math.tan(math.pi / RIM_SEGMENTS) + 0.0005, (PLATE_HEIGHT - PLATE_FLOOR) / 2)
    z = PLATE_FLOOR + rim_half[2]
    for k in range(RIM_SEGMENTS):
        a = 2 * math.pi * k / RIM_SEGMENTS
        q = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        parts.append(("box", rim_half, sapien.Pose([RIM_MID * math.cos(a), RIM_MID * math.sin(a), z], q)))
    return parts


def item_half_height(name: str) -> float:
    """Half the height of an item's bounding box (its centre this far above its origin)."""
    if name == "plate":
        return PLATE_HEIGHT / 2
    if name == "glass":
        return GLASS_HEIGHT / 2
    return max(c[2] + h[2] for h, c in CUTLERY_PARTS[name]) / 2


def item_box(name: str) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(half size, centre) of an item's bounding box in its frame: the planner's box for it."""
    if name == "plate":
        return (PLATE_RADIUS, PLATE_RADIUS, PLATE_HEIGHT / 2), (0.0, 0.0, PLATE_HEIGHT / 2)
    if name == "glass":
        return (GLASS_RADIUS, GLASS_RADIUS, GLASS_HEIGHT / 2), (0.0, 0.0, GLASS_HEIGHT / 2)
    parts = CUTLERY_PARTS[name]
    lo = [min(c[i] - h[i] for h, c in parts) for i in range(3)]
    hi = [max(c[i] + h[i] for h, c in parts) for i in range(3)]
    return tuple((b - a) / 2 for a, b in zip(lo, hi, strict=True)), tuple(
        (a + b) / 2 for a, b in zip(lo, hi, strict=True)
    )


def _material() -> sapien.physx.PhysxMaterial:
    return sapien.physx.PhysxMaterial(FRICTION, FRICTION, 0.0)


def build_plate(scene: ManiSkillScene, name: str = "plate") -> Actor:
    """The dynamic plate (white), ``PLATE_MASS`` spread evenly over its floor and rim."""
    parts = plate_parts()
    volume = sum(
        math.pi * s[0] ** 2 * 2 * s[1] if kind == "cylinder" else 8 * s[0] * s[1] * s[2] for kind, s, _ in parts
    )
    builder = scene.create_actor_builder()
    look = sapien.render.RenderMaterial(base_color=[0.95, 0.95, 0.93, 1.0])
    for kind, size, pose in parts:
        if kind == "cylinder":
            builder.add_cylinder_collision(pose, size[0], size[1], material=_material(), density=PLATE_MASS / volume)
            builder.add_cylinder_visual(pose, size[0], size[1], material=look)
        else:
            builder.add_box_collision(pose, size, material=_material(), density=PLATE_MASS / volume)
            builder.add_box_visual(pose, size, material=look)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 1.0])
    return builder.build(name=name)


def build_cutlery(scene: ManiSkillScene, name: str) -> Actor:
    """The dynamic fork, knife or spoon (``name``) of ``CUTLERY_PARTS``, steel grey, of ``CUTLERY_MASS``."""
    parts = CUTLERY_PARTS[name]
    density = CUTLERY_MASS[name] / sum(8 * h[0] * h[1] * h[2] for h, _ in parts)
    builder = scene.create_actor_builder()
    look = sapien.render.RenderMaterial(base_color=[*CUTLERY_COLOR, 1.0], metallic=0.6, roughness=0.4)
    for half, centre in parts:
        builder.add_box_collision(sapien.Pose(centre), half, material=_material(), density=density)
        builder.add_box_visual(sapien.Pose(centre), half, material=look)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 1.0])
    return builder.build(name=name)


def build_glass(scene: ManiSkillScene, name: str = "glass") -> Actor:
    """The dynamic glass: a solid cylinder (pale blue, translucent look) standing on its origin."""
    pose = sapien.Pose([0.0, 0.0, GLASS_HEIGHT / 2], UPRIGHT)
    density = GLASS_MASS / (math.pi * GLASS_RADIUS**2 * GLASS_HEIGHT)
    builder = scene.create_actor_builder()
    builder.add_cylinder_collision(pose, GLASS_RADIUS, GLASS_HEIGHT / 2, material=_material(), density=density)
    look = sapien.render.RenderMaterial(base_color=[0.7, 0.85, 0.95, 0.6])
    builder.add_cylinder_visual(pose, GLASS_RADIUS, GLASS_HEIGHT / 2, material=look)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 1.0])
    return builder.build(name=name)


def build_holder(scene: ManiSkillScene, name: str = "holder") -> Actor:
    """The kinematic holder board (wood), its origin at its centre."""
    builder = scene.create_actor_builder()
    builder.add_box_collision(half_size=HOLDER_HALF, material=_material())
    builder.add_box_visual(
        half_size=HOLDER_HALF, material=sapien.render.RenderMaterial(base_color=[0.55, 0.38, 0.22, 1])
    )
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, HOLDER_HALF[2]])
    return builder.build_kinematic(name=name)


def build_place_mat(
    scene: ManiSkillScene,
    outlines: list[tuple[tuple[float, float], tuple[float, float]]],
    bars: list[tuple[tuple[float, float, float], tuple[float, float, float]]],
) -> Actor:
    """A kinematic, visual-only mat (no collision shapes: it is drawn on the table) of thin pale rectangles, one
    per detector (``outlines``: centre xy, half size xy, in the mat's frame), and darker bars standing on the table
    (``bars``: centre, half size; ``primitives.outline_bars``) that the point cloud keeps, where the rectangles
    are too thin for it."""
    builder = scene.create_actor_builder()
    look = sapien.render.RenderMaterial(base_color=[0.9, 0.8, 0.55, 1.0])
    for (x, y), (hx, hy) in outlines:
        builder.add_box_visual(sapien.Pose([x, y, 0.0002]), (hx, hy, 0.0002), material=look)
    edge = sapien.render.RenderMaterial(base_color=[0.75, 0.6, 0.3, 1.0])
    for centre, half in bars:
        builder.add_box_visual(sapien.Pose(centre), half, material=edge)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name="place_mat")
