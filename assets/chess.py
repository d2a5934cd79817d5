"""The chess set of SetupChess (RLBench ``setup_chess``): a kinematic board with a checker pattern and 32 pieces,
convex proxies of RLBench's at its heights and footprint.

Board frame: the origin is at the centre of the board's top face, +x along the ranks (file a to h), +y along the
files (rank 1 to 8: white's side is -y), +z up. Square (file f, rank r), both 0..7, has its centre at
((f - 3.5) ``SQUARE``, (r - 3.5) ``SQUARE``), RLBench's x = -0.1676 + 0.04789 dx.

Piece frame: the origin is at the centre of the bottom of the base, +z up. Every piece is one dynamic rigid body:
a square base 3.6 x 3.6 cm (RLBench's footprint) and 1.2 cm tall, holding half the piece's mass (real pieces are
weighted at the base), a round body 2.2 cm across, and a top of its kind, every part a collision and a visual
shape: the pawn a ball, the rook a wide crown, the knight a head jutting out along the piece's +x, the bishop a
rounded mitre (a capsule), the queen a collar and a ball, the king a collar and a cross. The kinds also differ in
height, RLBench's: pawn 6.2 cm, rook 5.4, knight 7.1, bishop 7.8, queen 8.3, king 8.8. RLBench's pieces are
3.6 cm cuboids for physics (a mesh for show); a body narrower than the base leaves room for the fingers between
neighbouring pieces on the board (1.19 cm between two bases, 2.6 cm between two bodies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor

from manilong_ms.assets.primitives import UPRIGHT

SQUARE = 0.04789  # RLBench's square
BOARD_HALF = (0.2095, 0.2095, 0.011)  # RLBench's 0.419 x 0.419 x 0.022 m board
TILE_THICKNESS = 0.0005  # the squares' visual tiles on the board's top face
FILES = "abcdefgh"
BACK_RANK = ("rook", "knight", "bishop", "queen", "king", "bishop", "knight", "rook")
BASE_HALF = (0.018, 0.018, 0.006)
BODY_RADIUS = 0.011
BASE_MASS_FRACTION = 0.5
PIECE_FRICTION = 1.0
PIECE_COLORS = {"white": (0.93, 0.9, 0.82), "black": (0.1, 0.1, 0.1)}
BOARD_COLOR = (0.3, 0.18, 0.1)  # the frame round the squares
LIGHT_SQUARE, DARK_SQUARE = (0.87, 0.77, 0.58), (0.55, 0.36, 0.2)


@dataclass(frozen=True)
class Part:
    """One shape of a piece, in the piece frame: a box (``size``: half extents), a vertical cylinder or capsule
    (``size``: radius, half length of the straight part) or a ball (``size``: radius), centred at ``center``."""

    shape: str
    center: tuple[float, float, float]
    size: tuple[float, ...]

    @property
    def volume(self) -> float:
        if self.shape == "box":
            return 8 * math.prod(self.size)
        if self.shape == "ball":
            return 4 / 3 * math.pi * self.size[0] ** 3
        r, half = self.size
        return math.pi * r * r * 2 * half + (4 / 3 * math.pi * r**3 if self.shape == "capsule" else 0.0)

    @property
    def radius(self) -> float:
        """How far the part reaches from the piece's axis."""
        if self.shape == "box":
            x, y, _ = self.center
            return math.hypot(abs(x) + self.size[0], abs(y) + self.size[1])
        return math.hypot(*self.center[:2]) + self.size[0]

    @property
    def z_range(self) -> tuple[float, float]:
        """The lowest and highest points of the part above the piece's bottom."""
        z = self.center[2]
        reach = {"box": self.size[-1], "ball": self.size[0], "cylinder": self.size[-1]}.get(self.shape, sum(self.size))
        return z - reach, z + reach


def _body(top: float) -> Part:
    """The round body from the base's top to ``top``."""
    bottom = 2 * BASE_HALF[2]
    return Part("cylinder", (0.0, 0.0, (bottom + top) / 2), (BODY_RADIUS, (top - bottom) / 2))


def _cylinder(bottom: float, top: float, radius: float) -> Part:
    return Part("cylinder", (0.0, 0.0, (bottom + top) / 2), (radius, (top - bottom) / 2))


@dataclass(frozen=True)
class PieceKind:
    """A kind of piece: its height and mass (RLBench's), its parts above the base, and the highest a top-down
    grasp may hold it (``highest_grasp``, the TCP above the piece's bottom: 4 mm below the top of the round part
    the pads close on, so that they hold 1.35 cm of it or more; the knight's 1 cm below its head)."""

    name: str
    height: float
    mass: float
    parts: tuple[Part, ...]
    highest_grasp: float

    @property
    def all_parts(self) -> tuple[Part, ...]:
        return (Part("box", (0.0, 0.0, BASE_HALF[2]), BASE_HALF), *self.parts)


