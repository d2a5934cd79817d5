"""ManiLong-PutThreeBooksOnBookshelf-v1: put the three books of the pile on the bookshelf's top shelf (RLBench
``put_books_on_bookshelf``, variation 2: three books)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.bookshelf import (
    BOOK_COLORS,
    BOOK_HALF,
    CEILING,
    FRONT_X,
    INNER_HALF_WIDTH,
    LEVEL_TOPS,
    REST_HALF,
    SHELF_HEIGHT,
    TOP_VOLUME,
    bookshelf_boxes,
    build_book,
    build_bookshelf,
    build_rest,
)
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest
from manilong_ms.tasks.grasps import level_grasps
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_of, yaw_quat
from manilong_ms.tasks.skills import Move, choose_feasible, insert_along, release_and_retreat
from manilong_ms.tasks.solver import SolverFailed

NUM_BOOKS = 3
THICKNESS = 2 * BOOK_HALF[2]
SHELF_X = (0.27, 0.31)  # the bookshelf's centre
SHELF_Y = (0.02, 0.10)  # ... its distance from y = 0, on the side away from the book rest
SHELF_YAW_RANGE = math.pi / 8
REST_X = (0.0, 0.06)  # the book rest's centre
REST_Y = (0.25, 0.31)  # ... its distance from y = 0, on a random side
REST_YAW_RANGE = math.pi / 12  # the rest's turn away from facing the robot's base
OVERHANG = 0.025  # the bottom book's spine sticks out this far over the rest's near edge ...
STAGGER = 0.03  # ... and every book's this far beyond the one under it
BOOK_Y_RANGE = 0.01  # each book shifted up to this far along its spine, ...
BOOK_YAW_RANGE = math.radians(2)  # ... and turned up to this much, on the pile
PAD_REACH = 0.0095  # the finger pads end this far past the TCP
GRIP_DEPTH = 0.009  # the TCP this far in from the spine: the pads (1.85 cm long) hold the last 1.85 cm of the book
GRASP_TURNS = (0.0, 0.35, -0.35)  # rad: the hand's approach turned from the spine's normal, in order of preference
PRE_GRASP = 0.10  # pre-grasp and retreat distances along the approach
HOVER = 0.12  # the hand comes down onto the pre-grasp pose from this far above it, clear of the pile
LIFT = 0.012  # a book is lifted this far off the pile, and carried this far above its support into the bookshelf
PULL_BACK = 0.06  # after the lift, pulled back this far along the approach, clear of the pile
PLACE_OVERHANG = 0.03  # a book is put down with its spine this far out of the front, the fingers outside
PRE_INSERT_GAP = 0.03  # before the insertion, the book's fore edge is this far in front of the front plane
STAGING = 0.12  # ... after coming straight from this much farther out, turned to the bookshelf: where the hand
# turns the book from the pile to the bookshelf, the arm's lag behind the planned line would swing its corner
# into the bookshelf's side
PLACE_DROP = 0.002  # ... and released this far above its support
BACK_OFF = 0.035  # the open fingers back off this far before closing for the push
PUSH_GAP = 0.0025  # the closed fingertips start the push this far in front of the spine
PUSH_TCP_Z = 0.019  # TCP above the book's support for the push: the closed pads span 0.4-3.4 cm, the book 0-2.5 cm
PUSH_IN = 0.0125  # the push ends with the spine this far inside the front: the fingers never enter the bookshelf
# below the pads, so that the next book's lower finger passes in front of this one
MOUTH_DEPTH = BOOK_HALF[0]  # stage 2: a held book's centre at most this far in front of the top level's opening
ORDER = (2, 1, 0)  # the pile from the top: RLBench's success lists book2, book1, book0
REST_TOP = 2 * REST_HALF[2]


def pile_slot(level: int) -> tuple[float, float]:
    """(x, z) of the centre of the book at ``level`` of the pile (0: the bottom one) in the rest's frame."""
    spine = -REST_HALF[0] - OVERHANG - STAGGER * level
    return spine + BOOK_HALF[0], REST_TOP + (level + 0.5) * THICKNESS


