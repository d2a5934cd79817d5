"""RLBench's sliding-door cabinet (``slide_cabinet_open_and_place_cups``), built from boxes and cylinders as a
ManiSkill articulation. RLBench's model is missing (docs: RLBENCH_TASKS 4.11); the geometry is estimated here.

Cabinet frame: the origin is on the table under the centre of the cabinet's footprint, +x from the front into the
cabinet (at yaw 0 the doors face the robot), +y to the cabinet's left as the robot sees it (the ``left`` door's
side), +z up.

Estimate, and why it differs from RLBENCH_TASKS' guess (0.5 w x 0.25 d x 0.3 h):

- 0.60 wide x 0.26 deep x 0.30 tall. The cup (RLBench's stack_cups cup: 14 cm tall, 9.3 cm across its rim) is
  carried in gripped round its lower wall by a level hand, and the Franka hand is 20.5 cm across its closing
  fingers. The hand's body starts 3.75 cm behind the TCP, so with the cup wholly behind the doors the hand's front
  passes the door plane: the opened half must leave a gap of about 24 cm, which needs halves about 0.29 m wide
  (the door travels 0.25 m; its handle must stop short of the other door). 0.5 m would leave about 20 cm, less
  than the hand;
- the interior floor is a 5 cm plinth's top (``FLOOR_TOP``): a cabinet stands on a base, and the level hand that
  carries the cup in then stays 12 cm above the table, clear of it with its wrist;
- the 23.8 cm tall interior leaves 8 cm above a cup lifted 2 cm off the floor;
- reach: at the task's nominal pose (centre at x 0.16, doors facing the robot) the handle bars' centres are 17 cm
  up and about 0.52 m from the xArm7's base, the end of either 0.24 m slide 0.45 m, and the cup's place in either
  half (1 cm behind the cabinet's centre, 17 cm off its middle) 0.62 m: all within the level hand's ~0.8 m. The
  depth (21 cm of interior behind the doors) holds the cup (9.3 cm) with room to spare and keeps its place near.

Parts:

- Root link ``cabinet_body`` (fixed): the plinth (z 0 to ``FLOOR_TOP``), a 12 mm top panel, two side walls and a
  back wall, all 12 mm; the front is open between the side walls, from the floor to the top panel. Two visual
  rails on the floor and under the top mark the two door tracks.
- Prismatic links ``cabinet_door_left`` / ``cabinet_door_right`` (joints ``left_joint`` / ``right_joint``, as in
  RLBench): 12 mm plates inside the front, each covering its half of the opening and 1 cm past the middle, on two
  tracks 3 mm apart (the right door in front). Each slides towards the other half: the left door's joint moves
  along the cabinet's -y, the right door's along +y (SAPIEN's prismatic joints move along their frame's x axis:
  the joint frames are the cabinet frame turned by -90 / +90 degrees about z), within [0, ``DOOR_TRAVEL``]; at
  q the door uncovers a gap q wide at its own half's outer side wall. They start at 0 (closed).
- Handles: a vertical round bar (1.6 cm across, 10 cm long) on two standoffs near each door's outer edge, both
  bars ``HANDLE_OUT`` in front of the front track (the back door's standoffs are longer), so that the fingers
  round either bar stay in front of both doors. At full travel the back door's standoffs stop 8 mm short of the
  front door's edge and the front door's edge 8 mm short of them.

Link frames: each door's at its plate's centre with the door closed, axes parallel to the cabinet frame.
Collisions between the body and the doors are filtered by PhysX (parent and child links); the doors run on tracks
that do not overlap, and damping and joint friction stop them coasting.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.articulation import Articulation

from manilong_ms.assets.appliance import add_handled_door, jointed_link, material, restore_joint_friction
from manilong_ms.assets.primitives import UPRIGHT

DOOR_NAMES = ("left", "right")
DOOR_SIDE = (1.0, -1.0)
"""The cabinet-frame y sign of each door's half (the variation's order: left, right)."""

CABINET_WIDTH = 0.60
CABINET_DEPTH = 0.26
CABINET_HEIGHT = 0.30
WALL = 0.012
FLOOR_TOP = 0.05  # the plinth's top: the interior's floor
CEILING = CABINET_HEIGHT - WALL  # the top panel's underside
FRONT_X = -CABINET_DEPTH / 2
"""Cabinet-frame x of the body's front edge (the open front)."""
INNER_HALF_WIDTH = CABINET_WIDTH / 2 - WALL  # 0.288: each half of the opening

