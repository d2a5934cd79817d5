"""RLBench's mug tree and mugs (``place_cups`` / ``remove_cups``), built from primitives so that a handle really
opens: a spoke threads through it and the mug hangs from it.

Tree frame: the origin is on the table under the pole's axis, +z up. The tree is one kinematic actor: a base disc,
the pole and four spokes at 90 degree spacing, each tilted ``SPOKE_TILT`` upward, their centres ``SPOKE_CENTER_R``
from the axis at alternating heights (RLBench's geometry).

Spoke frame (``spoke_pose``): the origin at the spoke's centre, +x along its axis outward (rising), +y horizontal.

Mug frame: the origin on the table under the mug's axis, +z up, the handle on +x. A mug is one dynamic rigid body:
a bottom disc, ``MUG_SLATS`` thin box slats round a cylinder and a handle loop of three bars (top, outer, bottom)
that leaves an opening ``HANDLE_OPENING`` (radial x height) between the bars and the wall. RLBench's mug is a
9.7 x 6.6 x 8.4 cm convex compound of 1.25 kg; this one weighs ``MUG_MASS``, a real mug's.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.types import SimConfig

from manilong_ms.assets.primitives import UPRIGHT
from manilong_ms.cache import atomic_write_text, cache_dir

TREE_COLOR = (0.5, 0.85, 1.0)
BASE_RADIUS, BASE_HEIGHT = 0.077, 0.019
POLE_RADIUS, POLE_HEIGHT = 0.016, 0.305
SPOKE_RADIUS, SPOKE_LENGTH = 0.0066, 0.095
SPOKE_TILT = math.radians(20)
SPOKE_CENTER_R = 0.05
SPOKE_Z = (0.21, 0.149, 0.21, 0.149)

MUG_RADIUS, MUG_HEIGHT = 0.033, 0.08
MUG_WALL, MUG_BOTTOM = 0.003, 0.004
MUG_SLATS = 16
MUG_MASS = 0.2
MUG_FRICTION = 1.0
MUG_COLOR = (0.7, 1.0, 0.7)
HANDLE_BAR = 0.008  # the bars' thickness in the loop's plane
HANDLE_WIDTH = 0.012  # along the mug's tangent
HANDLE_REACH = 0.033  # from the wall's outer face to the outer bar's outer face
HANDLE_SPAN = (0.02, 0.07)  # the loop's bottom and top above the mug's base
HANDLE_OPENING = (HANDLE_REACH - HANDLE_BAR, HANDLE_SPAN[1] - HANDLE_SPAN[0] - 2 * HANDLE_BAR)
"""(radial, height) of the hole a spoke threads through: 2.5 x 3.4 cm round a 1.32 cm spoke"""
HANDLE_OPENING_CENTER = (MUG_RADIUS + HANDLE_OPENING[0] / 2, 0.0, (HANDLE_SPAN[0] + HANDLE_SPAN[1]) / 2)
"""the centre of the handle's opening in the mug frame"""
HANG_AT = 0.015
"""where along a spoke (from its centre, outward) a hung mug's handle opening starts when it is let go"""
HANG_SECONDS = 4.0
HANG_DAMPING = 5.0
HANG_VERSION = 1  # bump when the settling below changes: it keys the cached hanging pose


def spoke_pose(k: int) -> sapien.Pose:
    """Spoke ``k``'s frame in the tree frame."""
    a = k * math.pi / 2
    yaw = sapien.Pose(q=[math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])
    pitch = sapien.Pose(q=[math.cos(-SPOKE_TILT / 2), 0.0, math.sin(-SPOKE_TILT / 2), 0.0])  # tilts +x up
    return sapien.Pose(p=[SPOKE_CENTER_R * math.cos(a), SPOKE_CENTER_R * math.sin(a), SPOKE_Z[k]]) * yaw * pitch


def build_mug_tree(scene: ManiSkillScene, name: str) -> Actor:
    """The tree as one kinematic actor (kinematic, not static, so that it can be re-posed per episode)."""
    builder = scene.create_actor_builder()
    look = sapien.render.RenderMaterial(base_color=[*TREE_COLOR, 1.0])
    base = sapien.Pose(p=[0.0, 0.0, BASE_HEIGHT / 2], q=UPRIGHT)
    pole = sapien.Pose(p=[0.0, 0.0, POLE_HEIGHT / 2], q=UPRIGHT)
    builder.add_cylinder_collision(base, BASE_RADIUS, BASE_HEIGHT / 2)
    builder.add_cylinder_visual(base, BASE_RADIUS, BASE_HEIGHT / 2, material=look)
    builder.add_cylinder_collision(pole, POLE_RADIUS, POLE_HEIGHT / 2)
    builder.add_cylinder_visual(pole, POLE_RADIUS, POLE_HEIGHT / 2, material=look)
    for k in range(4):
        builder.add_cylinder_collision(spoke_pose(k), SPOKE_RADIUS, SPOKE_LENGTH / 2)
        builder.add_cylinder_visual(spoke_pose(k), SPOKE_RADIUS, SPOKE_LENGTH / 2, material=look)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


