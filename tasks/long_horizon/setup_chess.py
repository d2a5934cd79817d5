"""ManiLong-SetupChess-v1: put the displaced chess pieces back on their home squares (RLBench ``setup_chess``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.agents.xarm7 import GRIPPER_OPEN
from manilong_ms.assets.chess import (
    BOARD_HALF,
    KINDS,
    PIECES,
    PieceKind,
    build_board,
    build_piece,
    square_center,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps, yaw_of, yaw_quat
from manilong_ms.tasks.skills import Move, aim_held, choose_feasible, go, lift, release_and_retreat
from manilong_ms.tasks.solver import SolverFailed

NUM_DISPLACED = 3  # the paper's 9 interactions: RLBench's variation 2
NUM_VARIATIONS = 16
DISPLACED = tuple((v, (v + 13) % 32, (v + 23) % 32) for v in range(NUM_VARIATIONS))
"""per variation, the indices (in ``PIECES``) of the three pieces it displaces: one of white's first 16 (a back-rank
piece or a pawn) with two more spread over both sides, so that every kind and colour is displaced somewhere"""
CENTRE_RANKS = (3, 4)  # ranks 4 and 5, RLBench's y = -0.0718 + 0.04789 dy, dy 1..2
BOARD_X = -0.07  # the board's centre, 0.38 m in front of the robot's base
BOARD_TOP = 2 * BOARD_HALF[2]  # the board lies on the table
BOARD_YAW_JITTER = math.pi / 8  # the board turns by a quarter turn and at most this much more either way
HOME_TOL = 0.028  # RLBench's detector (2 x 2 cm) meets a 3.6 cm piece whose centre is this close in x and in y
REST_TOL = 0.005  # a piece's bottom at most this far above (or into) the board's top stands on it
UPRIGHT_COS = math.cos(math.radians(20))  # a piece tilted further is not standing
HELD_REACH = 0.03  # a held piece's axis passes at most this far from the TCP (the pads reach 1.5 cm from it)
PIECE_TURN = {"white": math.pi / 2, "black": -math.pi / 2}  # the pieces' +x (the knight's head) faces the other side

FINGER_OPENING = 0.02  # per finger: the fingers open 4 cm for this task, clear of the neighbouring pieces
# the gripper's normalised action opening them so: its target runs from -0.01 m (-1) to GRIPPER_OPEN (+1)
OPEN_ACTION = 2 * (FINGER_OPENING + 0.01) / (GRIPPER_OPEN + 0.01) - 1
LOWEST_GRASP = 0.026  # TCP above the board top: the fingertips (9.5 mm below it) 4.5 mm over the pieces' bases
TRANSIT_CLEAR = 0.108  # a carried piece's bottom this high over the board: 2 cm above the king
PLACE_DROP = 0.002  # a piece is released with its bottom this far over the board
RETREAT = 0.1  # the open hand rises this far after a release
XY_MARGIN, Z_MARGIN = 0.002, 0.004  # clearances the grasp keeps from the other pieces


class Band(NamedTuple):
    """A slab of the gripper round a top-down TCP: its bottom ``z`` above the TCP and, in the horizontal plane,
    the rectangle it covers: from ``u_lo`` to ``u_hi`` either way along the fingers' closing axis, ``v`` either
    side across it."""

    z: float
    u_lo: float
    u_hi: float
    v: float


# The xArm7's Franka hand (``agents/xarm7_urdf.py``), each finger's boxes from its inner face (u = 0 there):
# the pad 1.52 cm thick from 9.5 mm below the TCP, the slope and the root; the hand's bottom 3.74 cm above
# the TCP, 20.8 cm long along the closing axis and widening upwards (its collision mesh, sampled).
FINGER_BANDS = (
    Band(-0.0095, 0.0, 0.0152, 0.00875),
    Band(0.0047, 0.007, 0.0248, 0.00875),
    Band(0.024, 0.0024, 0.026, 0.011),
)
HAND_BANDS = (
    Band(0.0374, 0.0, 0.104, 0.0206),
    Band(0.0534, 0.0, 0.104, 0.0231),
    Band(0.0634, 0.0, 0.104, 0.0281),
    Band(0.0834, 0.0, 0.104, 0.0316),
)
GRIPPER_BANDS = tuple(b._replace(u_lo=b.u_lo + FINGER_OPENING, u_hi=b.u_hi + FINGER_OPENING) for b in FINGER_BANDS)
GRIPPER_BANDS += HAND_BANDS

SPECS = {spec.name: spec for spec in PIECES}
HOME = torch.tensor([[*square_center(p.file, p.rank), 0.0] for p in PIECES])
"""the home squares' centres in the board frame, (32, 3), in ``PIECES``' order"""
_GROUP_IDS = {group: i for i, group in enumerate(dict.fromkeys(p.group for p in PIECES))}
GROUP = torch.tensor([_GROUP_IDS[p.group] for p in PIECES])
SAME_GROUP = GROUP[:, None] == GROUP[None]
"""(32, 32): pieces i and j look the same (colour and kind), so either may stand on the other's square"""
CENTRE = torch.tensor([[*square_center(f, r), 0.0] for r in CENTRE_RANKS for f in range(8)])
"""the 16 squares of the two centre ranks, where the displaced pieces stand, in the board frame"""
TURN = torch.tensor([PIECE_TURN[p.color] for p in PIECES])