DOOR_THICKNESS = 0.012
DOOR_GAP = 0.003  # the front track's plate this far behind the front edge, the back track's this far behind it
DOOR_OVERLAP = 0.01  # each door covers its half and this much of the other
DOOR_CLEARANCE = 0.002  # above the floor and below the top panel
DOOR_TRAVEL = 0.25
DOOR_LIMITS = (0.0, DOOR_TRAVEL)
DOOR_MASS = 0.4
DOOR_FRICTION = 0.05
DOOR_DAMPING = 1.0  # N s / m
TRACK_X = (FRONT_X + 2 * DOOR_GAP + 1.5 * DOOR_THICKNESS, FRONT_X + DOOR_GAP + DOOR_THICKNESS / 2)
"""Cabinet-frame x of each door plate's mid-plane: left door on the back track, right door on the front one."""
INTERIOR_FRONT = FRONT_X + 3 * DOOR_GAP + 2 * DOOR_THICKNESS
"""Cabinet-frame x of the interior's front: just behind the back track (-0.097)."""
INTERIOR_BACK = CABINET_DEPTH / 2 - WALL
DOOR_WIDTH = INNER_HALF_WIDTH + DOOR_OVERLAP
DOOR_HEIGHT = CEILING - FLOOR_TOP - 2 * DOOR_CLEARANCE
DOOR_CENTER_Z = (FLOOR_TOP + CEILING) / 2

HANDLE_RADIUS = 0.008
HANDLE_LENGTH = 0.10
HANDLE_Z = 0.17  # the bar's centre above the table
HANDLE_Y = 0.274  # the bar's axis from the cabinet's middle (1.4 cm inside the door's outer edge)
HANDLE_OUT = 0.04  # the bars' axes in front of the front track's plate
HANDLE_X = TRACK_X[1] - DOOR_THICKNESS / 2 - HANDLE_OUT
"""Cabinet-frame x of both handle bars' axes (-0.167)."""
STANDOFF_HALF = 0.006  # half the standoffs' width and height
STANDOFF_DZ = 0.04  # the standoffs this far above and below the bar's centre
HANDLE_FRICTION = 1.0

BODY_COLOR = (0.93, 0.92, 0.88)
DOOR_COLOR = (0.62, 0.47, 0.32)
HANDLE_COLOR = (0.7, 0.7, 0.72)
RAIL_COLOR = (0.55, 0.55, 0.57)

Box = tuple[str, tuple[float, float, float], tuple[float, float, float]]


def _qz(angle: float) -> list[float]:
    return [math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)]


def body_boxes() -> list[Box]:
    """(part, half size, centre in the cabinet frame) of the fixed body's boxes."""
    d, w = CABINET_DEPTH / 2, CABINET_WIDTH / 2
    wall_h = (CEILING - FLOOR_TOP) / 2
    wall_z = (CEILING + FLOOR_TOP) / 2
    return [
        ("plinth", (d, w, FLOOR_TOP / 2), (0.0, 0.0, FLOOR_TOP / 2)),
        ("top", (d, w, WALL / 2), (0.0, 0.0, CEILING + WALL / 2)),
        ("left", (d, WALL / 2, wall_h), (0.0, w - WALL / 2, wall_z)),
        ("right", (d, WALL / 2, wall_h), (0.0, -w + WALL / 2, wall_z)),
        ("back", (WALL / 2, INNER_HALF_WIDTH, wall_h), (d - WALL / 2, 0.0, wall_z)),
    ]


def door_center(k: int) -> np.ndarray:
    """Centre of door ``k`` (0 left, 1 right)'s plate in the cabinet frame, the door closed."""
    return np.array([TRACK_X[k], DOOR_SIDE[k] * (INNER_HALF_WIDTH - DOOR_OVERLAP) / 2, DOOR_CENTER_Z])


def door_axis(k: int) -> np.ndarray:
    """The cabinet-frame direction door ``k`` moves in as its joint opens: towards the other half."""
    return np.array([0.0, -DOOR_SIDE[k], 0.0])


def handle_in_door(k: int) -> np.ndarray:
    """Centre of door ``k``'s handle bar in its link frame."""
    return np.array([HANDLE_X, DOOR_SIDE[k] * HANDLE_Y, HANDLE_Z]) - door_center(k)