def mug_boxes() -> list[tuple[tuple[float, float, float], sapien.Pose]]:
    """(half size, pose in the mug frame) of the wall's slats and the handle's three bars."""
    boxes = []
    half_width = MUG_RADIUS * math.tan(math.pi / MUG_SLATS)
    r = MUG_RADIUS - MUG_WALL / 2
    for k in range(MUG_SLATS):
        a = 2 * math.pi * k / MUG_SLATS
        pose = sapien.Pose(
            p=[r * math.cos(a), r * math.sin(a), MUG_HEIGHT / 2], q=[math.cos(a / 2), 0, 0, math.sin(a / 2)]
        )
        boxes.append(((MUG_WALL / 2, half_width, MUG_HEIGHT / 2), pose))
    w = HANDLE_WIDTH / 2
    # the top and bottom bars start inside the wall, so that the loop is closed against it
    bar_x = (MUG_RADIUS - MUG_WALL + MUG_RADIUS + HANDLE_REACH) / 2
    bar_half = (HANDLE_REACH + MUG_WALL) / 2
    for z in (HANDLE_SPAN[0] + HANDLE_BAR / 2, HANDLE_SPAN[1] - HANDLE_BAR / 2):
        boxes.append(((bar_half, w, HANDLE_BAR / 2), sapien.Pose(p=[bar_x, 0.0, z])))
    outer = sapien.Pose(p=[MUG_RADIUS + HANDLE_REACH - HANDLE_BAR / 2, 0.0, sum(HANDLE_SPAN) / 2])
    boxes.append(((HANDLE_BAR / 2, w, (HANDLE_SPAN[1] - HANDLE_SPAN[0]) / 2), outer))
    return boxes


def _mug_volume() -> float:
    return sum(8 * math.prod(half) for half, _ in mug_boxes()) + math.pi * (MUG_RADIUS - MUG_WALL) ** 2 * MUG_BOTTOM


def _add_mug_shapes(builder, look=None) -> None:
    density = MUG_MASS / _mug_volume()
    physics = sapien.physx.PhysxMaterial(MUG_FRICTION, MUG_FRICTION, 0.0)
    bottom = sapien.Pose(p=[0.0, 0.0, MUG_BOTTOM / 2], q=UPRIGHT)
    builder.add_cylinder_collision(bottom, MUG_RADIUS - MUG_WALL, MUG_BOTTOM / 2, material=physics, density=density)
    if look is not None:
        builder.add_cylinder_visual(bottom, MUG_RADIUS - MUG_WALL, MUG_BOTTOM / 2, material=look)
    for half, pose in mug_boxes():
        builder.add_box_collision(pose, half, material=physics, density=density)
        if look is not None:
            builder.add_box_visual(pose, half, material=look)


def build_mug(scene: ManiSkillScene, name: str) -> Actor:
    """A dynamic mug in every sub-scene."""
    builder = scene.create_actor_builder()
    _add_mug_shapes(builder, sapien.render.RenderMaterial(base_color=[*MUG_COLOR, 1.0]))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 1.0])
    return builder.build(name=name)


def mug_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points on the mug (mug frame) no more than ``spacing`` apart: the bottom disc, the outer wall and the
    handle's outer bar, for overlap tests of the mug against a volume."""
    rings = []
    for r in np.linspace(0.0, MUG_RADIUS, math.ceil(MUG_RADIUS / spacing) + 1):
        n = max(1, math.ceil(2 * math.pi * r / spacing))
        a = np.arange(n) * 2 * math.pi / n
        rings.append(np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], -1))
    n = math.ceil(2 * math.pi * MUG_RADIUS / spacing)
    a = np.arange(n) * 2 * math.pi / n
    for z in np.linspace(0.0, MUG_HEIGHT, math.ceil(MUG_HEIGHT / spacing) + 1)[1:]:
        rings.append(np.stack([MUG_RADIUS * np.cos(a), MUG_RADIUS * np.sin(a), np.full(n, z)], -1))
    z = np.linspace(*HANDLE_SPAN, math.ceil((HANDLE_SPAN[1] - HANDLE_SPAN[0]) / spacing) + 1)
    rings.append(np.stack([np.full(len(z), MUG_RADIUS + HANDLE_REACH), np.zeros(len(z)), z], -1))
    return np.concatenate(rings)