def stack_slot(level: int) -> tuple[float, float]:
    """(x, z) of the centre of the book at ``level`` of the stack on the top shelf (0: on the shelf), bookshelf
    frame, pushed in as the solver leaves it."""
    return FRONT_X + PUSH_IN + BOOK_HALF[0], LEVEL_TOPS[2] + (level + 0.5) * THICKNESS


def sample_layout(b: int) -> dict[str, Pose]:
    """``b`` layouts (see the task's randomizations): the poses of the bookshelf, the book rest (its box's centre)
    and the books, by actor name."""
    side = torch.where(torch.rand(b) < 0.5, -1.0, 1.0)
    rest_xy = torch.stack(
        [
            REST_X[0] + (REST_X[1] - REST_X[0]) * torch.rand(b),
            side * (REST_Y[0] + (REST_Y[1] - REST_Y[0]) * torch.rand(b)),
        ],
        -1,
    )
    bearing = torch.atan2(rest_xy[:, 1] - ROBOT_BASE.p[1], rest_xy[:, 0] - ROBOT_BASE.p[0])
    rest_q = yaw_quat(bearing + (2 * torch.rand(b) - 1) * REST_YAW_RANGE)
    rest = Pose.create_from_pq(torch.cat([rest_xy, torch.zeros(b, 1)], -1), rest_q)  # on the table
    shelf_xy = torch.stack(
        [
            SHELF_X[0] + (SHELF_X[1] - SHELF_X[0]) * torch.rand(b),
            -side * (SHELF_Y[0] + (SHELF_Y[1] - SHELF_Y[0]) * torch.rand(b)),
        ],
        -1,
    )
    shelf_yaw = (2 * torch.rand(b) - 1) * SHELF_YAW_RANGE
    layout = dict(
        bookshelf=Pose.create_from_pq(torch.cat([shelf_xy, torch.zeros(b, 1)], -1), yaw_quat(shelf_yaw)),
        book_rest=rest * Pose.create_from_pq(torch.tensor([[0.0, 0.0, REST_HALF[2]]])),
    )
    shift = (2 * torch.rand(b, NUM_BOOKS) - 1) * BOOK_Y_RANGE
    turn = (2 * torch.rand(b, NUM_BOOKS) - 1) * BOOK_YAW_RANGE
    for level, k in enumerate(reversed(ORDER)):
        x, z = pile_slot(level)
        local = torch.stack([torch.full((b,), x), shift[:, k], torch.full((b,), z)], -1)
        layout[f"book{k}"] = rest * Pose.create_from_pq(local, yaw_quat(turn[:, k]))
    return layout