def handle_position(k: int, opening: float = 0.0) -> np.ndarray:
    """Centre of door ``k``'s handle bar in the cabinet frame, the door slid open by ``opening``."""
    return door_center(k) + handle_in_door(k) + opening * door_axis(k)


def door_boxes(k: int) -> list[Box]:
    """(part, half size, centre in the door link frame) of door ``k``'s plate, standoffs and a box round its bar."""
    handle = handle_in_door(k)
    face = -DOOR_THICKNESS / 2  # the plate's front face
    standoff_len = face - handle[0]
    boxes = [("plate", (DOOR_THICKNESS / 2, DOOR_WIDTH / 2, DOOR_HEIGHT / 2), (0.0, 0.0, 0.0))]
    for sign in (1, -1):
        center = (face - standoff_len / 2, handle[1], handle[2] + sign * STANDOFF_DZ)
        boxes.append(("standoff", (standoff_len / 2, STANDOFF_HALF, STANDOFF_HALF), center))
    boxes.append(("handle", (HANDLE_RADIUS, HANDLE_RADIUS, HANDLE_LENGTH / 2), tuple(handle)))
    return boxes


def half_interior(k: int) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) corners in the cabinet frame of the interior's half behind door ``k``: behind the back track,
    between the middle and that half's side wall, from the floor to the top panel."""
    lo = np.array([INTERIOR_FRONT, 0.0, FLOOR_TOP])
    hi = np.array([INTERIOR_BACK, INNER_HALF_WIDTH, CEILING])
    if DOOR_SIDE[k] < 0:
        lo[1], hi[1] = -INNER_HALF_WIDTH, 0.0
    return lo, hi


def gap(k: int, opening: float) -> tuple[float, float]:
    """The cabinet-frame y range of the opening door ``k`` leaves in its half when slid open by ``opening``."""
    edge = DOOR_SIDE[k] * (INNER_HALF_WIDTH - opening)
    wall = DOOR_SIDE[k] * INNER_HALF_WIDTH
    return (min(edge, wall), max(edge, wall))


def build_sliding_cabinet(
    scene: ManiSkillScene, name: str = "cabinet", initial_pose: sapien.Pose | None = None
) -> Articulation:
    """Builds the cabinet in every sub-scene: a fixed-root articulation whose root pose can be set per env
    (``set_pose`` with batched poses, CPU and GPU), with two passive sliding doors."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = initial_pose if initial_pose is not None else sapien.Pose()

    body = builder.create_link_builder()
    body.set_name(f"{name}_body")
    for _, half, center in body_boxes():
        body.add_box_collision(sapien.Pose(p=center), half)
        body.add_box_visual(sapien.Pose(p=center), half, material=material(BODY_COLOR))
    for x in TRACK_X:  # the tracks, visual: a thin rail on the floor and one under the top panel per door
        for z in (FLOOR_TOP + 0.001, CEILING - 0.001):
            rail = sapien.Pose(p=[x, 0.0, z])
            body.add_box_visual(rail, (0.003, INNER_HALF_WIDTH, 0.001), material=material(RAIL_COLOR, 0.5))

    for k, label in enumerate(DOOR_NAMES):
        parts = door_boxes(k)
        volume = sum(8 * math.prod(half) for part, half, _ in parts if part != "handle")
        volume += math.pi * HANDLE_RADIUS**2 * HANDLE_LENGTH
        turn = -DOOR_SIDE[k] * math.pi / 2  # the joint frame's x axis onto the opening direction
        door = jointed_link(
            builder,
            body,
            f"{name}_door_{label}",
            "prismatic",
            DOOR_LIMITS,
            door_center(k),
            turn,
            DOOR_FRICTION,
            DOOR_DAMPING,
            f"{label}_joint",
        )
        # a vertical round bar (SAPIEN cylinders lie along local x, turned onto z); the plates slide freely
        density = DOOR_MASS / volume
        add_handled_door(
            door,
            parts,
            density,
            UPRIGHT,
            HANDLE_RADIUS,
            HANDLE_LENGTH,
            DOOR_COLOR,
            HANDLE_COLOR,
            HANDLE_FRICTION,
            False,
        )

    cabinet = builder.build(name=name, fix_root_link=True)
    restore_joint_friction(cabinet, DOOR_FRICTION)
    return cabinet