@register_task("ManiLong-SetupChess-v1", max_episode_steps=1500)
class SetupChessEnv(ManiLongEnv):
    """
    **Task Description:**
    A chess board with its 32 pieces in the starting position, but three of them displaced onto the two centre
    ranks. Put each displaced piece back on its home square (9 physical interactions: 3 x pre-contact, grasp,
    post-contact). The pieces are convex proxies with RLBench's heights and 3.6 cm footprint, each kind with a top
    of its own (``assets/chess.py``: pawn ball, rook crown, knight head, bishop mitre, queen collar and ball, king
    cross), white and black.

    RLBench's variations displace 1, 2 or 3 pieces (3, 6 or 9 interactions); the paper counts the task as LH-2
    with 9, the count the registry requires of an LH-2 task, and a one-shot demonstration's variation is drawn by
    its seed and kept by its evaluation layouts. So every variation displaces three pieces (RLBench's variation
    2, the paper's 9 interactions). RLBench draws which three on every reset; here the variation fixes them
    (``DISPLACED``, 16 variations, named by the pieces) and a reset draws only their squares and the board's
    yaw. A demonstration of other pieces than the evaluation layout displaces would not show which piece goes
    where: a one-shot policy, the oracle included, reproduces the demonstrated interactions with the objects
    it shows.

    Deviations from RLBench: the board turns by a quarter turn plus at most 22.5 deg either way (RLBench: any
    yaw), its centre 0.38 m in front of the xArm7's base: so every square stays between 0.16 and 0.61 m from the
    base (the xArm7 reaches about 0.69 m top-down at the height a piece is carried) and the board's edge 0.1 m
    or more from the base's axis; a corner turned to the robot would bring the nearest squares to 0.14 m and the
    board's corner to 2 cm of the base's side. Either colour's back rank may be the one nearest the robot, to its
    left or right, or the far one. Two pieces that look the same (the same colour and kind: pawns, rooks, knights
    and bishops of one colour) may stand on each other's squares: RLBench's detectors are per piece, but such pieces
    cannot be told apart (not in a point cloud, not on a real board), and the position they make is the same. A
    piece looks the same turned by a quarter turn (``symmetries``), but it stands turned as at home, with the board
    (``layout_spins``). The pieces are a square base, a narrower round body and a top (RLBench's are 3.6 cm
    cuboids), and the fingers open 4 cm (``OPEN_ACTION``; 8 cm elsewhere): a 4.8 cm square leaves 1.2 cm between two
    bases and the fingers are 1.5 cm thick, so at a home square they come down between the bodies, closing across a
    diagonal of the square, with the hand above the pieces they pass (``required_height``). "Grasped" also wants the
    piece between the fingers (``pieces_grasped``).

    **Randomizations:**
    - the board's yaw: k pi/2 + u, k uniform in 0..3, u uniform in [-pi/8, pi/8]; its centre at (-0.07, 0);
    - the variation's three pieces (``DISPLACED``) stand on three distinct squares drawn uniformly from the 16 of
      ranks 4 and 5 (RLBench's), turned as at home; the other 29 stand on their home squares; the variation is
      uniform among the 16 unless fixed.

    **Success Conditions:**
    - every piece stands upright (within 20 deg) on the board (its bottom within 5 mm of the board's top) with
      its axis within 2.8 cm of its home square's centre in x and in y in the board frame (RLBench's detector,
      2 x 2 cm, meeting the 3.6 cm piece), or of the square of a piece that looks the same, each square holding
      one piece (the nearest such square to each); and
    - no piece is grasped.
    """

    level = "LH-2"
    num_interactions = 9
    variation_names = tuple("+".join(PIECES[k].name for k in ks) for ks in DISPLACED)
    symmetries = {"*_pawn_?": 4, "*_rook_?": 4, "*_bishop_?": 4, "*_queen": 4, "*_king": 2}
    interchangeable = tuple(f"{c}_{k}_?" for c in ("white", "black") for k in ("pawn", "rook", "knight", "bishop"))
    layout_spins = ("*",)

    def _load_task(self, options: dict):
        self.board = build_board(self.scene, "chess_board")
        self.pieces = [
            build_piece(self.scene, spec, sapien.Pose([BOARD_X + x, y, BOARD_TOP], yaw_quat(TURN[k]).tolist()))
            for k, (spec, (x, y, _)) in enumerate(zip(PIECES, HOME.tolist(), strict=True))
        ]

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        yaw, local = sample_layout(self.variation[env_idx], self.device)
        board = Pose.create_from_pq(torch.tensor([BOARD_X, 0.0, BOARD_TOP]).expand(b, -1), yaw_quat(yaw))
        self.board.set_pose(board)
        world = points_to_world(board, local)
        for k, piece in enumerate(self.pieces):
            piece.set_pose(Pose.create_from_pq(world[:, k], yaw_quat(yaw + float(TURN[k]))))
            piece.set_linear_velocity(torch.zeros(b, 3))
            piece.set_angular_velocity(torch.zeros(b, 3))

    def object_class(self, name: str) -> str:
        """A piece's colour and kind (``white_pawn_e`` -> ``white_pawn``)."""
        return SPECS[name].group if name in SPECS else super().object_class(name)

    # ---------------------------------------------------------------------------------------------- success
    def piece_poses(self) -> torch.Tensor:
        """Every piece's raw pose (position, wxyz quaternion), (num_envs, 32, 7). On the CPU it is read from the
        entities in one pass: ``Actor.pose`` builds a tensor per actor, which for 32 pieces, read two or three times a
        step (success, the fall check, the dense reward), cost several times the physics."""
        if self.scene.gpu_sim_enabled:
            return torch.stack([piece.pose.raw_pose for piece in self.pieces], 1)
        raw = [[[*obj.pose.p, *obj.pose.q] for obj in piece._objs] for piece in self.pieces]  # (32, num_envs, 7)
        return torch.tensor(np.array(raw, dtype=np.float32), device=self.device).transpose(0, 1)

    def objects_fallen(self) -> torch.Tensor:
        """Whether a piece has fallen off the table, (num_envs,) (the pieces are the only dynamic objects)."""
        return self.piece_poses()[..., 2].amin(-1) < self.FALLEN_Z

    def _standing(self, raw: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """Whether each piece (``raw``: its pose, ``local``: its origin in the board frame) stands upright on the
        board's top, (num_envs, 32)."""
        q = raw[..., 3:]
        up = quaternion_apply(q, torch.tensor([0.0, 0.0, 1.0], device=q.device).expand(*q.shape[:-1], 3))
        normal = quaternion_apply(self.board.pose.q, torch.tensor([0.0, 0.0, 1.0], device=q.device).expand(len(q), 3))
        return ((up * normal[:, None]).sum(-1) >= UPRIGHT_COS) & (local[..., 2].abs() <= REST_TOL)

    def squares_taken(self, raw: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(home, square), each (num_envs, 32): whether each piece stands on a home square of a piece that looks
        the same (its own or another's, ``SAME_GROUP``) within ``HOME_TOL`` in x and in y in the board frame, the
        nearest such square and no other piece on it; and the index of that nearest square. ``raw``: the pieces'
        poses (``piece_poses``), where the caller has them."""
        raw = self.piece_poses() if raw is None else raw
        local = points_in_frame(self.board.pose, raw[..., :3])  # the pieces' origins (bottom centres)
        home = HOME.to(local.device)
        gap = (local[:, :, None, :2] - home[None, None, :, :2]).abs().amax(-1)  # (B, piece, square)
        gap = gap.masked_fill(~SAME_GROUP.to(local.device), torch.inf)
        square = gap.argmin(-1)  # (``min`` with indices is 100 times slower on the CPU)
        on = (gap.amin(-1) <= HOME_TOL) & self._standing(raw, local)
        count = torch.zeros_like(on, dtype=torch.float).scatter_add(1, square, on.float())
        return on & (count.gather(1, square) == 1), square

    def pieces_grasped(self, raw: torch.Tensor | None = None) -> torch.Tensor:
        """Which pieces the gripper holds, (num_envs, 32): both fingers push on it (``XArm7.grasped``) and it is
        between them, its axis (bottom to top) passing within ``HELD_REACH`` of the TCP. The second test drops the
        contacts PhysX still reports after a reset or a state edit, until the scene is stepped: those of a piece
        held before it (on the CPU they read as a grasp wherever the hand is, if it is turned much as it was)."""
        raw = self.piece_poses() if raw is None else raw
        heights = torch.tensor([KINDS[spec.kind].height for spec in PIECES], device=raw.device)
        up = quaternion_apply(raw[..., 3:], torch.tensor([0.0, 0.0, 1.0], device=raw.device).expand(*raw.shape[:-1], 3))
        rel = self.agent.tcp.pose.p[:, None] - raw[..., :3]
        along = (rel * up).sum(-1).clamp(torch.zeros_like(heights), heights)
        near = torch.linalg.norm(rel - along[..., None] * up, dim=-1) <= HELD_REACH
        return self.agent.grasped(self.pieces) & near

    def evaluate(self):
        raw = self.piece_poses()
        home, _ = self.squares_taken(raw)
        done = home.all(-1)
        success = self.unless_grasped(done, lambda: self.pieces_grasped(raw).any(-1))
        return dict(success=success, pieces_home=home.sum(-1))

    # ------------------------------------------------------------------------------------------ dense reward
    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per piece put home (the pieces off their squares and not held, fewer than the three displaced at
        reset), plus, for the next: 0 before a piece off its square is grasped (distance: the TCP to the nearest
        such piece's lowest grasp point), 1 one held (its bottom to the nearest square free for it), 2 held within
        3 cm of that square horizontally and above it; 9 success (0), 8 at most otherwise."""
        raw = self.piece_poses()
        grasped = self.pieces_grasped(raw)
        home, square = self.squares_taken(raw)
        placed = home & ~grasped
        n = (NUM_DISPLACED - (~placed).sum(-1)).clamp(min=0)
        success = placed.all(-1) & ~grasped.any(-1)
        p = raw[..., :3]
        squares = points_to_world(self.board.pose, HOME.to(self.device))  # (B, 32, 3)
        taken = torch.zeros_like(placed, dtype=torch.float).scatter_add(1, square, placed.float()) > 0
        carrying = grasped.any(-1)
        held = grasped.float().argmax(-1)
        rows = torch.arange(self.num_envs, device=self.device)
        carried = p[rows, held]
        same = SAME_GROUP.to(self.device)[held]  # (B, square)
        free = same & ~taken
        free = torch.where(free.any(-1, keepdim=True), free, same)
        to_squares = torch.linalg.norm(carried[:, None] - squares, dim=-1).masked_fill(~free, torch.inf)
        to_square, goal = to_squares.amin(-1), to_squares.argmin(-1)
        target = squares[rows, goal]
        over = (torch.linalg.norm(carried[:, :2] - target[:, :2], dim=-1) < 0.03) & (carried[:, 2] > target[:, 2])
        middle = p + torch.tensor([0.0, 0.0, LOWEST_GRASP], device=self.device)
        reach = torch.linalg.norm(self.agent.tcp.pose.p[:, None] - middle, dim=-1).masked_fill(placed, torch.inf)
        to_next = reach.amin(-1).nan_to_num(posinf=0.0)
        stage = 3 * n + torch.where(carrying, torch.where(over, 2, 1), 0)
        stages = torch.where(success, 9.0, stage.clamp(max=8).float())
        return stages, torch.where(success, 0.0, torch.where(carrying, to_square, to_next))

    # ------------------------------------------------------------------------------------------- near misses
    def _hold_corner_rook(self) -> None:
        """All pieces home, white's a-file rook held on its square by the gripper as the solver holds it
        (``hold_in_gripper``: the arm put there by inverse kinematics, the fingers closed on it), closing along
        the square's diagonal that meets no other piece."""
        all_home()(self)
        rook = self.pieces[0]
        home = np_pose(self.board) * sapien.Pose(HOME[0].tolist())
        yaw = yaw_of(np_pose(self.board).q) + math.pi / 4
        z = grasp_height(KINDS["rook"], [required_height(home.p, self._others(rook.name), yaw)])
        hold_in_gripper(
            self,
            top_down_grasps(home.p + [0.0, 0.0, z], yaw),
            lambda: put_at_rest(rook, self.board, HOME[0].tolist(), yaw_quat(TURN[0]).tolist()),
            lambda box: box.name == rook.name,
            "the grasp of white's a-file rook on its square",
        )

    def near_misses(self) -> list[NearMiss]:
        """All 32 pieces on their home squares, exactly or each 2 cm off in x and y and turned 10 deg, or with two
        white pawns on each other's squares (True); one pawn 3 cm off its square, towards the empty rank; a white
        knight and bishop on each other's squares; a white and a black pawn on each other's squares; the white
        king and queen on each other's squares; a pawn lying on its side on its square; a pawn 3 cm above its
        square; white's a-file rook on its square but still held (False)."""
        e2 = "white_pawn_e"
        return [
            NearMiss("all pieces home", all_home(), True),
            NearMiss("all home, each 2 cm off in x and y, turned 10 deg", all_home(0.02, 0.02, math.radians(10)), True),
            NearMiss("two white pawns on each other's squares", all_home(swap=("white_pawn_d", e2)), True),
            NearMiss("a white pawn 3 cm off its square", all_home(moved={e2: ((0.0, 0.03, 0.0), 0.0)}), False),
            NearMiss("a white knight and bishop swapped", all_home(swap=("white_knight_b", "white_bishop_c")), False),
            NearMiss("a white and a black pawn swapped", all_home(swap=("white_pawn_a", "black_pawn_a")), False),
            NearMiss("the white king and queen swapped", all_home(swap=("white_king", "white_queen")), False),
            NearMiss(
                "a white pawn lying on its side on its square",
                all_home(moved={e2: ((0.0, 0.0, 0.018), -math.pi / 2)}),
                False,
            ),
            NearMiss("a white pawn 3 cm above its square", all_home(moved={e2: ((0.0, 0.0, 0.03), 0.0)}), False),
            NearMiss("white's a-file rook on its square, still held", lambda e: e._hold_corner_rook(), False),
        ]

    # ---------------------------------------------------------------------------------------------- planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        """The table, the board and every piece as its box (3.6 cm square, as tall as the piece)."""
        board = np_pose(self.board, env_index) * sapien.Pose(p=[0.0, 0.0, -BOARD_HALF[2]])
        boxes = [Box(self.board.name, BOARD_HALF, board)]
        for spec, piece in zip(PIECES, self.pieces, strict=True):
            h = KINDS[spec.kind].height / 2
            boxes.append(Box(piece.name, (0.018, 0.018, h), np_pose(piece, env_index) * sapien.Pose(p=[0.0, 0.0, h])))
        return super().planning_obstacles(env_index) + boxes

    def _others(self, name: str, env_index: int = 0) -> list[tuple[np.ndarray, PieceKind]]:
        """Every piece's position (world) and kind but ``name``'s."""
        p = self.piece_poses()[env_index, :, :3].cpu().numpy()
        return [(p[k], KINDS[spec.kind]) for k, spec in enumerate(PIECES) if spec.name != name]

    def task_state(self) -> dict:
        """The board's pose, every piece's pose and home square (world, by name), the displaced pieces (those
        off their squares, in ``PIECES``' order) and, per piece, the other pieces' positions and kinds, for env
        0."""
        raw = self.piece_poses()
        home, _ = self.squares_taken(raw)
        board = np_pose(self.board)
        poses = raw[0].cpu().numpy().astype(np.float64)
        return dict(
            board=board,
            pieces={spec.name: sapien.Pose(poses[k, :3], poses[k, 3:]) for k, spec in enumerate(PIECES)},
            homes={spec.name: (board * sapien.Pose(HOME[k].tolist())).p for k, spec in enumerate(PIECES)},
            displaced=[piece.name for piece, ok in zip(self.pieces, home[0].tolist(), strict=True) if not ok],
            others={spec.name: self._others(spec.name) for spec in PIECES},
        )


def sample_layout(
    variation: torch.Tensor, device: torch.device | str | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """A layout per ``variation`` (b,): the board's yaw (b,), k pi/2 + u (k uniform in 0..3, u in
    [-``BOARD_YAW_JITTER``, ``BOARD_YAW_JITTER``]), and every piece's origin in the board frame (b, 32, 3): on its
    home square, but for the variation's three pieces (``DISPLACED``) on three distinct squares of the centre
    ranks drawn uniformly (on the CPU, with the layout tables; returned on ``device``)."""
    cpu = torch.device("cpu")
    b = len(variation)
    yaw = torch.randint(0, 4, (b,), device=cpu) * (math.pi / 2) + (torch.rand(b, device=cpu) * 2 - 1) * BOARD_YAW_JITTER
    local = HOME.expand(b, -1, -1).clone()
    displaced = torch.tensor(DISPLACED)[variation.cpu()]
    squares = torch.rand(b, len(CENTRE), device=cpu).argsort(-1)[:, :NUM_DISPLACED]
    local[torch.arange(b)[:, None], displaced] = CENTRE[squares]
    return yaw.to(device), local.to(device)


def all_home(
    dx: float = 0.0,
    dy: float = 0.0,
    turn: float = 0.0,
    swap: tuple[str, str] | None = None,
    moved: dict[str, tuple[tuple[float, float, float], float]] | None = None,
) -> Callable[[SetupChessEnv], None]:
    """An edit standing env 0's pieces at rest on their home squares, each ``dx``, ``dy`` off its centre in the
    board frame and turned by ``turn`` (alternately either way); ``swap``: two pieces on each other's squares;
    ``moved``: pieces shifted by (x, y, z) in the board frame from their squares and tipped about the board's x
    axis by an angle (rad)."""

    def edit(env: SetupChessEnv) -> None:
        squares = {spec.name: HOME[k].tolist() for k, spec in enumerate(PIECES)}
        if swap is not None:
            a, b = swap
            squares[a], squares[b] = squares[b], squares[a]
        for k, (spec, piece) in enumerate(zip(PIECES, env.pieces, strict=True)):
            x, y, z = squares[spec.name]
            yaw = float(TURN[k]) + (-1) ** k * turn
            (sx, sy, sz), tip = (moved or {}).get(spec.name, ((0.0, 0.0, 0.0), 0.0))
            q = sapien.Pose(q=[math.cos(tip / 2), math.sin(tip / 2), 0.0, 0.0]) * sapien.Pose(
                q=yaw_quat(torch.tensor(yaw)).tolist()
            )
            put_at_rest(piece, env.board, (x + dx + sx, y + dy + sy, z + sz), q.q.tolist())

    return edit


def required_height(center, others: list[tuple[np.ndarray, PieceKind]], yaw: float) -> float:
    """The lowest TCP height above the board's top at which a top-down grasp at ``center`` (world), its fingers
    open ``FINGER_OPENING`` and closing along (sin yaw, -cos yaw) (``top_down_quat``), clears the ``others``
    (position, kind) by ``XY_MARGIN`` and ``Z_MARGIN``: every slab of the fingers and the hand (``GRIPPER_BANDS``)
    that comes within reach of a part of another piece (taken as round about that piece's axis) above that part;
    at least ``LOWEST_GRASP``."""
    axis = np.array([math.sin(yaw), -math.cos(yaw)])
    across = np.array([math.cos(yaw), math.sin(yaw)])
    need = LOWEST_GRASP
    for xy, kind in others:
        rel = np.asarray(xy[:2]) - np.asarray(center[:2])
        u, v = abs(float(rel @ axis)), abs(float(rel @ across))
        for band in GRIPPER_BANDS:
            gap = math.hypot(max(band.u_lo - u, 0.0, u - band.u_hi), max(v - band.v, 0.0))
            for part in kind.all_parts:
                if gap < part.radius + XY_MARGIN:
                    need = max(need, part.z_range[1] + Z_MARGIN - band.z)
    return need


def grasp_height(kind: PieceKind, needs: list[float]) -> float:
    """The TCP height above the board's top a piece of ``kind`` is held at: midway between ``LOWEST_GRASP`` and
    its highest grasp, or higher where the grasps and placements ``needs`` (``required_height``) want it."""
    return max((LOWEST_GRASP + kind.highest_grasp) / 2, *needs)


def _moves(env: SetupChessEnv, name: str) -> list[list[Move]]:
    """The pick-and-place moves that can take ``name`` home: for each closing axis at the piece (the board's two
    axes and two diagonals) and at its square whose grasp heights fit the piece (``required_height`` at most its
    highest grasp), pairs with the piece turned by a quarter turn or none first, lowest grasp first: above the
    piece, onto it, lift, above the square, lower onto it; one per flip of each grasp."""
    state = env.task_state()
    kind = KINDS[SPECS[name].kind]
    here, home, others = state["pieces"][name].p, state["homes"][name], state["others"][name]
    yaws = [yaw_of(state["board"].q) + m * math.pi / 4 for m in range(4)]
    pick = [required_height(here, others, yaw) for yaw in yaws]
    place = [required_height(home, others, yaw) for yaw in yaws]
    pairs = [
        (abs(i - j) % 2, max(pick[i], place[j]), i, j)
        for i in range(4)
        for j in range(4)
        if max(pick[i], place[j]) <= kind.highest_grasp
    ]
    out = []
    for _, need, i, j in sorted(pairs):
        z = grasp_height(kind, [need])
        transit = BOARD_TOP + TRANSIT_CLEAR + z
        for grasp in top_down_grasps(here + [0.0, 0.0, z], yaws[i]):
            for lower in top_down_grasps(home + [0.0, 0.0, z + PLACE_DROP], yaws[j]):
                out.append(
                    [
                        Move(f"above_{name}", sapien.Pose([*here[:2], transit], grasp.q)),
                        Move(f"grasp_{name}", grasp, collision=False, linear=True),
                        Move(f"lift_{name}", sapien.Pose([*here[:2], transit], grasp.q), False, True),
                        Move(f"above_home_{name}", sapien.Pose([*home[:2], transit], lower.q), ignore=(name,)),
                        Move(f"lower_{name}", lower, collision=False, linear=True),
                    ]
                )
    return out


@register_solver("ManiLong-SetupChess-v1")
def solve_setup_chess(env: SetupChessEnv, ex) -> None:
    """RLBench's five waypoints per displaced piece, with the fingers open 4 cm: above the piece, onto it and
    close, lift, above its home square, lower it onto the square and open; then the hand rises. The fingers close
    along whichever of the board's axes and diagonals clears the neighbouring pieces (at home squares a diagonal:
    a square's four edge neighbours stand 1.2 cm from its piece's base), at a height on the piece that keeps the
    hand above the pieces it passes over (``required_height``); of those, the first whose moves the arm can make
    as straight lines, else the first it can make. The transit moves are straight lines where there is one
    (``go``), so that the arm comes over the square in the configuration the lowering was checked from. The piece,
    not the TCP, is brought over its square (``aim_held``)."""
    ex.set_gripper(OPEN_ACTION, label="open_to_4cm")
    for name in env.task_state()["displaced"]:
        piece = env.pieces[list(SPECS).index(name)]
        candidates = _moves(env, name)
        if not candidates:
            raise SolverFailed(f"{name}: no grasp clears the neighbouring pieces at the piece and at its square")
        k, _ = choose_feasible(ex, candidates)
        above, grasp, up, above_home, lower = candidates[k]
        go(ex, [above.pose], above.label)
        ex.move(grasp.pose, linear=True, collision=False, label=grasp.label)
        ex.close_gripper(label=f"close_{name}")
        lift(ex, up.pose, name)
        home = env.task_state()["homes"][name]
        tcp = aim_held(ex, piece, home + [0.0, 0.0, PLACE_DROP])
        go(ex, [sapien.Pose([*tcp[:2], above_home.pose.p[2]], above_home.pose.q)], above_home.label, ignore=(name,))
        ex.move(sapien.Pose(tcp, lower.pose.q), linear=True, collision=False, label=lower.label)
        ex.set_gripper(OPEN_ACTION, label=f"release_{name}")
        release_and_retreat(ex, [0.0, 0.0, RETREAT], name, release=False)
