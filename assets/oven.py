"""RLBench's oven and baking tray (``take_tray_out_of_oven`` / ``put_tray_in_oven``), built from boxes and
cylinders as a ManiSkill articulation and a dynamic actor.

Oven frame: the origin is on the table under the centre of the oven's footprint, +x from the front into the oven
(at yaw 0 the door faces the robot), +y to the oven's left seen from the front, +z up. Dimensions are RLBench's
(``oven_base``: 0.43 deep x 0.57 wide x 0.60 tall; door 0.55 x 0.35 x 0.012 m hinged 0.10 m above the table;
rack 0.29 x 0.47 x 0.01 m at 0.288 m; tray 21 x 30 cm).

- Root link ``oven_body`` (fixed): a 0.11 m base block, two side walls, a back wall and a 0.15 m top block (the
  control panel, with visual knobs), leaving an open front 0.546 wide from z 0.11 to 0.45; two pairs of rails on
  the side walls, one under the rack.
- Revolute link ``oven_door``: a 0.55 x 0.35 x 0.012 m plate with a window and a handle bar (2.4 cm round, 0.45 m
  long, on two standoffs 4.5 cm out from the plate) 0.29 m above the hinge. The hinge runs along the door's bottom
  edge, just in front of the body's front face. The joint ``oven_door_joint`` turns about the oven's -y axis
  (SAPIEN joints turn about their frame's x axis: the joint frame is the oven frame turned by -90 degrees about z),
  so that q in [0, pi/2] swings the door's top down towards the robot: 0 closed (RLBench's pi/2), pi/2 lying
  flat. Joint friction holds the door where it is left up to about 45 degrees open, beyond which it sinks open
  under its weight (RLBench's door has a spring); damping keeps that slow. PhysX's joint friction is a coefficient
  on the hinge's load, so a friction that held the door at any angle (3) also jams it against the pull on the
  handle.
- Prismatic link ``oven_rack``: the 0.29 x 0.47 x 0.01 m rack plate (a wire grid visually), sliding along the
  oven's -x axis (the joint frame turned by 180 degrees about z) within [0, 0.30] m, out of the front; it starts
  at 0, fully in. Joint friction and damping stop it from coasting.

Link frames: the door's is on the hinge axis at the door's bottom edge, the rack's at the rack plate's centre,
both parallel to the oven frame at q = 0.

Tray frame: the centre of the tray's floor, +x across its 21 cm depth (the edges that are grasped are at
x = +-0.105), +y along its 30 cm width. A 5 mm floor with 1 cm x 1 cm rims round its edge; dynamic, 0.15 kg
(an aluminium tray; RLBench's weighs 0.315 kg, which its welded grasp never feels), friction 1.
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

OVEN_DEPTH = 0.43
OVEN_WIDTH = 0.57
OVEN_HEIGHT = 0.60
WALL = 0.012
BASE_TOP = 0.11  # the cavity's floor
PANEL_BOTTOM = 0.45  # the cavity's ceiling; the top block (control panel) above it
FRONT_X = -OVEN_DEPTH / 2
"""Oven-frame x of the body's front face (the open front)."""
INNER_HALF_WIDTH = OVEN_WIDTH / 2 - WALL

HINGE = (FRONT_X - 0.006, 0.0, 0.10)
"""The door's hinge axis (oven frame): along its bottom edge, through the middle of its thickness."""
DOOR_SIZE = (0.012, 0.55, 0.35)
DOOR_LIMITS = (0.0, math.pi / 2)
DOOR_MASS = 0.5
DOOR_FRICTION = 0.5  # PhysX joint friction coefficient (scales with the hinge load), see the module docstring
DOOR_DAMPING = 0.5  # N m s / rad
HANDLE_RADIUS = 0.012
HANDLE_LENGTH = 0.45
HANDLE_OUT = 0.045  # the bar's axis in front of the door plate's outer face
HANDLE_HEIGHT = 0.29  # the bar's axis above the hinge (RLBench's handle at z 0.39)
HANDLE_IN_DOOR = (-DOOR_SIZE[0] / 2 - HANDLE_OUT, 0.0, HANDLE_HEIGHT)
"""Centre of the handle bar in the door link frame."""
STANDOFF_Y = 0.2

