"""A two-handle bridge faucet for ``turn_tap``, built from primitives as a ManiSkill articulation.

RLBench's model of this task is missing; the dimensions follow the task spec's estimates (a column with an arched
spout about 30 cm tall, two cross-shaped handles about 6 cm across on the left and right turning about horizontal
axes).

Tap frame: the origin is on the table under the column's axis, +x points into the tap from the handles' front
(the handles face -x), +y to the tap's left (as seen from the front), +z up.

- Root link ``tap_body`` (fixed): a round foot, a 30 cm column 4 cm across, an arched spout of capsules leaning
  forward over the handles, a horizontal bridge along y at the handles' height and two valve bodies (cylinders
  along x) at its ends.
- Two revolute links ``{left,right}_handle``: a hub on the valve's axis with a cross of two 6 x 0.8 x 0.8 cm bars
  (four 3 cm spokes) at its front end and a coloured cap (red left, blue right, as hot and cold taps). The
  joints ``{left,right}_joint`` turn about the tap's x axis within +-pi and start at 0, spokes pointing up, down,
  left and right. Joint damping and friction hold a handle where it is left.

Handle link frames sit at the centre of the cross, axes parallel to the tap frame at q = 0, so the joint axis is
the link's x axis. Between the back of the spokes and the valve body's front face there is a 12 mm gap that the
fingertips (reaching 9.25 mm beyond the TCP) use when pinching a spoke with the TCP at the spoke's centre.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.articulation import Articulation

from manilong_ms.assets.primitives import UPRIGHT

HANDLE_NAMES = ("left", "right")

FOOT_RADIUS = 0.04
FOOT_HEIGHT = 0.01
COLUMN_RADIUS = 0.02
COLUMN_HEIGHT = 0.30
SPOUT_RADIUS = 0.011  # of the spout's capsules
SPOUT_BEND = 0.06  # radius of the spout's half-circle arch, from the column's top forward (-x)
SPOUT_SEGMENTS = 8
NOZZLE_LENGTH = 0.025  # straight drop at the spout's end

HANDLE_Z = 0.18  # the handles' axes above the table
HANDLE_Y = 0.085  # the handles' axes either side of the column
BRIDGE_RADIUS = 0.013
VALVE_RADIUS = 0.016
VALVE_X = (-0.030, 0.016)  # front and back faces of the valve bodies

HUB_RADIUS = 0.008
HUB_X = (-0.052, VALVE_X[0])  # the hub runs from 2 mm in front of the spokes back to the valve
SPOKE_X = -0.046  # centre of the spokes' 8 mm depth; the handle link's origin
SPOKE_LENGTH = 0.03  # from the axis to a spoke's end: the cross is 6 cm across
SPOKE_HALF = 0.004  # half the spokes' square cross-section
HANDLE_MASS = 0.05
HANDLE_FRICTION = 1.0
JOINT_LIMITS = (-math.pi, math.pi)
JOINT_DAMPING = 0.05  # N m s / rad
JOINT_FRICTION = 0.05

CHROME = (0.78, 0.79, 0.82)
CAP_COLORS = ((0.85, 0.1, 0.1), (0.1, 0.25, 0.85))  # left (hot), right (cold)


def handle_axis_points() -> list[np.ndarray]:
    """The handle link origins (cross centres on the joint axes) in the tap frame: left, right."""
    return [np.array([SPOKE_X, side * HANDLE_Y, HANDLE_Z]) for side in (1, -1)]


def spoke_directions() -> np.ndarray:
    """(4, 3) unit directions of the four spokes in the handle link frame: up, left, down, right."""
    return np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])


def spout_path() -> np.ndarray:
    """(SPOUT_SEGMENTS + 2, 3) points of the spout's centre line in the tap frame: the half-circle arch from the
    column's top forward to its front end, then the nozzle's drop."""
    t = np.linspace(0.0, math.pi, SPOUT_SEGMENTS + 1)
    arch = np.stack([-SPOUT_BEND * (1 - np.cos(t)), np.zeros_like(t), COLUMN_HEIGHT + SPOUT_BEND * np.sin(t)], 1)
    return np.vstack([arch, arch[-1] - [0.0, 0.0, NOZZLE_LENGTH]])


def body_boxes() -> list[tuple[tuple[float, float, float], sapien.Pose]]:
    """(half size, pose in the tap frame) of boxes around the fixed body's parts, one per spout capsule (for the
    motion planner)."""
    valve_half = ((VALVE_X[1] - VALVE_X[0]) / 2, VALVE_RADIUS, VALVE_RADIUS)
    valve_x = sum(VALVE_X) / 2
    boxes = [
        ((FOOT_RADIUS, FOOT_RADIUS, FOOT_HEIGHT / 2), sapien.Pose(p=[0.0, 0.0, FOOT_HEIGHT / 2])),
        ((COLUMN_RADIUS, COLUMN_RADIUS, COLUMN_HEIGHT / 2), sapien.Pose(p=[0.0, 0.0, COLUMN_HEIGHT / 2])),
        ((BRIDGE_RADIUS, HANDLE_Y, BRIDGE_RADIUS), sapien.Pose(p=[0.0, 0.0, HANDLE_Z])),
        (valve_half, sapien.Pose(p=[valve_x, HANDLE_Y, HANDLE_Z])),
        (valve_half, sapien.Pose(p=[valve_x, -HANDLE_Y, HANDLE_Z])),
    ]
    path = spout_path()
    for p0, p1 in zip(path[:-1], path[1:], strict=True):
        pose, half_length = _segment_pose(p0, p1)
        boxes.append(((half_length + SPOUT_RADIUS, SPOUT_RADIUS, SPOUT_RADIUS), pose))
    return boxes


def handle_box() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(half size, centre) of a box around a handle (cross and hub) in the handle link frame."""
    half_depth = (HUB_X[1] - HUB_X[0]) / 2
    return (half_depth, SPOKE_LENGTH, SPOKE_LENGTH), (HUB_X[0] + half_depth - SPOKE_X, 0.0, 0.0)


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0], metallic=0.6, roughness=0.3)


