"""RLBench's dishwasher and plate (``empty_dishwasher``), built from boxes and cylinders as a ManiSkill articulation
and a dynamic actor.

Dishwasher frame: the origin is on the table under the centre of the body's footprint, +x from the front into the
dishwasher (at yaw 0 the door faces the robot), +y to its left seen from the front, +z up. Dimensions are
RLBench's (``dishwasher``: 0.44 deep x 0.433 wide x 0.533 tall, a 9.6 cm base block and an 8.4 cm top block; door
0.403 wide x 0.348 tall x 0.012 m hinged 0.10 m above the table with a 30 cm handle bar 0.39 m up; basket
(``dishwasher_tray``) 0.314 deep x 0.369 wide x 0.083 tall centred 0.162 m up on a 0.36 m prismatic joint; plate
13.8 cm across, 7 mm thick, standing upright in the basket, its bottom 0.139 m up).

- Root link ``dishwasher_body`` (fixed): the base block, two side walls, a back wall and the top block, leaving an
  open front 0.409 wide from z 0.096 to 0.449; a rail on each side wall under the basket.
- Revolute link ``dishwasher_door``: the 0.012 x 0.403 x 0.348 m plate with a round handle bar (2.4 cm, 0.30 m
  long, on two standoffs 4.5 cm out from the plate: the oven's bar, which the gripper's fingers get round;
  RLBench's stands about 1.5 cm out) 0.29 m above the hinge. The hinge runs along the door's bottom edge, just in
  front of the body's front face. The joint ``dishwasher_door_joint`` turns about the dishwasher's -y axis (SAPIEN
  joints turn about their frame's x axis: the joint frame is the dishwasher frame turned by -90 degrees about z),
  so that q in [0, pi/2] swings the door's top down towards the robot: 0 closed (RLBench's pi/2), pi/2 lying
  flat. Joint friction and damping as the oven's door (RLBench's door has a spring instead).
- Prismatic link ``dishwasher_rack``: the basket, a wire frame (bars round its floor and its top, corner posts),
  floor wires across it and five slots, each a pair of slot bars 4 cm tall standing 1.5 mm either side of a plate,
  sliding along the dishwasher's -x axis (the joint frame turned by 180 degrees about z) within [0, 0.36] m, out
  of the front; it starts at 0, fully in. Its front edge is 2 cm behind the front face (RLBench's 3.8 cm: the
  xArm7 reaches 1.8 cm less deep). Its link frame is at the centre of RLBench's basket box (0.162 m up).
- The plate stands upright between a slot's bars, its face towards +-y, resting on two floor wires 8 cm apart
  (a standing disc on a flat floor would roll).

Plate frame: its centre, +x along its axis (SAPIEN cylinders lie along local x); a cylinder of radius 6.9 cm and
7 mm thick, dynamic, ``PLATE_MASS`` kg (RLBench's 0.5), friction 1.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.articulation import Articulation

from manilong_ms.assets.appliance import (
    Boxes,
    add_boxes,
    add_handled_door,
    bottom_hinged_door_boxes,
    box_density,
    cavity_boxes,
    jointed_link,
    material,
    qz,
    restore_joint_friction,
)

DEPTH = 0.44
WIDTH = 0.433
HEIGHT = 0.533
WALL = 0.012
BASE_TOP = 0.096  # the cavity's floor (the base block's top)
CEILING = 0.449  # the cavity's ceiling (the top block's underside)
FRONT_X = -DEPTH / 2
"""Dishwasher-frame x of the body's front face (the open front)."""
INNER_HALF_WIDTH = WIDTH / 2 - WALL

HINGE = (FRONT_X - 0.006, 0.0, 0.10)
"""The door's hinge axis (dishwasher frame): along its bottom edge, through the middle of its thickness."""
DOOR_SIZE = (0.012, 0.403, 0.348)
DOOR_LIMITS = (0.0, math.pi / 2)
DOOR_MASS = 0.5
DOOR_FRICTION = 0.5  # PhysX joint friction coefficient (scales with the hinge load), as the oven's
DOOR_DAMPING = 0.5  # N m s / rad
HANDLE_RADIUS = 0.012
HANDLE_LENGTH = 0.30
HANDLE_OUT = 0.045  # the bar's axis in front of the door plate's outer face
HANDLE_HEIGHT = 0.29  # the bar's axis above the hinge (RLBench's handle at z 0.39)
HANDLE_IN_DOOR = (-DOOR_SIZE[0] / 2 - HANDLE_OUT, 0.0, HANDLE_HEIGHT)
"""Centre of the handle bar in the door link frame."""
STANDOFF_Y = 0.12

RACK_SIZE = (0.314, 0.369, 0.083)
RACK_FRONT = FRONT_X + 0.02
RACK_CENTER = (RACK_FRONT + RACK_SIZE[0] / 2, 0.0, 0.1623)
"""Dishwasher frame: the centre of the basket's box (RLBench's ``dishwasher_tray``), the rack link's frame."""
RACK_LIMITS = (0.0, 0.36)
RACK_MASS = 1.0
RACK_FRICTION = 0.3
RACK_DAMPING = 5.0  # N s / m
BAR = 0.003  # half thickness of the basket's wires

