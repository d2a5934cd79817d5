"""RLBench's square-peg stand and square ring (``insert_onto_square_peg``), built from boxes.

Stand frame (the task's base): the origin is on the table, +x along the row of pegs. The base plate is
0.40 x 0.10 x 0.02 m, centred at (0, -0.075); three square pegs stand on it at x = -0.125, 0, 0.125. A peg's own
frame has its origin on the table under its axis, so RLBench's success detectors (given from the table up) are
fixed in it. The plate and the pegs are kinematic (re-posed per episode, on the GPU too); each peg is its own
actor with per-env materials, so that its colour is a variation and it is a segment of its own.

Ring frame: the ring's centre, +z up. The ring is one dynamic body of four 1 x 1 cm bars (two 5 cm and two
3 cm long, so that they do not overlap): outer 5 x 5 cm, hole 3 x 3 cm, 1 cm tall, 0.02 kg.
"""

from __future__ import annotations

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import PART_SEPARATOR, build_pad

BASE_HALF = (0.20, 0.05, 0.01)
BASE_CENTER = (0.0, -0.075)  # stand frame
BASE_COLOR = (0.49, 0.38, 0.29)
PEG_X = (-0.125, 0.0, 0.125)
PEG_Y = -0.075
PEG_HALF_WIDTH = 0.0125  # RLBench's: 2.5 mm of play per side in the ring's hole
PEG_BOTTOM = 2 * BASE_HALF[2]
PEG_TOP = 0.14
RING_HALF_OUTER = 0.025
RING_BAR = 0.01
RING_HALF_HOLE = RING_HALF_OUTER - RING_BAR
RING_HALF_HEIGHT = 0.005
RING_MASS = 0.02
RING_FRICTION = 1.0
RING_COLOR = (0.23, 0.75, 1.0)


def ring_bars() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(half size, centre in the ring frame) of the ring's four bars."""
    mid = RING_HALF_OUTER - RING_BAR / 2
    along_x = (RING_HALF_OUTER, RING_BAR / 2, RING_HALF_HEIGHT)
    along_y = (RING_BAR / 2, RING_HALF_HOLE, RING_HALF_HEIGHT)
    return [
        (along_x, (0.0, mid, 0.0)),
        (along_x, (0.0, -mid, 0.0)),
        (along_y, (mid, 0.0, 0.0)),
        (along_y, (-mid, 0.0, 0.0)),
    ]


def build_stand_base(scene: ManiSkillScene, name: str = "square_base") -> Actor:
    """The kinematic base plate; its origin is the plate's centre."""
    return build_pad(scene, name, BASE_HALF, BASE_COLOR)


def build_peg(scene: ManiSkillScene, name: str) -> Actor:
    """A kinematic square peg from the plate's top to ``PEG_TOP``, in every sub-scene with its own render
    material (per-env colours with ``set_color``), merged into one actor; its origin is on the table."""
    half = (PEG_HALF_WIDTH, PEG_HALF_WIDTH, (PEG_TOP - PEG_BOTTOM) / 2)
    body = sapien.Pose(p=[0.0, 0.0, (PEG_TOP + PEG_BOTTOM) / 2])
    parts = []
    for i in range(scene.num_envs):
        builder = scene.create_actor_builder()
        builder.add_box_collision(body, half)
        builder.add_box_visual(body, half, material=sapien.render.RenderMaterial(base_color=[0.5, 0.5, 0.5, 1.0]))
        builder.initial_pose = sapien.Pose()
        builder.set_scene_idxs([i])
        parts.append(builder.build_kinematic(name=f"{name}{PART_SEPARATOR}{i}"))
    return Actor.merge(parts, name=name)


def build_ring(scene: ManiSkillScene, name: str = "square_ring") -> Actor:
    """The dynamic square ring, 0.02 kg, friction 1."""
    builder = scene.create_actor_builder()
    material = sapien.physx.PhysxMaterial(RING_FRICTION, RING_FRICTION, 0.0)
    bars = ring_bars()
    density = RING_MASS / sum(8 * h[0] * h[1] * h[2] for h, _ in bars)
    visual = sapien.render.RenderMaterial(base_color=[*RING_COLOR, 1.0])
    for half, center in bars:
        builder.add_box_collision(sapien.Pose(p=center), half, material=material, density=density)
        builder.add_box_visual(sapien.Pose(p=center), half, material=visual)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, RING_HALF_HEIGHT])
    return builder.build(name=name)


def ring_sample_points(spacing: float = 0.0025) -> np.ndarray:
    """(n, 3) points filling the ring's bars (ring frame) on a grid no more than ``spacing`` apart, faces
    included, for overlap tests of the ring against a volume."""
    points = []
    for half, center in ring_bars():
        axes = [np.linspace(-h, h, int(np.ceil(2 * h / spacing)) + 1) + c for h, c in zip(half, center, strict=True)]
        points.append(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3))
    return np.concatenate(points)
