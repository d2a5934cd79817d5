"""RLBench's safe and dollar stack (``put_money_in_safe``), built from boxes.

Safe frame: the origin is on the table under the centre of the safe's footprint, +x from the open front into the
safe (at yaw 0 the opening faces the robot), +y to the safe's left seen from the front, +z up. The safe is one
kinematic actor (re-posable per env on CPU and GPU) of 1 cm plates:

- RLBench's body (``safe_body``, 0.236 deep x 0.31 wide x 0.495 tall, open at the front) with a 1.9 cm floor,
  two 1 cm shelves and a roof, so that the three shelf surfaces are at RLBench's detector heights (0.019, 0.164,
  0.319 above the body's base) and the roof top at 0.495;
- standing on a 12 cm plinth, set back 1 cm from the front and the sides (RLBench's safe stands on the table):
  the parallel gripper holds the flat stack across its 3.2 cm thickness, so the hand's 20.8 cm long side is
  vertical and reaches 10.4 cm below the held stack; with the safe on the table the hand, and the xArm7's
  wrist, would hit the table at the bottom shelf;
- the door (1 cm x 0.29 x 0.451 m) where RLBench's model has it: hinged at the front left edge and swung fully
  open, in the front plane beside the body.

Money frame: the centre of the stack, +x across it (9.3 cm), +y along its long edges (13.6 cm), +z through its
thickness (3.2 cm). The stack is dynamic, 0.1 kg, friction 1.
"""

from __future__ import annotations

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

SHELF_NAMES = ("bottom", "middle", "top")

SAFE_DEPTH = 0.236
SAFE_WIDTH = 0.31
SAFE_BODY_HEIGHT = 0.495
PLATE = 0.01
FLOOR = 0.019
PLINTH_HEIGHT = 0.12
PLINTH_INSET = 0.01
SHELF_TOPS = tuple(PLINTH_HEIGHT + z for z in (FLOOR, 0.164, 0.319))
"""Heights of the bottom (floor), middle and top shelf surfaces above the table (0.139, 0.284, 0.439 m)."""
ROOF_TOP = PLINTH_HEIGHT + SAFE_BODY_HEIGHT
"""Height of the roof's top surface above the table (0.615 m)."""
FRONT_X = -SAFE_DEPTH / 2
"""Safe-frame x of the front plane (the open face)."""

DOOR_SIZE = (0.01, 0.2898, 0.4514)
DOOR_CENTER = (FRONT_X - DOOR_SIZE[0] / 2, 0.143 + DOOR_SIZE[1] / 2, PLINTH_HEIGHT + 0.2456)

DETECTOR_HALF = (0.10, 0.10, 0.005)  # RLBench's success_detector{0,1,2}: 20 x 20 cm, 1 cm tall
DETECTOR_X = -0.0117  # its centre in the safe frame: 6 mm inside the front plane to 2 cm short of the back wall

MONEY_HALF = (0.0465, 0.068, 0.016)
MONEY_MASS = 0.1
MONEY_FRICTION = 1.0

BODY_COLOR = (0.3, 0.32, 0.35)
PLINTH_COLOR = (0.15, 0.15, 0.16)
DOOR_COLOR = (0.38, 0.4, 0.43)
MONEY_COLOR = (0.52, 0.68, 0.45)
BAND_COLOR = (0.93, 0.9, 0.8)


def safe_boxes() -> list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]:
    """(part name, half size, centre in the safe frame) of every plate of the safe, plinth and door included."""
    d, w, t = SAFE_DEPTH / 2, SAFE_WIDTH / 2, PLATE / 2
    body_mid = PLINTH_HEIGHT + SAFE_BODY_HEIGHT / 2
    inner = (d - t, w - PLATE)  # half depth (to the back wall) and half width (between the side walls)
    boxes = [
        (
            "plinth",
            (d - PLINTH_INSET / 2, w - PLINTH_INSET, PLINTH_HEIGHT / 2),
            (PLINTH_INSET / 2, 0.0, PLINTH_HEIGHT / 2),
        ),
        ("floor", (inner[0], inner[1], FLOOR / 2), (-t, 0.0, PLINTH_HEIGHT + FLOOR / 2)),
        ("roof", (d, w, t), (0.0, 0.0, ROOF_TOP - t)),
        ("back", (t, w, (SAFE_BODY_HEIGHT - PLATE) / 2), (d - t, 0.0, body_mid - t)),
        ("left", (d - t, t, (SAFE_BODY_HEIGHT - PLATE) / 2), (-t, w - t, body_mid - t)),
        ("right", (d - t, t, (SAFE_BODY_HEIGHT - PLATE) / 2), (-t, -w + t, body_mid - t)),
        ("door", tuple(s / 2 for s in DOOR_SIZE), DOOR_CENTER),
    ]
    for name, top in zip(SHELF_NAMES[1:], SHELF_TOPS[1:], strict=True):
        boxes.append((f"shelf_{name}", (inner[0], inner[1], t), (-t, 0.0, top - t)))
    return boxes


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def build_safe(scene: ManiSkillScene, name: str = "safe") -> Actor:
    """The safe (body, shelves, plinth and open door) as one kinematic actor, in every sub-scene."""
    builder = scene.create_actor_builder()
    colors = dict(plinth=PLINTH_COLOR, door=DOOR_COLOR)
    for part, half, center in safe_boxes():
        builder.add_box_collision(sapien.Pose(p=center), half)
        builder.add_box_visual(sapien.Pose(p=center), half, material=_material(colors.get(part, BODY_COLOR)))
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


def build_money(scene: ManiSkillScene, name: str = "money") -> Actor:
    """The dollar stack: a dynamic 9.3 x 13.6 x 3.2 cm box of ``MONEY_MASS`` kg, with a paper band round it."""
    builder = scene.create_actor_builder()
    material = sapien.physx.PhysxMaterial(MONEY_FRICTION, MONEY_FRICTION, 0.0)
    density = MONEY_MASS / (8 * float(np.prod(MONEY_HALF)))
    builder.add_box_collision(half_size=MONEY_HALF, material=material, density=density)
    builder.add_box_visual(half_size=MONEY_HALF, material=_material(MONEY_COLOR))
    band = (MONEY_HALF[0] + 5e-4, 0.012, MONEY_HALF[2] + 5e-4)
    builder.add_box_visual(half_size=band, material=_material(BAND_COLOR))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, MONEY_HALF[2]])
    return builder.build(name=name)


def money_sample_points(spacing: float = 0.01) -> np.ndarray:
    """(n, 3) points filling the stack (money frame) on a grid no more than ``spacing`` apart, its surfaces
    included, for overlap tests of the stack against a volume."""
    axes = [np.linspace(-h, h, int(np.ceil(2 * h / spacing)) + 1) for h in MONEY_HALF]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