PLATE_RADIUS = 0.069
PLATE_THICKNESS = 0.007
PLATE_MASS = 0.5
PLATE_FRICTION = 1.0
PLATE_BOTTOM = 0.139  # RLBench's: the plate's lowest point above the table, standing in the basket
PLATE_Z = PLATE_BOTTOM + PLATE_RADIUS
"""Height of the plate's centre above the table, standing in the basket (0.208 m)."""
PLATE_X = RACK_FRONT + 0.085
"""Dishwasher-frame x of the plate's centre in the basket at q = 0 (its front rim 1.6 cm behind the basket's front;
RLBench's plate stands 3 cm further in)."""
CRADLE_HALF_GAP = 0.04  # the floor wires the plate rests on, this far either side of its centre
REST_OFFSET = 0.0019  # measured: the polygonal cylinder settles this much higher on the wires than a true one
WIRE_TOP = PLATE_BOTTOM + PLATE_RADIUS - math.sqrt(PLATE_RADIUS**2 - CRADLE_HALF_GAP**2) - REST_OFFSET
"""Height of the top of the floor wires (the plate sinks between the two it rests on)."""
SLOT_YS = (-0.10, -0.05, 0.0, 0.05, 0.10)
"""Dishwasher-frame y of the slots' centre lines (RLBench's plate stands at y -0.099)."""
SLOT_GAP = 0.0015  # each side of the plate
SLOT_BAR = (0.05, 0.002, 0.02)  # half size of a slot bar
SLOT_BAR_Y = PLATE_THICKNESS / 2 + SLOT_GAP + SLOT_BAR[1]
"""A slot bar's centre this far either side of the slot's centre line."""

SUCCESS_HALF = (0.15, 0.175, 0.025)
SUCCESS_CENTER = (0.0, 0.0, 0.0)
"""RLBench's ``success`` sensor on the basket: a 0.30 x 0.35 x 0.05 m box from 0.137 to 0.187 m up, in the rack
link frame (it moves with the rack)."""

BODY_COLOR = (0.88, 0.88, 0.9)
INSIDE_COLOR = (0.6, 0.62, 0.66)
DOOR_COLOR = (0.82, 0.83, 0.85)
PANEL_COLOR = (0.2, 0.2, 0.22)
HANDLE_COLOR = (0.65, 0.66, 0.68)
RACK_COLOR = (0.5, 0.52, 0.56)
PLATE_COLOR = (0.95, 0.95, 0.92)
Z_TURN = (-math.pi / 2, math.pi)  # joint frames: the door's x axis onto dishwasher -y, the rack's onto -x


def body_boxes() -> Boxes:
    """(part, half size, centre in the dishwasher frame) of the fixed body's boxes (walls, blocks, rails)."""
    boxes = cavity_boxes(DEPTH, WIDTH, HEIGHT, BASE_TOP, CEILING, WALL)
    rail_half = (DEPTH / 2 - WALL - 0.01, (INNER_HALF_WIDTH - RACK_SIZE[1] / 2) / 2, 0.004)
    rail_z = RACK_CENTER[2] - RACK_SIZE[2] / 2 + 0.02
    for side, sign in (("left", 1), ("right", -1)):
        y = sign * (INNER_HALF_WIDTH - rail_half[1])
        boxes.append((f"rail_{side}", rail_half, (-0.01 - WALL / 2, y, rail_z)))
    return boxes


def door_boxes() -> Boxes:
    """(part, half size, centre in the door link frame) of the door's plate, standoffs and a box round the bar."""
    return bottom_hinged_door_boxes(DOOR_SIZE, HANDLE_OUT, HANDLE_HEIGHT, HANDLE_RADIUS, HANDLE_LENGTH, STANDOFF_Y)


def rack_boxes() -> Boxes:
    """(part, half size, centre in the rack link frame) of the basket's wires: the frame round its floor and its
    top, four corner posts, the floor wires across it (two of them 8 cm apart under the plate) and the slot
    bars."""
    dx, dy, dz = (s / 2 for s in RACK_SIZE)
    z0 = RACK_CENTER[2]
    floor = WIRE_TOP - BAR - z0  # the floor wires' centre (rack frame)
    top = dz - BAR
    boxes: Boxes = []
    for level, z in (("floor", floor), ("top", top)):
        boxes += [
            (f"{level}_front", (BAR, dy, BAR), (-dx + BAR, 0.0, z)),
            (f"{level}_back", (BAR, dy, BAR), (dx - BAR, 0.0, z)),
            (f"{level}_left", (dx, BAR, BAR), (0.0, dy - BAR, z)),
            (f"{level}_right", (dx, BAR, BAR), (0.0, -dy + BAR, z)),
        ]
    post_h = (top - floor) / 2
    for sx in (1, -1):
        for sy in (1, -1):
            boxes.append(("post", (BAR, BAR, post_h), (sx * (dx - BAR), sy * (dy - BAR), (top + floor) / 2)))
    plate_x = PLATE_X - RACK_CENTER[0]
    for k, x in enumerate((plate_x - CRADLE_HALF_GAP, plate_x + CRADLE_HALF_GAP, plate_x + 0.1, dx - 0.05)):
        boxes.append((f"wire_{k}", (BAR, dy, BAR), (x, 0.0, floor)))
    bar_z = WIRE_TOP + SLOT_BAR[2] - z0
    for k, y in enumerate(SLOT_YS):
        for sign in (1, -1):
            boxes.append((f"slot_{k}", SLOT_BAR, (plate_x, y + sign * SLOT_BAR_Y, bar_z)))
    return boxes


