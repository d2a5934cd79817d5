"""RLBench's chest of drawers (``drawer_frame`` in open_drawer / put_item_in_drawer / take_item_out_of_drawer),
built from primitives as a ManiSkill articulation.

Chest frame: the origin is on the table under the shell's centre, +x across the chest (drawer width), +y out
of the drawer fronts (the pull direction), +z up. At yaw 0 this is RLBench's task frame, whose drawers face +y.

- Root link (fixed): the shell, a 0.375 m cube of five 7.5 mm plates (open front) centred 0.2775 m above the
  table on four legs. The side plates are centred on the cube's faces, so the opening is exactly one drawer
  (0.3675 m) wide, as in RLBench.
- Three prismatic links ``drawer_{bottom,middle,top}``: open boxes 0.118 tall x 0.3675 wide x 0.356 deep,
  7 mm walls, 0.34 kg, each with a bar handle (1.5 cm x 7.5 cm cylinder on two standoffs). Joints
  ``drawer_joint_*`` slide along chest +y within [0, 0.30] m; they start at 0 (closed).

Drawer link frames sit at the centre of each drawer's box, axes parallel to the chest frame. Collisions between
the shell and the drawers are filtered by PhysX (parent and child links of an articulation), and neighbouring
drawers are 2 mm apart, so the drawers slide freely; joint damping and friction stop them coasting.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.articulation import Articulation

DRAWER_NAMES = ("bottom", "middle", "top")

SHELL_SIZE = 0.375
SHELL_PLATE = 0.0075
SHELL_CENTER_Z = 0.2775
LEG_RADIUS = 0.0075
LEG_LENGTH = 0.093
LEG_INSET = 0.015  # leg axes this far inside the shell's outer corners

DRAWER_HEIGHT = 0.118
DRAWER_WIDTH = 0.3675
DRAWER_DEPTH = 0.356
DRAWER_WALL = 0.007
DRAWER_MASS = 0.34
DRAWER_FRONT_Y = 0.189  # front face, 1.5 mm proud of the shell's front edge
DRAWER_CENTER_Y = DRAWER_FRONT_Y - DRAWER_DEPTH / 2
DRAWER_CENTER_Z = (0.1589, 0.2789, 0.399)  # RLBench drawer_{bottom,middle,top}
JOINT_Z = (0.123, 0.2416, 0.3631)  # RLBench drawer_joint_{bottom,middle,top}
JOINT_Y = 0.0018
JOINT_LIMITS = (0.0, 0.30)
JOINT_DAMPING = 1.0  # N s / m
JOINT_FRICTION = 0.05

HANDLE_RADIUS = 0.0075
HANDLE_LENGTH = 0.075
HANDLE_STANDOFF = (0.0075, 0.012, 0.0075)  # x, y (clearance from the front), z
HANDLE_DZ = 0.0044  # bar axis above the drawer's centre (RLBench waypoint_anchor_*)
HANDLE_FRICTION = 1.0
HANDLE_IN_DRAWER = (0.0, DRAWER_DEPTH / 2 + HANDLE_STANDOFF[1] + HANDLE_RADIUS, HANDLE_DZ)
"""Centre of the handle bar in its drawer's link frame (the same for the three drawers)."""
HANDLE_POSITIONS = tuple((0.0, DRAWER_CENTER_Y + HANDLE_IN_DRAWER[1], z + HANDLE_DZ) for z in DRAWER_CENTER_Z)
"""Handle bar centres in the chest frame with every drawer closed."""

SHELL_COLOR = (0.72, 0.624, 0.48)
DRAWER_COLOR = (0.86, 0.812, 0.74)
HANDLE_COLOR = (0.7, 0.7, 0.7)
STANDOFF_COLOR = (0.85, 0.85, 0.85)
LEG_COLOR = (0.8, 0.8, 0.8)


def shell_boxes() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(half size, centre) of the shell's five plates in the chest frame."""
    s, t, zc = SHELL_SIZE / 2, SHELL_PLATE / 2, SHELL_CENTER_Z
    return [
        ((s, s, t), (0.0, 0.0, zc - s)),  # bottom
        ((s, s, t), (0.0, 0.0, zc + s)),  # top
        ((t, s, s), (-s, 0.0, zc)),  # sides
        ((t, s, s), (s, 0.0, zc)),
        ((s, t, s), (0.0, -s, zc)),  # back
    ]


def drawer_boxes() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(half size, centre) of a drawer's five walls in the drawer link frame."""
    w, d, h, t = DRAWER_WIDTH / 2, DRAWER_DEPTH / 2, DRAWER_HEIGHT / 2, DRAWER_WALL / 2
    return [
        ((w, d, t), (0.0, 0.0, -h + t)),  # bottom
        ((t, d, h), (-w + t, 0.0, 0.0)),  # sides
        ((t, d, h), (w - t, 0.0, 0.0)),
        ((w - 2 * t, t, h), (0.0, d - t, 0.0)),  # front and back, between the sides
        ((w - 2 * t, t, h), (0.0, -d + t, 0.0)),
    ]


def handle_box() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(half size, centre) of a box around a handle's bar and standoffs in the drawer link frame."""
    depth = HANDLE_STANDOFF[1] + 2 * HANDLE_RADIUS
    return (HANDLE_LENGTH / 2, depth / 2, HANDLE_RADIUS), (0.0, DRAWER_DEPTH / 2 + depth / 2, HANDLE_DZ)