KINDS = {
    kind.name: kind
    for kind in (
        PieceKind("pawn", 0.062, 0.08, (_body(0.050), Part("ball", (0.0, 0.0, 0.054), (0.008,))), 0.046),
        PieceKind("rook", 0.054, 0.085, (_body(0.042), _cylinder(0.042, 0.054, 0.014)), 0.050),
        PieceKind(
            "knight", 0.071, 0.09, (_body(0.050), Part("box", (0.004, 0.0, 0.0605), (0.012, 0.0065, 0.0105))), 0.040
        ),
        PieceKind("bishop", 0.078, 0.095, (_body(0.058), Part("capsule", (0.0, 0.0, 0.064), (0.008, 0.006))), 0.054),
        PieceKind(
            "queen",
            0.083,
            0.10,
            (_body(0.062), _cylinder(0.062, 0.0725, 0.013), Part("ball", (0.0, 0.0, 0.0775), (0.0055,))),
            0.0685,
        ),
        PieceKind(
            "king",
            0.088,
            0.11,
            (
                _body(0.066),
                _cylinder(0.066, 0.074, 0.013),
                Part("box", (0.0, 0.0, 0.081), (0.002, 0.002, 0.007)),
                Part("box", (0.0, 0.0, 0.083), (0.002, 0.006, 0.002)),
            ),
            0.070,
        ),
    )
}


@dataclass(frozen=True)
class PieceSpec:
    """One of the 32 pieces: its name (colour, kind and, where the side has more than one, its home file:
    ``white_pawn_e``, ``black_rook_h``; RLBench's says king- or queen-side), colour, kind and home square."""

    name: str
    color: str
    kind: str
    file: int
    rank: int

    @property
    def group(self) -> str:
        """The pieces that look the same: colour and kind (``white_pawn``)."""
        return f"{self.color}_{self.kind}"


def _side(color: str, back: int, front: int) -> list[PieceSpec]:
    pieces = []
    for f, kind in enumerate(BACK_RANK):
        name = f"{color}_{kind}" if kind in ("queen", "king") else f"{color}_{kind}_{FILES[f]}"
        pieces.append(PieceSpec(name, color, kind, f, back))
    return pieces + [PieceSpec(f"{color}_pawn_{FILES[f]}", color, "pawn", f, front) for f in range(8)]


PIECES: tuple[PieceSpec, ...] = (*_side("white", 0, 1), *_side("black", 7, 6))
"""the 32 pieces in a fixed order: white's back rank from a to h, white's pawns, then black's"""


def square_center(file: int, rank: int) -> tuple[float, float]:
    """The centre of square (``file``, ``rank``), both 0..7, in the board frame."""
    return (file - 3.5) * SQUARE, (rank - 3.5) * SQUARE


def _material(color) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*color, 1.0])


def build_board(scene: ManiSkillScene, name: str = "chess_board") -> Actor:
    """The board, one kinematic box (kinematic, not static, so that it can be re-posed per env), its origin at the
    centre of its top face, with 64 thin visual tiles on that face (a1 dark)."""
    builder = scene.create_actor_builder()
    below = sapien.Pose(p=[0.0, 0.0, -BOARD_HALF[2]])
    builder.add_box_collision(below, BOARD_HALF)
    builder.add_box_visual(below, BOARD_HALF, material=_material(BOARD_COLOR))
    light, dark = _material(LIGHT_SQUARE), _material(DARK_SQUARE)
    half = (SQUARE / 2, SQUARE / 2, TILE_THICKNESS / 2)
    for f in range(8):
        for r in range(8):
            pose = sapien.Pose(p=[*square_center(f, r), TILE_THICKNESS / 2])
            builder.add_box_visual(pose, half, material=dark if (f + r) % 2 == 0 else light)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, 2 * BOARD_HALF[2]])
    return builder.build_kinematic(name=name)


def build_piece(scene: ManiSkillScene, spec: PieceSpec, initial_pose: sapien.Pose) -> Actor:
    """A dynamic piece of ``spec``'s kind and colour, in every sub-scene (the colours do not differ per env): its
    parts as collision and visual shapes, half its mass in the base and half spread over the rest by volume,
    friction ``PIECE_FRICTION``."""
    kind = KINDS[spec.kind]
    base, *rest = kind.all_parts
    densities = [BASE_MASS_FRACTION * kind.mass / base.volume]
    densities += [(1 - BASE_MASS_FRACTION) * kind.mass / sum(p.volume for p in rest)] * len(rest)
    builder = scene.create_actor_builder()
    physics = sapien.physx.PhysxMaterial(PIECE_FRICTION, PIECE_FRICTION, 0.0)
    look = _material(PIECE_COLORS[spec.color])
    for part, density in zip(kind.all_parts, densities, strict=True):
        if part.shape == "box":
            pose = sapien.Pose(p=part.center)
            builder.add_box_collision(pose, part.size, material=physics, density=density)
            builder.add_box_visual(pose, part.size, material=look)
        elif part.shape == "ball":
            pose = sapien.Pose(p=part.center)
            builder.add_sphere_collision(pose, part.size[0], material=physics, density=density)
            builder.add_sphere_visual(pose, part.size[0], material=look)
        else:  # SAPIEN's cylinders and capsules lie along x: turned upright
            pose = sapien.Pose(p=part.center, q=UPRIGHT)
            add_collision = (
                builder.add_cylinder_collision if part.shape == "cylinder" else builder.add_capsule_collision
            )
            add_visual = builder.add_cylinder_visual if part.shape == "cylinder" else builder.add_capsule_visual
            add_collision(pose, *part.size, material=physics, density=density)
            add_visual(pose, *part.size, material=look)
    builder.initial_pose = initial_pose
    return builder.build(name=spec.name)