def plate_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points on the plate's surface (plate frame: +x along its axis): a polar grid at most ``spacing`` apart
    on both faces and a ring of points round its rim at each face and the middle, for overlap tests of the plate
    against a volume."""
    points = []
    half = PLATE_THICKNESS / 2
    for r in np.linspace(0.0, PLATE_RADIUS, max(2, int(np.ceil(PLATE_RADIUS / spacing)) + 1)):
        n = max(1, int(np.ceil(2 * math.pi * r / spacing)))
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        ring = np.stack([np.zeros(n), r * np.cos(a), r * np.sin(a)], -1)
        for x in (-half, 0.0, half) if r == PLATE_RADIUS else (-half, half):
            points.append(ring + [x, 0.0, 0.0])
    return np.unique(np.round(np.concatenate(points), 6), axis=0)


def build_dishwasher(
    scene: ManiSkillScene, name: str = "dishwasher", initial_pose: sapien.Pose | None = None
) -> Articulation:
    """Builds the dishwasher in every sub-scene: a fixed-root articulation whose root pose can be set per env
    (``set_pose`` with batched poses, CPU and GPU), with a passive door and rack joint."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = initial_pose if initial_pose is not None else sapien.Pose()

    body = builder.create_link_builder()
    body.set_name(f"{name}_body")
    for part, half, center in body_boxes():
        body.add_box_collision(sapien.Pose(p=center), half)
        color = INSIDE_COLOR if part.startswith("rail") else BODY_COLOR
        body.add_box_visual(sapien.Pose(p=center), half, material=material(color))
    panel = (FRONT_X - 0.001, 0.0, (CEILING + HEIGHT) / 2)
    body.add_box_visual(sapien.Pose(p=panel), (0.001, WIDTH / 2 - 0.02, 0.03), material=material(PANEL_COLOR))

    door_parts = door_boxes()
    door = jointed_link(
        builder, body, f"{name}_door", "revolute", DOOR_LIMITS, HINGE, Z_TURN[0], DOOR_FRICTION, DOOR_DAMPING
    )
    density = box_density(door_parts, DOOR_MASS)
    add_handled_door(door, door_parts, density, qz(math.pi / 2), HANDLE_RADIUS, HANDLE_LENGTH, DOOR_COLOR, HANDLE_COLOR)
    inner = sapien.Pose(p=[DOOR_SIZE[0] / 2 + 0.0005, 0.0, DOOR_SIZE[2] / 2])  # the door's inside, visual
    door.add_box_visual(
        inner, (0.0005, DOOR_SIZE[1] / 2 - 0.02, DOOR_SIZE[2] / 2 - 0.02), material=material(INSIDE_COLOR)
    )

    rack = jointed_link(
        builder, body, f"{name}_rack", "prismatic", RACK_LIMITS, RACK_CENTER, Z_TURN[1], RACK_FRICTION, RACK_DAMPING
    )
    add_boxes(rack, rack_boxes(), RACK_MASS, RACK_COLOR, metallic=0.6)

    dishwasher = builder.build(name=name, fix_root_link=True)
    restore_joint_friction(dishwasher, {f"{name}_door_joint": DOOR_FRICTION, f"{name}_rack_joint": RACK_FRICTION})
    return dishwasher


def build_plate(scene: ManiSkillScene, name: str = "plate") -> Actor:
    """The plate: a dynamic cylinder of radius ``PLATE_RADIUS``, ``PLATE_THICKNESS`` thick along its local x,
    ``PLATE_MASS`` kg, friction 1."""
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(PLATE_FRICTION, PLATE_FRICTION, 0.0)
    half = PLATE_THICKNESS / 2
    density = PLATE_MASS / (math.pi * PLATE_RADIUS**2 * PLATE_THICKNESS)
    builder.add_cylinder_collision(sapien.Pose(), PLATE_RADIUS, half, material=physics, density=density)
    builder.add_cylinder_visual(sapien.Pose(), PLATE_RADIUS, half, material=material(PLATE_COLOR))
    well = material((0.85, 0.88, 0.95))  # the plate's well, a paler disc on both faces
    builder.add_cylinder_visual(sapien.Pose(), PLATE_RADIUS * 0.7, half + 0.0003, material=well)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 1.0])
    return builder.build(name=name)
