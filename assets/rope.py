"""An 18-link rope for ``straighten_rope``, built as one SAPIEN articulation (RLBench's rope: ``tail``,
``Cylinder1..16``, ``head``, 2 cm links on a 2.26 cm pitch joined by spherical joints).

SAPIEN has no spherical joint, so each of RLBench's 17 joints is two revolute joints through a shapeless 2 g
``knot`` link: about the segment's z axis (bending in the table's plane), then about its y axis (bending out of
it). The articulation's root is the tail and floats, so ``set_root_pose`` plus ``set_qpos`` lays the whole rope
down in one call, per env, on the CPU and the GPU alike.

Segments are 2 x 1 x 1 cm boxes along their local x, not RLBench's capsules: capsules roll when dragged sideways
and the rope kinks (PLATFORM_NOTES: up to 57 rad/s), boxes slide. Their frames sit at their centres, x
from the tail towards the head. A knot makes neighbouring segments grandparent and grandchild, which PhysX does
not filter, so neighbours share a group-2 collision bit (segment i has bits i and i + 1): only they pass through
each other at a bend; every other pair of segments collides (the rope cannot cross itself).

Rope frame of a layout (``chain_poses``): the tail's centre at the origin, the tail pointing along +x.
"""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.articulation import Articulation

NUM_SEGMENTS = 18
SEGMENT_HALF = (0.01, 0.005, 0.005)
PITCH = 0.0226  # centre to centre, RLBench's
LENGTH = (NUM_SEGMENTS - 1) * PITCH  # tail centre to head centre when straight, 0.384 m
SEGMENT_MASS = 0.02
KNOT_MASS = 0.002
KNOT_INERTIA = 3e-6  # kg m^2, numerical (a 2 g bead's is 1e-8): at 1e-7 a fast kink at a dragged end blew up (NaN)
FRICTION = 0.6  # segment on table and on the fingers
BEND_LIMIT = 2.5  # rad, each revolute joint
JOINT_DAMPING = 1e-3  # N m s / rad; 2e-4 blew up one drag in 100
JOINT_FRICTION = 2e-4  # N m: a rope left alone stays as it lies
SOLVER_POSITION_ITERATIONS = 32  # PhysX's default 15 blew up one drag in 100 (with the damping above, none)
SEGMENT_NAMES = ("rope_tail", *(f"rope_{i:02d}" for i in range(1, NUM_SEGMENTS - 1)), "rope_head")
HEAD_COLOR = (0.85, 0.1, 0.1)
BODY_COLOR = (1.0, 0.55, 0.6)
_X_TO_Z = [math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4), 0.0]  # joint frame x onto the segment's z
_X_TO_Y = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]  # joint frame x onto the segment's y


def build_rope(scene: ManiSkillScene, name: str = "rope") -> Articulation:
    """Builds the rope in every sub-scene: a free-root articulation of ``NUM_SEGMENTS`` box segments and the knots
    between them, 2 (NUM_SEGMENTS - 1) revolute joints, z then y at each knot (qpos order: z0, y0, z1, y1, ...)."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, SEGMENT_HALF[2]])
    grip = sapien.physx.PhysxMaterial(FRICTION, FRICTION, 0.0)
    density = SEGMENT_MASS / (8 * math.prod(SEGMENT_HALF))
    parent = None
    for i, segment_name in enumerate(SEGMENT_NAMES):
        if parent is not None:
            knot = builder.create_link_builder(parent)
            knot.set_name(f"{name}_knot_{i - 1:02d}")
            knot.set_joint_name(f"{name}_bend_z_{i - 1:02d}")
            knot.set_joint_properties(
                "revolute",
                limits=[(-BEND_LIMIT, BEND_LIMIT)],
                pose_in_parent=sapien.Pose([PITCH / 2, 0.0, 0.0], _X_TO_Z),
                pose_in_child=sapien.Pose(q=_X_TO_Z),
                damping=JOINT_DAMPING,
            )
            knot.set_mass_and_inertia(KNOT_MASS, sapien.Pose(), [KNOT_INERTIA] * 3)
            parent = knot
        link = builder.create_link_builder(parent)
        link.set_name(segment_name)
        if i > 0:
            link.set_joint_name(f"{name}_bend_y_{i - 1:02d}")
            link.set_joint_properties(
                "revolute",
                limits=[(-BEND_LIMIT, BEND_LIMIT)],
                pose_in_parent=sapien.Pose(q=_X_TO_Y),
                pose_in_child=sapien.Pose([-PITCH / 2, 0.0, 0.0], _X_TO_Y),
                damping=JOINT_DAMPING,
            )
        link.collision_groups[2] |= (1 << i) | (1 << (i + 1))
        color = HEAD_COLOR if segment_name == SEGMENT_NAMES[-1] else BODY_COLOR
        link.add_box_collision(half_size=SEGMENT_HALF, material=grip, density=density)
        link.add_box_visual(half_size=SEGMENT_HALF, material=sapien.render.RenderMaterial(base_color=[*color, 1.0]))
        parent = link
    rope = builder.build(name=name, fix_root_link=False)
    for joint in rope.active_joints:
        # ManiSkill's builder drops the recorded friction; damping it applies as a zero-stiffness drive
        joint.set_friction(JOINT_FRICTION)
    for art in rope._objs:
        art.set_solver_position_iterations(SOLVER_POSITION_ITERATIONS)
    return rope


def segments(rope: Articulation) -> list:
    """The rope's segment links, tail first (the knots left out)."""
    return [rope.links_map[n] for n in SEGMENT_NAMES]


def chain_poses(bends: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Centres (..., NUM_SEGMENTS, 2) and yaws (..., NUM_SEGMENTS) of the segments of a rope lying flat in its
    rope frame with in-plane bends ``bends`` (..., NUM_SEGMENTS - 1) at the knots (the z joints' positions)."""
    yaw = torch.cat([torch.zeros_like(bends[..., :1]), torch.cumsum(bends, -1)], -1)
    # a knot sits half a pitch along each of its two segments
    half = 0.5 * PITCH * torch.stack([torch.cos(yaw), torch.sin(yaw)], -1)
    steps = half[..., :-1, :] + half[..., 1:, :]
    centres = torch.cat([torch.zeros_like(steps[..., :1, :]), torch.cumsum(steps, -2)], -2)
    return centres, yaw


def flat_qpos(bends: torch.Tensor) -> torch.Tensor:
    """The joint positions (..., 2 (NUM_SEGMENTS - 1)) of a rope lying flat with in-plane ``bends``."""
    return torch.stack([bends, torch.zeros_like(bends)], -1).flatten(-2)
