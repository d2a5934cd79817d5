"""RLBench's fridge and bottle (``put_bottle_in_fridge``), built from primitives; the fridge as a ManiSkill
articulation.

Fridge frame: the origin is on the table under the centre of the fridge's footprint, +x from the open front into
the fridge (at yaw 0 the front faces the robot), +y to the fridge's left seen from the front, +z up.

- Root link ``fridge_body`` (fixed): RLBench's ``fridge_base``, 0.245 deep x 0.346 wide x 0.956 tall, open at the
  front, made of 1 cm box plates (RLBench's walls are 1.9 mm cuboids): back, two sides, roof, a 3.5 cm floor,
  and two 1 cm shelves whose tops are at RLBench's heights (0.380 and 0.682; the floor's top at 0.035), so the
  compartment behind the top door, above the middle shelf, is 0.29 m tall.
- Two revolute links ``door_bottom`` (z 0.033-0.392) and ``door_top`` (z 0.403-0.948, RLBench's): 2 cm plates
  (RLBench 2.9 cm) the width of the fridge, 2 mm in front of the front plane, each with a vertical bar handle
  (a 1.5 cm cylinder on two standoff posts, 3 cm clear of the plate so the fingers close round it; RLBench's
  1.15 cm bar lies on the plate, which its weld grasp never notices) 0.317 m from the hinge, on the side away
  from it. The joints ``door_{bottom,top}_joint`` turn about the vertical hinge line at the front right edge
  (fridge y -0.171, RLBench's ``bottom_joint`` / ``top_joint``) within [0, pi/2]; positive angles swing the door
  out towards -x. They start at 0 (closed). RLBench's doors are 56 g / 85 g with a weak spring; here they are
  0.4 / 0.6 kg with damping and friction and no spring, so a door stays where it is left.

Door link frames sit on the hinge line, at the plate's mid-thickness, axes parallel to the fridge frame with the
door closed; the joint axis (SAPIEN's joint x) is turned onto the link's z. Collisions between the body and the
doors are filtered by PhysX (parent and child links); the doors are 1 cm apart.

Bottle frame: the origin is at the centre of the bottle's bottom face, +z along its axis towards the neck. The
bottle is RLBench's pair of cylinders in one dynamic body (SAPIEN cylinders lie along local x, turned upright):
the body 3.6 cm across and 10.2 cm tall, the neck 1.3 cm across, 15.6 cm overall; 0.11 kg (RLBench's), friction 1.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.articulation import Articulation

from manilong_ms.assets.appliance import box_density, material, restore_joint_friction
from manilong_ms.assets.primitives import UPRIGHT

DOOR_NAMES = ("bottom", "top")

DEPTH = 0.245
WIDTH = 0.346
HEIGHT = 0.956
PLATE = 0.01
FLOOR_TOP = 0.035
SHELF_TOPS = (0.380, 0.682)
"""Tops of the middle and upper shelves above the table (RLBench's shelf1 and shelf0)."""
FRONT_X = -DEPTH / 2
"""Fridge-frame x of the front plane (the open face)."""
INNER_HALF_WIDTH = WIDTH / 2 - PLATE
BACK_INNER_X = DEPTH / 2 - PLATE

DOOR_THICKNESS = 0.02
DOOR_GAP = 0.002  # between the plates' back faces and the front plane
DOOR_Z = ((0.033, 0.392), (0.403, 0.948))  # bottom, top (RLBench's door_bottom, door_top)
DOOR_MASS = (0.4, 0.6)
HINGE_XY = (FRONT_X - DOOR_GAP - DOOR_THICKNESS / 2, -WIDTH / 2)
"""The hinge line's place in the fridge frame: the doors' right edges (seen from the front), mid-thickness."""
JOINT_LIMITS = (0.0, math.pi / 2)
JOINT_DAMPING = 0.3  # N m s / rad
JOINT_FRICTION = 0.1  # N m

HANDLE_RADIUS = 0.0075
HANDLE_GAP = 0.03  # clear space between the bar and the door plate
HANDLE_Y = 0.317  # bar axis from the hinge across the door (RLBench's handle at fridge y 0.146)
HANDLE_Z = ((0.22, 0.37), (0.45, 0.75))  # bar ends above the table: bottom door, top door
HANDLE_POST = (HANDLE_GAP / 2, 0.006, 0.006)  # half size of the standoff posts (x: across the gap)
HANDLE_X = -DOOR_THICKNESS / 2 - HANDLE_GAP - HANDLE_RADIUS
"""Bar axis in front of the hinge line (door link frame x)."""
HANDLE_FRICTION = 1.0

SUCCESS_HALF = (0.0957, 0.1594, 0.06375)
SUCCESS_CENTER = (0.0004, -0.007, 0.3798 + 0.06375)
"""RLBench's ``success`` sensor (a 0.19 x 0.32 x 0.1275 m box from the middle shelf up, fridge frame)."""
COMPARTMENT_LO = (FRONT_X, -INNER_HALF_WIDTH, SHELF_TOPS[0])
COMPARTMENT_HI = (BACK_INNER_X, INNER_HALF_WIDTH, SHELF_TOPS[1] - PLATE)
"""The space behind the top door between the middle and the upper shelf (fridge frame)."""

BOTTLE_RADIUS = 0.018
BOTTLE_BODY_HEIGHT = 0.102
NECK_RADIUS = 0.0065
NECK_Z = (0.097, 0.156)
BOTTLE_HEIGHT = NECK_Z[1]
BOTTLE_MASS = 0.11
BOTTLE_FRICTION = 1.0

BODY_COLOR = (0.9, 0.9, 0.92)
INSIDE_COLOR = (0.78, 0.84, 0.9)
DOOR_COLOR = (0.95, 0.95, 0.96)
HANDLE_COLOR = (0.45, 0.45, 0.48)
BOTTLE_COLOR = (0.2, 0.45, 0.75)
CAP_COLOR = (0.85, 0.2, 0.15)


def _box(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]):
    half = ((x[1] - x[0]) / 2, (y[1] - y[0]) / 2, (z[1] - z[0]) / 2)
    return half, ((x[0] + x[1]) / 2, (y[0] + y[1]) / 2, (z[0] + z[1]) / 2)