def _segment_pose(p0: np.ndarray, p1: np.ndarray) -> tuple[sapien.Pose, float]:
    """The pose of a capsule (SAPIEN capsules lie along local x) from ``p0`` to ``p1`` in the x-z plane, and its
    half length."""
    d = p1 - p0
    beta = math.atan2(-d[2], d[0])  # about y, turning x onto d
    return sapien.Pose(p=(p0 + p1) / 2, q=[math.cos(beta / 2), 0.0, math.sin(beta / 2), 0.0]), float(
        np.linalg.norm(d) / 2
    )


def _handle_density() -> float:
    bars = 2 * (2 * SPOKE_LENGTH) * (2 * SPOKE_HALF) ** 2
    hub = math.pi * HUB_RADIUS**2 * (HUB_X[1] - HUB_X[0])
    return HANDLE_MASS / (bars + hub)


def build_tap(scene: ManiSkillScene, name: str = "tap", initial_pose: sapien.Pose | None = None) -> Articulation:
    """Builds the tap in every sub-scene: a fixed-root articulation whose root pose can be set per env (``set_pose``
    with batched poses, CPU and GPU) and whose two handle joints are passive."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = initial_pose if initial_pose is not None else sapien.Pose()
    chrome = _material(CHROME)

    body = builder.create_link_builder()
    body.set_name("tap_body")
    for radius, z0, z1 in ((FOOT_RADIUS, 0.0, FOOT_HEIGHT), (COLUMN_RADIUS, 0.0, COLUMN_HEIGHT)):
        pose = sapien.Pose(p=[0.0, 0.0, (z0 + z1) / 2], q=UPRIGHT)
        body.add_cylinder_collision(pose, radius, (z1 - z0) / 2)
        body.add_cylinder_visual(pose, radius, (z1 - z0) / 2, material=chrome)
    path = spout_path()
    for p0, p1 in zip(path[:-1], path[1:], strict=True):
        pose, half_length = _segment_pose(p0, p1)
        body.add_capsule_collision(pose, SPOUT_RADIUS, half_length)
        body.add_capsule_visual(pose, SPOUT_RADIUS, half_length, material=chrome)
    along_y = sapien.Pose(p=[0.0, 0.0, HANDLE_Z], q=[math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    body.add_cylinder_collision(along_y, BRIDGE_RADIUS, HANDLE_Y)
    body.add_cylinder_visual(along_y, BRIDGE_RADIUS, HANDLE_Y, material=chrome)
    valve_half = (VALVE_X[1] - VALVE_X[0]) / 2
    for side in (1, -1):
        pose = sapien.Pose(p=[sum(VALVE_X) / 2, side * HANDLE_Y, HANDLE_Z])
        body.add_cylinder_collision(pose, VALVE_RADIUS, valve_half)
        body.add_cylinder_visual(pose, VALVE_RADIUS, valve_half, material=chrome)

    density = _handle_density()
    grip = sapien.physx.PhysxMaterial(HANDLE_FRICTION, HANDLE_FRICTION, 0.0)
    hub_half = (HUB_X[1] - HUB_X[0]) / 2
    hub = sapien.Pose(p=[HUB_X[0] + hub_half - SPOKE_X, 0.0, 0.0])
    cap = sapien.Pose(p=[HUB_X[0] - SPOKE_X - 0.001, 0.0, 0.0])
    bars = ((SPOKE_HALF, SPOKE_HALF, SPOKE_LENGTH), (SPOKE_HALF, SPOKE_LENGTH, SPOKE_HALF))
    for label, center, cap_color in zip(HANDLE_NAMES, handle_axis_points(), CAP_COLORS, strict=True):
        handle = builder.create_link_builder(body)
        handle.set_name(f"{label}_handle")
        handle.set_joint_name(f"{label}_joint")
        # the revolute joint turns about its frame's x axis, which is the tap's x axis here
        handle.set_joint_properties(
            "revolute",
            limits=[JOINT_LIMITS],
            pose_in_parent=sapien.Pose(p=center),
            pose_in_child=sapien.Pose(),
            friction=JOINT_FRICTION,
            damping=JOINT_DAMPING,
        )
        for half in bars:
            handle.add_box_collision(sapien.Pose(), half, material=grip, density=density)
            handle.add_box_visual(sapien.Pose(), half, material=chrome)
        handle.add_cylinder_collision(hub, HUB_RADIUS, hub_half, material=grip, density=density)
        handle.add_cylinder_visual(hub, HUB_RADIUS, hub_half, material=chrome)
        handle.add_cylinder_visual(cap, HUB_RADIUS + 0.0005, 0.0015, material=_material(cap_color))

    tap = builder.build(name=name, fix_root_link=True)
    for joint in tap.active_joints:
        # ManiSkill's builder drops the recorded friction; damping it applies as a zero-stiffness drive
        joint.set_friction(JOINT_FRICTION)
    return tap