RACK_SIZE = (0.29, 0.47, 0.01)
RACK_CENTER = (0.0, 0.0, 0.288)  # oven frame, RLBench's oven_tray: its front edge 7 cm behind the front face
RACK_LIMITS = (0.0, 0.30)
RACK_MASS = 1.0
RACK_FRICTION = 0.3
RACK_DAMPING = 5.0  # N s / m
RACK_TOP = RACK_CENTER[2] + RACK_SIZE[2] / 2
"""Height of the rack plate's top surface above the table (0.293 m)."""
RAIL_Z = (RACK_CENTER[2] - RACK_SIZE[2] / 2 - 0.004, 0.19)
OVEN_TOP = OVEN_HEIGHT

SUCCESS_HALF = (0.15, 0.25, 0.01)
SUCCESS_CENTER = (0.0, 0.0, 0.01)
"""RLBench's ``success`` sensor on the rack: a 0.30 x 0.50 x 0.02 m box from the rack plate's mid-plane up, in the
rack link frame (it moves with the rack)."""

TRAY_SIZE = (0.21, 0.30, 0.005)  # the floor
RIM = (0.01, 0.01)  # width and height of the rims on the floor's edge
TRAY_HEIGHT = TRAY_SIZE[2] + RIM[1]
TRAY_MASS = 0.15
TRAY_FRICTION = 1.0

BODY_COLOR = (0.85, 0.85, 0.83)
PANEL_COLOR = (0.2, 0.2, 0.22)
DOOR_COLOR = (0.8, 0.8, 0.78)
WINDOW_COLOR = (0.08, 0.08, 0.1)
HANDLE_COLOR = (0.65, 0.66, 0.68)
RACK_COLOR = (0.45, 0.45, 0.47)
TRAY_COLOR = (0.3, 0.3, 0.32)
Z_TURN = (-math.pi / 2, math.pi)  # joint frames: the door's x axis onto oven -y, the rack's onto oven -x


def body_boxes() -> Boxes:
    """(part, half size, centre in the oven frame) of the fixed body's boxes (walls, blocks, rails)."""
    boxes = cavity_boxes(OVEN_DEPTH, OVEN_WIDTH, OVEN_HEIGHT, BASE_TOP, PANEL_BOTTOM, WALL)
    rail_half = (OVEN_DEPTH / 2 - WALL - 0.01, 0.012, 0.004)
    for k, z in enumerate(RAIL_Z):
        for side, sign in (("left", 1), ("right", -1)):
            y = sign * (INNER_HALF_WIDTH - rail_half[1])
            boxes.append((f"rail_{side}_{k}", rail_half, (-0.01 - WALL / 2, y, z)))
    return boxes


def door_boxes() -> Boxes:
    """(part, half size, centre in the door link frame) of the door's plate, standoffs and a box round the bar."""
    return bottom_hinged_door_boxes(DOOR_SIZE, HANDLE_OUT, HANDLE_HEIGHT, HANDLE_RADIUS, HANDLE_LENGTH, STANDOFF_Y)


def rack_boxes() -> Boxes:
    """(part, half size, centre in the rack link frame) of the rack."""
    return [("plate", tuple(s / 2 for s in RACK_SIZE), (0.0, 0.0, 0.0))]


def tray_boxes() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(half size, centre in the tray frame) of the tray's floor and four rims."""
    dx, dy, t = TRAY_SIZE[0] / 2, TRAY_SIZE[1] / 2, TRAY_SIZE[2] / 2
    rw, rh = RIM[0] / 2, RIM[1] / 2
    rim_z = t + rh
    return [
        ((dx, dy, t), (0.0, 0.0, 0.0)),
        ((rw, dy, rh), (dx - rw, 0.0, rim_z)),
        ((rw, dy, rh), (-dx + rw, 0.0, rim_z)),
        ((dx - 2 * rw, rw, rh), (0.0, dy - rw, rim_z)),
        ((dx - 2 * rw, rw, rh), (0.0, -dy + rw, rim_z)),
    ]