def body_boxes() -> list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]:
    """(part, half size, centre in the fridge frame) of every plate of the fridge's body."""
    d, w = DEPTH / 2, WIDTH / 2
    inner_y = (-INNER_HALF_WIDTH, INNER_HALF_WIDTH)
    inner_x = (FRONT_X, BACK_INNER_X)
    parts = [
        ("back", _box((BACK_INNER_X, d), (-w, w), (0.0, HEIGHT))),
        ("left", _box((-d, BACK_INNER_X), (w - PLATE, w), (0.0, HEIGHT))),
        ("right", _box((-d, BACK_INNER_X), (-w, -w + PLATE), (0.0, HEIGHT))),
        ("roof", _box(inner_x, inner_y, (HEIGHT - PLATE, HEIGHT))),
        ("floor", _box(inner_x, inner_y, (0.0, FLOOR_TOP))),
    ]
    for name, top in zip(("shelf_middle", "shelf_upper"), SHELF_TOPS, strict=True):
        parts.append((name, _box(inner_x, inner_y, (top - PLATE, top))))
    return [(name, half, center) for name, (half, center) in parts]


def door_boxes(k: int) -> list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]:
    """(part, half size, centre in the door link frame) of door ``k``'s plate, its handle's posts and a box round
    its bar (the bar itself is a cylinder)."""
    z0, z1 = DOOR_Z[k]
    h0, h1 = HANDLE_Z[k]
    t = DOOR_THICKNESS / 2
    post_x = -t - HANDLE_POST[0]
    return [
        ("plate", *_box((-t, t), (0.0, WIDTH), (z0, z1))),
        ("post_low", HANDLE_POST, (post_x, HANDLE_Y, h0 + HANDLE_POST[2])),
        ("post_high", HANDLE_POST, (post_x, HANDLE_Y, h1 - HANDLE_POST[2])),
        ("handle", (HANDLE_RADIUS, HANDLE_RADIUS, (h1 - h0) / 2), (HANDLE_X, HANDLE_Y, (h0 + h1) / 2)),
    ]


def handle_point(k: int, z: float) -> tuple[float, float, float]:
    """A point on door ``k``'s bar axis at height ``z`` above the table, door link frame."""
    return (HANDLE_X, HANDLE_Y, z)