def _settle_hanging(sim: SimConfig) -> sapien.Pose:
    """Hangs a mug by its handle on a spoke in a scene of its own with ManiSkill's physics settings and lets it
    come to rest; returns its pose in the spoke frame."""
    config = sim.scene_config
    sapien.physx.set_shape_config(contact_offset=config.contact_offset, rest_offset=config.rest_offset)
    sapien.physx.set_body_config(
        solver_position_iterations=config.solver_position_iterations,
        solver_velocity_iterations=config.solver_velocity_iterations,
        sleep_threshold=config.sleep_threshold,
    )
    sapien.physx.set_scene_config(
        gravity=np.asarray(config.gravity),
        bounce_threshold=config.bounce_threshold,
        enable_pcm=config.enable_pcm,
        enable_tgs=config.enable_tgs,
        enable_ccd=config.enable_ccd,
        enable_enhanced_determinism=config.enable_enhanced_determinism,
        enable_friction_every_iteration=config.enable_friction_every_iteration,
    )
    sapien.physx.set_default_material(**asdict(sim.default_materials_config))
    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    scene.set_timestep(1 / sim.sim_freq)
    spoke = spoke_pose(0)
    tree = scene.create_actor_builder()
    tree.add_cylinder_collision(spoke, SPOKE_RADIUS, SPOKE_LENGTH / 2)
    tree.add_cylinder_collision(sapien.Pose(p=[0.0, 0.0, POLE_HEIGHT / 2], q=UPRIGHT), POLE_RADIUS, POLE_HEIGHT / 2)
    tree.build_static()
    builder = scene.create_actor_builder()
    _add_mug_shapes(builder)
    # the mug upright, its tangent (y) along the spoke, the top of the opening resting on the spoke at HANG_AT
    top_of_opening = np.array(HANDLE_OPENING_CENTER) + [0.0, 0.0, HANDLE_OPENING[1] / 2]
    turn = sapien.Pose(q=[math.cos(-math.pi / 4), 0.0, 0.0, math.sin(-math.pi / 4)])  # mug y -> spoke x
    level = sapien.Pose(q=[math.cos(SPOKE_TILT / 2), 0.0, math.sin(SPOKE_TILT / 2), 0.0])  # undo the tilt
    rest_on = spoke * sapien.Pose(p=[HANG_AT, 0.0, SPOKE_RADIUS + 0.001]) * level
    builder.initial_pose = rest_on * turn * sapien.Pose(p=-top_of_opening)
    mug = builder.build()
    body = mug.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    # the swing on the spoke hardly decays by itself: damped, it comes to rest where it would end up
    body.set_linear_damping(HANG_DAMPING)
    body.set_angular_damping(HANG_DAMPING)
    for _ in range(int(HANG_SECONDS * sim.sim_freq)):
        scene.step()
    return spoke.inv() * mug.pose


def hanging_pose(sim: SimConfig | None = None) -> sapien.Pose:
    """A mug's pose in a spoke's frame when it hangs at rest from the spoke by its handle (settled once in
    simulation, then read from the cache)."""
    sim = sim or SimConfig()
    params = dict(
        version=HANG_VERSION,
        boxes=[[list(h), p.p.tolist(), p.q.tolist()] for h, p in mug_boxes()],
        spoke=[SPOKE_RADIUS, SPOKE_LENGTH, SPOKE_TILT, HANG_AT],
        settle=[HANG_SECONDS, HANG_DAMPING],
        sim=[sim.sim_freq, sim.scene_config.contact_offset, sim.scene_config.solver_position_iterations],
        mass=MUG_MASS,
        friction=MUG_FRICTION,
    )
    digest = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:16]
    path = cache_dir() / "mug_tree" / f"hanging-{digest}.json"
    if path.is_file():
        p, q = json.loads(path.read_text())
        return sapien.Pose(p, q)
    pose = _settle_hanging(sim)
    atomic_write_text(path, json.dumps([pose.p.tolist(), pose.q.tolist()]))
    return pose
