"""A three-level bookshelf, a low book rest and three books (RLBench ``put_books_on_bookshelf``, whose model is
missing: the sizes are estimated from its image), built from boxes.

Bookshelf frame: the origin is on the table under the centre of its footprint, +x from the open front to the back
(at yaw 0 the opening faces the robot), +y to the shelf's left seen from the front, +z up. The bookshelf is one
kinematic actor (re-posable per env on CPU and GPU), 0.35 wide x 0.22 deep x 0.45 tall, of dark-wood plates: two
1.5 cm sides, a 1 cm back, a 3 cm base board, two 1.5 cm shelves and a 1.5 cm top board. Its three levels are
12.5 cm tall, their surfaces 0.03, 0.17 and 0.31 m above the table; the top level ends under the top board at
0.435 m.

Rest frame: the origin is on the table under the centre of the book rest's footprint, +x the way a book on it is
grasped (from its near edge to its far edge), +z up (the rest's actor is posed at its box's centre, 6 cm above).
The rest is a kinematic 12 x 18 x 12 cm block, narrower than the books: a parallel gripper can hold a book only
across its 2.5 cm thickness (its other sides are wider than the 8 cm opening), which turns the hand's 20.8 cm long
side vertical, so the book's near edge must stand clear of the table by more than half of it, and stick out over
whatever is under it for the lower finger to go below it.

Book frame: the centre of the book, +x across it from its spine (the near edge, where it is grasped) to the fore
edge (15 cm), +y along its spine (21 cm), +z through its thickness (2.5 cm). A book is dynamic, 0.2 kg, friction 1.
"""

from __future__ import annotations

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

SHELF_WIDTH = 0.35
SHELF_DEPTH = 0.22
SHELF_HEIGHT = 0.45
SIDE = 0.015
BACK = 0.01
BASE = 0.03
BOARD = 0.015
LEVEL_TOPS = (BASE, 0.17, 0.31)
"""Heights of the bottom, middle and top level's surfaces above the table."""
CEILING = SHELF_HEIGHT - BOARD
"""Height of the top board's underside: the top level's ceiling (0.435 m)."""
FRONT_X = -SHELF_DEPTH / 2
"""Bookshelf-frame x of the front plane (the open face)."""
INNER_BACK_X = SHELF_DEPTH / 2 - BACK
"""Bookshelf-frame x of the back plate's front face."""
INNER_HALF_WIDTH = SHELF_WIDTH / 2 - SIDE
TOP_VOLUME = (
    (FRONT_X, -INNER_HALF_WIDTH, LEVEL_TOPS[2]),
    (INNER_BACK_X, INNER_HALF_WIDTH, CEILING),
)
"""(low, high) corners, bookshelf frame, of the top level's inner volume: from the front plane to the back plate,
between the sides, from the top shelf's surface to the top board."""

REST_HALF = (0.06, 0.09, 0.06)

BOOK_HALF = (0.075, 0.105, 0.0125)
BOOK_MASS = 0.2
BOOK_FRICTION = 1.0
BOOK_COLORS = ((0.62, 0.12, 0.1), (0.12, 0.27, 0.55), (0.16, 0.42, 0.2))
"""The covers of book 0, 1 and 2: red, blue, green."""

WOOD_COLOR = (0.3, 0.18, 0.1)
REST_COLOR = (0.55, 0.55, 0.58)
PAGES_COLOR = (0.93, 0.9, 0.8)
PAGES_INSET = 0.003  # the page block is this much thinner than the covers on each face, and short of the spine


def bookshelf_boxes() -> list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]:
    """(part name, half size, centre in the bookshelf frame) of every plate of the bookshelf."""
    d, w, h = SHELF_DEPTH / 2, SHELF_WIDTH / 2, SHELF_HEIGHT / 2
    inner = (d - BACK / 2, w - SIDE)  # half depth (front to back plate) and half width (between the sides)
    boxes = [
        ("left", (d, SIDE / 2, h), (0.0, w - SIDE / 2, h)),
        ("right", (d, SIDE / 2, h), (0.0, -w + SIDE / 2, h)),
        ("back", (BACK / 2, inner[1], h), (d - BACK / 2, 0.0, h)),
        ("base", (inner[0], inner[1], BASE / 2), (-BACK / 2, 0.0, BASE / 2)),
        ("top", (inner[0], inner[1], BOARD / 2), (-BACK / 2, 0.0, SHELF_HEIGHT - BOARD / 2)),
    ]
    for name, top in zip(("middle", "upper"), LEVEL_TOPS[1:], strict=True):
        boxes.append((f"shelf_{name}", (inner[0], inner[1], BOARD / 2), (-BACK / 2, 0.0, top - BOARD / 2)))
    return boxes


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def build_bookshelf(scene: ManiSkillScene, name: str = "bookshelf") -> Actor:
    """The bookshelf as one kinematic actor, in every sub-scene."""
    builder = scene.create_actor_builder()
    for _, half, center in bookshelf_boxes():
        builder.add_box_collision(sapien.Pose(p=center), half)
        builder.add_box_visual(sapien.Pose(p=center), half, material=_material(WOOD_COLOR))
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


def build_rest(scene: ManiSkillScene, name: str = "book_rest") -> Actor:
    """The book rest: a kinematic block of ``REST_HALF``, standing on the table."""
    builder = scene.create_actor_builder()
    builder.add_box_collision(half_size=REST_HALF)
    builder.add_box_visual(half_size=REST_HALF, material=_material(REST_COLOR))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, REST_HALF[2]])
    return builder.build_kinematic(name=name)


def build_book(scene: ManiSkillScene, name: str, color) -> Actor:
    """A dynamic book of ``BOOK_HALF`` and ``BOOK_MASS`` kg: its covers and spine in ``color``, the page block
    showing cream on the other three edges."""
    builder = scene.create_actor_builder()
    material = sapien.physx.PhysxMaterial(BOOK_FRICTION, BOOK_FRICTION, 0.0)
    density = BOOK_MASS / (8 * float(np.prod(BOOK_HALF)))
    builder.add_box_collision(half_size=BOOK_HALF, material=material, density=density)
    builder.add_box_visual(half_size=BOOK_HALF, material=_material(color))
    hx, hy, hz = BOOK_HALF
    pages = (hx - PAGES_INSET / 2 + 5e-4, hy + 5e-4, hz - PAGES_INSET)
    builder.add_box_visual(sapien.Pose(p=[PAGES_INSET / 2, 0.0, 0.0]), pages, material=_material(PAGES_COLOR))
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, hz])
    return builder.build(name=name)