def build_fridge(scene: ManiSkillScene, name: str = "fridge", initial_pose: sapien.Pose | None = None) -> Articulation:
    """Builds the fridge in every sub-scene: a fixed-root articulation whose root pose can be set per env
    (``set_pose`` with batched poses, CPU and GPU) and whose two door joints are passive."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = initial_pose if initial_pose is not None else sapien.Pose()

    body = builder.create_link_builder()
    body.set_name("fridge_body")
    for part, half, center in body_boxes():
        color = INSIDE_COLOR if part.startswith("shelf") else BODY_COLOR
        body.add_box_collision(sapien.Pose(p=center), half)
        body.add_box_visual(sapien.Pose(p=center), half, material=material(color))

    grip = sapien.physx.PhysxMaterial(HANDLE_FRICTION, HANDLE_FRICTION, 0.0)
    to_z = sapien.Pose(q=UPRIGHT)  # turns the joint's (and a cylinder's) x axis onto z
    for k, label in enumerate(DOOR_NAMES):
        door = builder.create_link_builder(body)
        door.set_name(f"door_{label}")
        door.set_joint_name(f"door_{label}_joint")
        door.set_joint_properties(
            "revolute",
            limits=[JOINT_LIMITS],
            pose_in_parent=sapien.Pose(p=[*HINGE_XY, 0.0], q=UPRIGHT),
            pose_in_child=to_z,
            friction=JOINT_FRICTION,
            damping=JOINT_DAMPING,
        )
        boxes = door_boxes(k)
        density = box_density(boxes, DOOR_MASS[k])
        for part, half, center in boxes:
            if part == "handle":
                bar = sapien.Pose(p=center, q=UPRIGHT)
                door.add_cylinder_collision(bar, HANDLE_RADIUS, half[2], material=grip, density=density)
                door.add_cylinder_visual(bar, HANDLE_RADIUS, half[2], material=material(HANDLE_COLOR))
            else:
                door.add_box_collision(sapien.Pose(p=center), half, material=grip, density=density)
                color = DOOR_COLOR if part == "plate" else HANDLE_COLOR
                door.add_box_visual(sapien.Pose(p=center), half, material=material(color))

    fridge = builder.build(name=name, fix_root_link=True)
    restore_joint_friction(fridge, JOINT_FRICTION)
    return fridge


def _bottle_parts() -> list[tuple[float, float, float]]:
    """(radius, bottom z, top z) of the bottle's body and neck, bottle frame."""
    return [(BOTTLE_RADIUS, 0.0, BOTTLE_BODY_HEIGHT), (NECK_RADIUS, *NECK_Z)]


def build_bottle(scene: ManiSkillScene, name: str = "bottle") -> Actor:
    """The dynamic bottle: body and neck cylinders in one body, ``BOTTLE_MASS`` kg in all, friction 1, with a cap."""
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(BOTTLE_FRICTION, BOTTLE_FRICTION, 0.0)
    parts = _bottle_parts()
    density = BOTTLE_MASS / sum(math.pi * r**2 * (z1 - z0) for r, z0, z1 in parts)
    for r, z0, z1 in parts:
        pose = sapien.Pose(p=[0.0, 0.0, (z0 + z1) / 2], q=UPRIGHT)
        builder.add_cylinder_collision(pose, r, (z1 - z0) / 2, material=physics, density=density)
        builder.add_cylinder_visual(pose, r, (z1 - z0) / 2, material=material(BOTTLE_COLOR))
    cap = sapien.Pose(p=[0.0, 0.0, NECK_Z[1] - 0.006], q=UPRIGHT)
    builder.add_cylinder_visual(cap, NECK_RADIUS + 0.0008, 0.0065, material=material(CAP_COLOR))
    builder.initial_pose = sapien.Pose()
    return builder.build(name=name)


def bottle_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points on the bottle's surface (bottle frame) no more than about ``spacing`` apart: rings round the
    body and the neck every ``spacing`` along them, and the discs of the bottom, the body's shoulder and the
    neck's top, for overlap tests of the bottle against a volume."""
    out = []

    def ring(radius: float, z: float) -> np.ndarray:
        n = max(6, math.ceil(2 * math.pi * radius / spacing))
        a = np.arange(n) * 2 * math.pi / n
        return np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)], -1)

    for radius, z0, z1 in _bottle_parts():
        for z in np.linspace(z0, z1, math.ceil((z1 - z0) / spacing) + 1):
            out.append(ring(radius, z))
    for radius, z in ((BOTTLE_RADIUS, 0.0), (BOTTLE_RADIUS, BOTTLE_BODY_HEIGHT), (NECK_RADIUS, NECK_Z[1])):
        out.append(np.array([[0.0, 0.0, z]]))
        for r in np.linspace(0.0, radius, math.ceil(radius / spacing) + 1)[1:-1]:
            out.append(ring(r, z))
    return np.concatenate(out)