@register_task("ManiLong-PutThreeBooksOnBookshelf-v1", max_episode_steps=2500)
class PutThreeBooksOnBookshelfEnv(ManiLongEnv):
    """
    **Task Description:**
    Three books lie in a pile on a low book rest beside a three-level bookshelf. Put all three on the top shelf,
    one at a time from the top of the pile (9 physical interactions: 3 x pre-contact, grasp, post-contact).

    RLBench's model is missing: the bookshelf is estimated from its image, 0.35 wide x 0.22 deep x 0.45 tall,
    dark wood, three 12.5 cm levels (surfaces 0.03, 0.17 and 0.31 m above the table, the top level's ceiling at
    0.435 m), open at the front. The books are 15 x 21 x 2.5 cm, 0.2 kg, friction 1, with red, blue and green
    covers. A parallel gripper with an 8 cm stroke can hold such a book only across its thickness, by an edge
    that sticks out over whatever is below it: a book lying flat on the table cannot be pinched (the lower
    finger would be in the table), and RLBench's Panda welds it. Here the grasp is physical and level, the
    fingers above and below the book, the hand's 20.8 cm long side vertical, so:

    - the pile lies on a 12 x 18 x 12 cm book rest (not in RLBench), narrower than the books: the hand reaches
      10.4 cm below the book it holds, and the rest lifts the bottom book clear of the table by that. The pile
      is staggered towards the robot: the bottom book's spine sticks out 2.5 cm over the rest's near edge and
      each book's 3 cm over the one below, so that the lower finger passes below the book it grasps, 6.5 mm in
      front of the rest or 1.15 cm in front of the book below (the pile's centre of mass is 2 cm inside the
      rest's edge);
    - each book is grasped by the middle of its spine (the near edge), lifted, carried level into the top level
      and put down with its spine 3 cm out of the front, the fingers outside the bookshelf; then the open hand
      backs off, closes and pushes the book in with its fingertips until the spine is 1.25 cm inside the front.
      The books thus end in a pile on the top shelf, the first placed at the bottom, and the next book's lower
      finger passes in front of the spine of the one it is put on. RLBench's waypoints are not known (its demo
      stops at waypoints 5, 11 and 17, about six per book); here each book takes ten moves (above the pile, in
      front of the spine, onto it, lift, pull back, raise, 15 cm in front of the top level, at its opening, in,
      down) and the push (back off, to the spine, push, retreat).

    **Randomizations:**
    - one variation (RLBench's variation 2 of 3: three books);
    - the book rest's centre is uniform in x in [0.0, 0.06] and 0.25-0.31 m to the left or the right of the
      workspace centre (the side uniform), its near edge facing the robot's base turned by up to +-pi/12 (closer
      to the base the arm folds into itself for the low, level grasp); each book on it is shifted by up to
      +-1 cm along its spine and turned by up to +-2 degrees;
    - the bookshelf's centre is uniform in x in [0.27, 0.31] and 0.02-0.10 m from y = 0 on the other side, clear of
      the pile, its yaw uniform in +-pi/8, the opening facing the robot. RLBench turns its base, bookshelf and
      books together, by up to +-pi/2: the xArm7 (base at (-0.45, 0, 0), about 0.65 m of reach) can hold a book
      level by its spine and put it in only through the bookshelf's open front, so the front must face it, and
      with the front plane 0.16-0.21 m beyond the workspace centre the level hand reaches into the top level.

    **Success Conditions:**
    - every book's centre lies in the top level's inner volume (from the front plane to the back plate, between
      the sides, from the top shelf's surface to the top board): more than half of it is on the top shelf
      (RLBench's proximity sensor on the top shelf, whose size is unknown, counts an overlap), and
    - no book is grasped (RLBench's task has no such condition: here it rejects a book held in the top level).
    """

    level = "LH-2"
    num_interactions = 9
    variation_names = ("three_books",)
    symmetries = {"book?": (2, "x")}  # turned over about its spine's normal (the book rest is no book)
    interchangeable = ("book?",)

    @property
    def _default_human_render_camera_configs(self):
        # Over the robot's left shoulder at the bookshelf's front and the book rest on either side: the base's view
        # (from beyond the workspace) looks at the bookshelf's back, which hides the top level and the arm
        pose = sapien_utils.look_at([-0.6, 0.75, 1.0], [0.12, 0.0, 0.22])
        return CameraConfig("render", pose, 512, 512, np.deg2rad(55), 0.01, 10)

    def _load_task(self, options: dict):
        self.bookshelf = build_bookshelf(self.scene, "bookshelf")
        self.rest = build_rest(self.scene, "book_rest")
        self.books = [build_book(self.scene, f"book{k}", BOOK_COLORS[k]) for k in range(NUM_BOOKS)]

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        layout = sample_layout(b)
        self.rest.set_pose(layout["book_rest"])
        self.bookshelf.set_pose(layout["bookshelf"])
        for book in self.books:
            book.set_pose(layout[book.name])
            book.set_linear_velocity(torch.zeros(b, 3))
            book.set_angular_velocity(torch.zeros(b, 3))

    # ------------------------------------------------------------------ success
    def _book_centres(self) -> torch.Tensor:
        """The books' centres in each env's bookshelf frame, (num_envs, 3, 3)."""
        return points_in_frame(self.bookshelf.pose, torch.stack([book.pose.p for book in self.books], 1))

    def books_on_top_shelf(self) -> torch.Tensor:
        """Whether each book's centre lies in the top level's inner volume, (num_envs, 3)."""
        low, high = (torch.tensor(corner, device=self.device) for corner in TOP_VOLUME)
        centres = self._book_centres()
        return ((centres >= low) & (centres <= high)).all(-1)

    def evaluate(self):
        on_shelf = self.books_on_top_shelf()
        return dict(
            success=self.unless_grasped(on_shelf.all(-1), lambda: self.agent.grasped(self.books).any(-1)),
            books_on_shelf=on_shelf.sum(-1),
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per book on the top shelf and not held, plus, for the next: 0 before a book off the shelf is grasped
        (distance: the TCP to the grasp point of the highest such book of the pile), 1 one held (its centre to
        the next place on the shelf's stack), 2 held with its centre in the top level or at most half a book in
        front of its opening; 9 success (0)."""
        grasped = self.agent.grasped(self.books)
        placed = self.books_on_top_shelf() & ~grasped
        n = placed.sum(-1)
        success = (n == NUM_BOOKS) & ~grasped.any(-1)
        centres = self._book_centres()
        carrying = grasped.any(-1)
        carried = centres.gather(1, grasped.float().argmax(-1)[:, None, None].expand(-1, 1, 3))[:, 0]
        at_mouth = (
            (carried[:, 0] >= FRONT_X - MOUTH_DEPTH)
            & (carried[:, 1].abs() <= INNER_HALF_WIDTH)
            & (carried[:, 2] >= LEVEL_TOPS[2])
            & (carried[:, 2] <= CEILING)
        )
        slots = torch.tensor([[*stack_slot(i)] for i in range(NUM_BOOKS)], device=self.device)
        x, z = slots[n.clamp(max=NUM_BOOKS - 1)].unbind(-1)
        goal = torch.stack([x, torch.zeros_like(x), z], -1)
        to_goal = torch.linalg.norm(carried - goal, dim=-1)
        spine = torch.tensor([-BOOK_HALF[0] + GRIP_DEPTH, 0.0, 0.0], device=self.device)
        grasp_points = torch.stack(
            [book.pose.p + quaternion_apply(book.pose.q, spine.expand(self.num_envs, -1)) for book in self.books], 1
        )
        reach = torch.linalg.norm(self.agent.tcp.pose.p[:, None] - grasp_points, dim=-1)
        heights = torch.stack([book.pose.p[:, 2] for book in self.books], 1).masked_fill(placed, -torch.inf)
        to_next = reach.gather(1, heights.argmax(-1, keepdim=True))[:, 0]
        stage = 3 * n + torch.where(carrying, torch.where(at_mouth, 2, 1), 0)
        stages = torch.where(success, 9.0, stage.clamp(max=8).float())
        return stages, torch.where(success, 0.0, torch.where(carrying, to_goal, to_next))

    # ------------------------------------------------------------------ planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        shelf = np_pose(self.bookshelf, env_index)
        boxes = [Box(f"bookshelf_{part}", half, shelf * sapien.Pose(p=c)) for part, half, c in bookshelf_boxes()]
        boxes.append(Box(self.rest.name, REST_HALF, np_pose(self.rest, env_index)))
        boxes += [Box(book.name, BOOK_HALF, np_pose(book, env_index)) for book in self.books]
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The books' poses (by name), the order they are picked in (the pile from the top), the grasp point of
        each (the TCP's place on the middle of its spine, world frame), the bookshelf's and the rest's poses,
        for env 0."""
        books = {book.name: np_pose(book) for book in self.books}
        return dict(
            books=books,
            order=[self.books[k].name for k in ORDER],
            grasp_points={n: (p * sapien.Pose(p=[-BOOK_HALF[0] + GRIP_DEPTH, 0.0, 0.0])).p for n, p in books.items()},
            bookshelf=np_pose(self.bookshelf),
            rest=np_pose(self.rest),
        )

    # ------------------------------------------------------------------ near misses
    def _hold_top_book(self, slots: dict[int, tuple[float, float, float]]) -> None:
        """Env 0's books at rest at their bookshelf-frame ``slots`` (``books_at``), the last of them held by the
        gripper as the solver holds it when it puts it down (``hold_in_gripper``: the arm put there by inverse
        kinematics, the first level grasp of its spine that has a solution, and the fingers closed on it; a probe
        of "nothing grasped")."""
        books_at(slots)(self)
        k, local = list(slots.items())[-1]
        book = np_pose(self.books[k])
        grasp = (book * sapien.Pose(p=[-BOOK_HALF[0] + GRIP_DEPTH, 0.0, 0.0])).p
        into = np_pose(self.bookshelf).to_transformation_matrix()[:3, 0]
        hold_in_gripper(
            self,
            level_grasps(grasp, into),
            lambda: books_at({k: local})(self),
            lambda box: box.name == self.books[k].name,
            "the grasp of the book put down on the top shelf",
        )

    def near_misses(self) -> list[NearMiss]:
        """The three books lying in a pile on the top shelf, pushed in, with their spines 3 cm out of the front,
        or askew (True); the top one left on the book rest, on the middle shelf instead, with its centre 1 cm in
        front of the front plane, lying on the bookshelf's top board, or still held where the solver puts it down
        (False)."""
        pushed = {k: (x, 0.0, z) for k, (x, z) in zip(ORDER, map(stack_slot, range(NUM_BOOKS)), strict=True)}
        out_x = FRONT_X - PLACE_OVERHANG + BOOK_HALF[0]
        out = {k: (out_x, y, z) for k, (_, y, z) in pushed.items()}
        lower, last = {k: pushed[k] for k in ORDER[:-1]}, ORDER[-1]
        x, _, z = pushed[last]
        return [
            NearMiss("three books in a pile on the top shelf, pushed in", books_at(pushed), True),
            NearMiss("three books in a pile on the top shelf, spines 3 cm out", books_at(out), True),
            NearMiss("three books askew on the top shelf", books_at(pushed, turn=math.radians(10), shift=0.02), True),
            NearMiss("two books on the top shelf, the third still on the book rest", books_at(lower), False),
            NearMiss(
                "the third book on the middle shelf instead",
                books_at({**lower, last: (x, 0.0, LEVEL_TOPS[1] + BOOK_HALF[2])}),
                False,
            ),
            NearMiss(
                "the third book's centre 1 cm in front of the top level",
                books_at({**lower, last: (FRONT_X - 0.01, 0.0, z)}),
                False,
            ),
            NearMiss(
                "the third book lying on the bookshelf's top board",
                books_at({**lower, last: (0.0, 0.0, SHELF_HEIGHT + BOOK_HALF[2])}),
                False,
            ),
            NearMiss(
                "the third book put down with its spine 3 cm out, still held",
                lambda e: e._hold_top_book({**lower, last: out[last]}),
                False,
            ),
        ]


def books_at(slots: dict[int, tuple[float, float, float]], turn: float = 0.0, shift: float = 0.0):
    """An edit laying env 0's book k at rest at bookshelf-frame (x, y, z) for each k: (x, y, z) of ``slots``, the
    i-th of them turned by (i - 1) ``turn`` about the vertical and shifted by (i - 1) ``shift`` along y."""

    def edit(env: PutThreeBooksOnBookshelfEnv) -> None:
        for i, (k, (x, y, z)) in enumerate(slots.items()):
            a = (i - 1) * turn
            q = (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))
            put_at_rest(env.books[k], env.bookshelf, (x, y + (i - 1) * shift, z), q)

    return edit


def _grasp_moves(grasp_point: np.ndarray, approach: np.ndarray, name: str) -> list[list[Move]]:
    """The moves that take a book by its spine with the hand moving along ``approach``: above the pre-grasp pose,
    down onto it, onto the spine (then the fingers close), lift and pull back; one move sequence per flip of the
    level grasp (the fingers above and below the book)."""
    pre_grasp = grasp_point - PRE_GRASP * approach
    lifted = grasp_point + [0.0, 0.0, LIFT]
    pulled = lifted - PULL_BACK * approach
    return [
        [
            Move(f"hover_{name}", sapien.Pose(pre_grasp + [0.0, 0.0, HOVER], pose.q)),
            Move(f"above_{name}", sapien.Pose(pre_grasp, pose.q), linear=True),
            Move(f"grasp_{name}", pose, collision=False, linear=True),
            Move(f"lift_{name}", sapien.Pose(lifted, pose.q), collision=False, linear=True),
            Move(f"pull_{name}", sapien.Pose(pulled, pose.q), collision=False, linear=True),
        ]
        for pose in level_grasps(grasp_point, approach)
    ]


@register_solver("ManiLong-PutThreeBooksOnBookshelf-v1")
def solve_put_three_books_on_bookshelf(env: PutThreeBooksOnBookshelfEnv, ex) -> None:
    """For each book, from the top of the pile: above and then in front of the middle of its spine, onto it and
    close (the hand level, the fingers above and below the book, the approach along the book's axis or turned
    from it by ``GRASP_TURNS``, the first whose moves the arm can make as straight lines, else the first it can
    make), lift and pull it back off the pile, raise it, carry it in front of the top level and straight to its
    opening, straight in and down onto the shelf (or the books already there) with its spine 3 cm out, open; then
    back off, close and push it in with the fingertips, retreat and open. The moves with the book are checked
    with the book moving with the hand, and those into the bookshelf put the book, not the TCP, where it belongs:
    they correct for how the book sits in the hand."""
    for level in range(NUM_BOOKS):
        state = env.task_state()
        name = state["order"][level]
        book = env.books[int(name.removeprefix("book"))]
        grasp_point = state["grasp_points"][name]
        yaw = yaw_of(state["books"][name].q)
        candidates = [
            moves
            for turn in GRASP_TURNS
            for moves in _grasp_moves(grasp_point, np.array([math.cos(yaw + turn), math.sin(yaw + turn), 0.0]), name)
        ]
        k, straight_lines = choose_feasible(ex, candidates)
        for move in candidates[k]:
            ex.move(move.pose, collision=move.collision, linear=move.linear or straight_lines, label=move.label)
            if move.label == f"grasp_{name}":
                ex.close_gripper(label=f"close_{name}")
        place_on_top_shelf(env, ex, book, level)


def carry(ex, pose: sapien.Pose, name: str, label: str) -> None:
    """A move holding the book ``name``, checked with the book moving with the hand: a straight TCP line (the
    arm keeps a known configuration), or where there is none a free path."""
    try:
        ex.move(pose, linear=True, carried=(name,), label=label)
    except SolverFailed:
        ex.move(pose, carried=(name,), label=label)


def place_on_top_shelf(env: PutThreeBooksOnBookshelfEnv, ex, book, level: int) -> None:
    """The held ``book`` carried in front of the top level, put down on the stack there (``level`` books already
    on it) with its spine ``PLACE_OVERHANG`` out of the front, released and pushed in with the fingertips."""
    shelf = np_pose(env.bookshelf)
    in_hand = np_pose(env.agent.tcp).inv() * np_pose(book)
    support = LEVEL_TOPS[2] + level * THICKNESS
    place_x = FRONT_X - PLACE_OVERHANG + BOOK_HALF[0]
    pre_x = FRONT_X - PRE_INSERT_GAP - BOOK_HALF[0]

    def hand_for(x: float, z: float) -> sapien.Pose:
        return shelf * sapien.Pose(p=[x, 0.0, support + BOOK_HALF[2] + z]) * in_hand.inv()

    pre_insert = hand_for(pre_x, LIFT)
    raised = sapien.Pose([*np_pose(env.agent.tcp).p[:2], pre_insert.p[2]], np_pose(env.agent.tcp).q)
    carry(ex, raised, book.name, f"raise_{book.name}")
    carry(ex, hand_for(pre_x - STAGING, LIFT), book.name, f"staging_{book.name}")
    carry(ex, pre_insert, book.name, f"pre_insert_{book.name}")
    ex.move(hand_for(place_x, LIFT), linear=True, collision=False, label=f"insert_{book.name}")
    ex.move(hand_for(place_x, PLACE_DROP), linear=True, collision=False, label=f"lower_{book.name}")
    into = shelf.to_transformation_matrix()[:3, 0]
    release_and_retreat(ex, -BACK_OFF * into, book.name)
    ex.close_gripper(label=f"close_for_push_{book.name}")
    spine_x, spine_y, _ = (shelf.inv() * np_pose(book) * sapien.Pose(p=[-BOOK_HALF[0], 0.0, 0.0])).p
    start_x = spine_x - PAD_REACH - PUSH_GAP
    start = shelf * sapien.Pose(p=[start_x, spine_y, support + PUSH_TCP_Z])
    ex.move(
        sapien.Pose(start.p, np_pose(env.agent.tcp).q), linear=True, collision=False, label=f"push_start_{book.name}"
    )
    insert_along(ex, into, FRONT_X + PUSH_IN - PAD_REACH - start_x, book.name)
    release_and_retreat(ex, -PRE_GRASP * into, f"{book.name}_pushed", release=False)
    ex.open_gripper(label=f"open_after_{book.name}")