def tray_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points on the surfaces of the tray's boxes (tray frame), a grid no more than ``spacing`` apart on
    every face, for overlap tests of the tray against a volume."""
    points = []
    for half, center in tray_boxes():
        axes = [np.linspace(-h, h, max(2, int(np.ceil(2 * h / spacing)) + 1)) for h in half]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        on_face = np.isclose(np.abs(grid), half).any(-1)
        points.append(grid[on_face] + center)
    return np.unique(np.round(np.concatenate(points), 6), axis=0)


def build_oven(scene: ManiSkillScene, name: str = "oven", initial_pose: sapien.Pose | None = None) -> Articulation:
    """Builds the oven in every sub-scene: a fixed-root articulation whose root pose can be set per env
    (``set_pose`` with batched poses, CPU and GPU), with a passive door and rack joint."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = initial_pose if initial_pose is not None else sapien.Pose()

    body = builder.create_link_builder()
    body.set_name(f"{name}_body")
    for part, half, center in body_boxes():
        body.add_box_collision(sapien.Pose(p=center), half)
        color = PANEL_COLOR if part.startswith("rail") else BODY_COLOR
        body.add_box_visual(sapien.Pose(p=center), half, material=material(color))
    panel = (FRONT_X - 0.001, 0.0, (PANEL_BOTTOM + OVEN_HEIGHT) / 2)
    body.add_box_visual(sapien.Pose(p=panel), (0.001, OVEN_WIDTH / 2 - 0.01, 0.06), material=material(PANEL_COLOR))
    for y in np.linspace(-0.2, 0.2, 5):  # SAPIEN cylinders lie along local x: out of the panel
        pose = sapien.Pose(p=[FRONT_X - 0.012, float(y), panel[2]])
        body.add_cylinder_visual(pose, 0.018, 0.01, material=material(HANDLE_COLOR, 0.6))

    door_parts = door_boxes()
    door = jointed_link(
        builder, body, f"{name}_door", "revolute", DOOR_LIMITS, HINGE, Z_TURN[0], DOOR_FRICTION, DOOR_DAMPING
    )
    density = box_density(door_parts, DOOR_MASS)
    add_handled_door(door, door_parts, density, qz(math.pi / 2), HANDLE_RADIUS, HANDLE_LENGTH, DOOR_COLOR, HANDLE_COLOR)
    window = sapien.Pose(p=[-DOOR_SIZE[0] / 2 - 0.0005, 0.0, 0.16])
    door.add_box_visual(window, (0.0005, 0.2, 0.09), material=material(WINDOW_COLOR))

    rack = jointed_link(
        builder, body, f"{name}_rack", "prismatic", RACK_LIMITS, RACK_CENTER, Z_TURN[1], RACK_FRICTION, RACK_DAMPING
    )
    add_boxes(rack, rack_boxes(), RACK_MASS, RACK_COLOR, visual_height=0.6)
    for x in np.linspace(-RACK_SIZE[0] / 2 + 0.01, RACK_SIZE[0] / 2 - 0.01, 8):  # the wire grid, visual
        wire = sapien.Pose(p=[float(x), 0.0, RACK_SIZE[2] / 2 - 0.002], q=qz(math.pi / 2))
        rack.add_cylinder_visual(wire, 0.003, RACK_SIZE[1] / 2, material=material(HANDLE_COLOR, 0.6))

    oven = builder.build(name=name, fix_root_link=True)
    restore_joint_friction(oven, {f"{name}_door_joint": DOOR_FRICTION, f"{name}_rack_joint": RACK_FRICTION})
    return oven


def build_tray(scene: ManiSkillScene, name: str = "tray") -> Actor:
    """The baking tray: a dynamic 21 x 30 cm, 5 mm floor with 1 x 1 cm rims, ``TRAY_MASS`` kg, friction 1."""
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(TRAY_FRICTION, TRAY_FRICTION, 0.0)
    boxes = tray_boxes()
    density = TRAY_MASS / sum(8 * float(np.prod(half)) for half, _ in boxes)
    for half, center in boxes:
        builder.add_box_collision(sapien.Pose(p=center), half, material=physics, density=density)
        builder.add_box_visual(sapien.Pose(p=center), half, material=material(TRAY_COLOR, 0.5))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 1.0])
    return builder.build(name=name)