def leg_positions() -> list[tuple[float, float]]:
    """(x, y) of the four legs' axes in the chest frame."""
    c = SHELL_SIZE / 2 - LEG_INSET
    return [(sx * c, sy * c) for sx in (-1, 1) for sy in (-1, 1)]


def drawer_interior() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(half size, centre) of a drawer's empty inside, up to its rim, in the drawer link frame."""
    w, d, h = DRAWER_WIDTH / 2 - DRAWER_WALL, DRAWER_DEPTH / 2 - DRAWER_WALL, DRAWER_HEIGHT / 2 - DRAWER_WALL / 2
    return (w, d, h), (0.0, 0.0, DRAWER_WALL / 2)


def drawer_center(index: int, opening: float = 0.0) -> np.ndarray:
    """Centre of drawer ``index`` (0 bottom, 1 middle, 2 top) in the chest frame, pulled out by ``opening``."""
    return np.array([0.0, DRAWER_CENTER_Y + opening, DRAWER_CENTER_Z[index]])


def handle_position(index: int, opening: float = 0.0) -> np.ndarray:
    """Centre of the handle bar of drawer ``index`` in the chest frame, pulled out by ``opening``."""
    return drawer_center(index, opening) + HANDLE_IN_DRAWER


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def _add_box(builder, half_size, center, color, density: float = 1000.0, material=None) -> None:
    pose = sapien.Pose(p=center)
    builder.add_box_collision(pose, half_size, material=material, density=density)
    builder.add_box_visual(pose, half_size, material=_material(color))


def _drawer_density() -> float:
    walls = sum(8 * math.prod(half) for half, _ in drawer_boxes())
    standoffs = 2 * math.prod(HANDLE_STANDOFF)
    bar = math.pi * HANDLE_RADIUS**2 * HANDLE_LENGTH
    return DRAWER_MASS / (walls + standoffs + bar)


def build_drawer_chest(
    scene: ManiSkillScene, name: str = "drawer_chest", initial_pose: sapien.Pose | None = None
) -> Articulation:
    """Builds the chest in every sub-scene: a fixed-root articulation whose root pose can be set per env
    (``set_pose`` with batched poses, CPU and GPU) and whose three drawer joints are passive."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = initial_pose if initial_pose is not None else sapien.Pose()

    shell = builder.create_link_builder()
    shell.set_name("shell")
    for half, center in shell_boxes():
        _add_box(shell, half, center, SHELL_COLOR)
    upright = [math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4), 0.0]  # turns a cylinder's x axis onto z
    for xy in leg_positions():
        pose = sapien.Pose(p=[*xy, LEG_LENGTH / 2], q=upright)
        shell.add_cylinder_collision(pose, LEG_RADIUS, LEG_LENGTH / 2)
        shell.add_cylinder_visual(pose, LEG_RADIUS, LEG_LENGTH / 2, material=_material(LEG_COLOR))

    density = _drawer_density()
    grip = sapien.physx.PhysxMaterial(HANDLE_FRICTION, HANDLE_FRICTION, 0.0)
    # the prismatic joint slides along its frame's x axis: turn that axis onto chest +y
    to_y = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    for k, label in enumerate(DRAWER_NAMES):
        drawer = builder.create_link_builder(shell)
        drawer.set_name(f"drawer_{label}")
        drawer.set_joint_name(f"drawer_joint_{label}")
        center = drawer_center(k)
        drawer.set_joint_properties(
            "prismatic",
            limits=[JOINT_LIMITS],
            pose_in_parent=sapien.Pose(p=[0.0, JOINT_Y, JOINT_Z[k]], q=to_y),
            pose_in_child=sapien.Pose(p=[0.0, JOINT_Y - center[1], JOINT_Z[k] - center[2]], q=to_y),
            friction=JOINT_FRICTION,
            damping=JOINT_DAMPING,
        )
        for half, box_center in drawer_boxes():
            _add_box(drawer, half, box_center, DRAWER_COLOR, density)
        standoff_half = [v / 2 for v in HANDLE_STANDOFF]
        for sx in (-1, 1):
            standoff_x = sx * (HANDLE_LENGTH - HANDLE_STANDOFF[0]) / 2
            standoff_center = (standoff_x, DRAWER_DEPTH / 2 + standoff_half[1], HANDLE_DZ)
            _add_box(drawer, standoff_half, standoff_center, STANDOFF_COLOR, density, grip)
        bar = sapien.Pose(p=HANDLE_IN_DRAWER)  # SAPIEN cylinders lie along local x, as the bar does
        drawer.add_cylinder_collision(bar, HANDLE_RADIUS, HANDLE_LENGTH / 2, material=grip, density=density)
        drawer.add_cylinder_visual(bar, HANDLE_RADIUS, HANDLE_LENGTH / 2, material=_material(HANDLE_COLOR))

    chest = builder.build(name=name, fix_root_link=True)
    for joint in chest.active_joints:
        # ManiSkill's builder drops the recorded friction; damping it applies as a zero-stiffness drive
        joint.set_friction(JOINT_FRICTION)
    return chest
