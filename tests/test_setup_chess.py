import math

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.chess import BASE_HALF, BOARD_HALF, KINDS, PIECES, SQUARE, square_center
from manilong_ms.tasks.base import ROBOT_BASE, points_in_frame, points_to_world
from manilong_ms.tasks.edits import put_at_rest
from manilong_ms.tasks.long_horizon.setup_chess import (
    BOARD_TOP,
    BOARD_X,
    BOARD_YAW_JITTER,
    CENTRE,
    HOME,
    NUM_DISPLACED,
    NUM_VARIATIONS,
    TURN,
    SetupChessEnv,
    required_height,
    sample_layout,
)
from manilong_ms.tasks.sampling import yaw_of, yaw_quat

TASK = "ManiLong-SetupChess-v1"
RLBENCH_HEIGHTS = {"pawn": 0.062, "rook": 0.054, "knight": 0.071, "bishop": 0.078, "queen": 0.083, "king": 0.088}


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _index(name: str) -> int:
    return next(k for k, spec in enumerate(PIECES) if spec.name == name)


def test_home_squares_and_centre_ranks_are_rlbenchs():
    """RLBench: files at x = -0.1676 + 0.04789 dx, white on y -0.166 / -0.119, black on +0.121 / +0.169, the
    displaced pieces on y = -0.0718 + 0.04789 dy, dy 1..2."""
    assert square_center(0, 0) == pytest.approx((-0.1676, -0.1676), abs=1e-4)
    for color, ys in (("white", [-0.1676, -0.1197]), ("black", [0.1197, 0.1676])):
        assert sorted({float(HOME[k, 1]) for k, s in enumerate(PIECES) if s.color == color}) == pytest.approx(
            ys, abs=1e-4
        )
    for k, spec in enumerate(PIECES):
        assert float(HOME[k, 0]) == pytest.approx(-0.1676 + SQUARE * spec.file, abs=1e-4)
        assert (spec.rank in (0, 7)) == (spec.kind != "pawn")
    assert len({(s.file, s.rank) for s in PIECES}) == 32
    back = {(s.color, "abcdefgh"[s.file]): s.kind for s in PIECES if s.kind != "pawn"}
    assert back["white", "d"] == back["black", "d"] == "queen" and back["white", "e"] == back["black", "e"] == "king"
    assert [back["white", f] for f in "abc"] == ["rook", "knight", "bishop"]
    assert sorted({round(float(y), 4) for y in CENTRE[:, 1]}) == [-0.0239, 0.0239]
    assert len({tuple(c) for c in CENTRE.tolist()}) == 16
    assert square_center(7, 7)[0] + SQUARE / 2 < BOARD_HALF[0], "every square lies on the 0.419 m board"


def test_piece_kinds_have_rlbenchs_heights_and_footprint_and_distinct_shapes(env):
    tops = {}
    for name, kind in KINDS.items():
        parts = kind.all_parts
        assert max(p.z_range[1] for p in parts) == pytest.approx(RLBENCH_HEIGHTS[name], abs=1e-6)
        assert kind.height == pytest.approx(RLBENCH_HEIGHTS[name])
        assert parts[0].shape == "box" and parts[0].size == BASE_HALF, "the 3.6 cm square base"
        assert all(p.radius <= math.hypot(*BASE_HALF[:2]) + 1e-9 for p in parts), "nothing beyond the footprint"
        for p in parts[1:]:  # every part above the base stays within the base's square in x and y
            reach = p.size[:2] if p.shape == "box" else (p.size[0], p.size[0])
            assert all(abs(c) + r <= BASE_HALF[0] + 1e-9 for c, r in zip(p.center[:2], reach, strict=True)), name
        assert kind.highest_grasp < kind.height, "the fingers grip below the top"
        tops[name] = tuple((p.shape, p.center, p.size) for p in parts[1:])
    assert len(set(tops.values())) == len(KINDS), "every kind has shapes of its own"
    assert len({max(p.z_range[1] for p in KINDS[k].parts) for k in KINDS}) == len(KINDS), "and a height"
    u = env.unwrapped
    for name in ("white_pawn_a", "black_king", "white_knight_b"):
        body = u.pieces[_index(name)]._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        kind = KINDS[PIECES[_index(name)].kind]
        assert body.mass == pytest.approx(kind.mass, rel=0.01), "RLBench's 0.08 kg pawn, 0.11 kg king"
        assert body.cmass_local_pose.p[2] < kind.height / 3, "weighted at the base"
        assert len(body.collision_shapes) == len(kind.all_parts)


def test_sampled_layouts_displace_the_variations_three_pieces_onto_the_centre_ranks_within_reach():
    b = 2000
    torch.manual_seed(0)
    variation = torch.arange(b) % NUM_VARIATIONS
    yaw, local = sample_layout(variation)
    quarter = torch.round(yaw / (math.pi / 2))
    assert (yaw - quarter * math.pi / 2).abs().max() <= BOARD_YAW_JITTER + 1e-6
    assert set((quarter % 4).long().tolist()) == {0, 1, 2, 3}, "either colour near, far, left or right"
    off = (local - HOME).abs().amax(-1) > 1e-6  # (b, 32)
    assert off.sum(-1).tolist() == [NUM_DISPLACED] * b, "three displaced pieces in every variation"
    assert SetupChessEnv.num_interactions == 3 * NUM_DISPLACED
    for v, names in enumerate(SetupChessEnv.variation_names):
        shown = {PIECES[k].name for k in off[variation == v].nonzero()[:, 1].tolist()}
        assert shown == set(names.split("+")), f"variation {v} displaces its own three pieces and no others"
    assert {PIECES[k].group for k in off.nonzero()[:, 1].tolist()} == {p.group for p in PIECES}, "every kind moves"
    moved = local[off].reshape(b, NUM_DISPLACED, 3)
    on_centre = (moved[:, :, None] - CENTRE).abs().amax(-1) < 1e-6  # (b, 3, 16)
    assert on_centre.any(-1).all() and on_centre.any(1).any(0).all(), "on the 16 centre squares, all used"
    assert (torch.cdist(moved, moved) + torch.eye(NUM_DISPLACED) > 0.04).all(), "on distinct squares"
    # every square the robot reaches into, at every sampled yaw, within the xArm7's top-down reach and out of
    # its base's way; the board's edge 0.1 m from the base's axis or more
    board = Pose.create_from_pq(torch.tensor([BOARD_X, 0.0, BOARD_TOP]).expand(b, -1), yaw_quat(yaw))
    squares = torch.cat([HOME, CENTRE])
    reach = torch.linalg.norm(points_to_world(board, squares)[..., :2] - torch.tensor(ROBOT_BASE.p[:2]), dim=-1)
    assert 0.15 < reach.min() and reach.max() < 0.62, (reach.min(), reach.max())
    t = torch.linspace(-1, 1, 41)
    edge = torch.cat([torch.stack([t, s * torch.ones_like(t)], -1) for s in (-1, 1)])
    edge = torch.cat([edge, edge.flip(-1)]) * BOARD_HALF[0]
    rim = points_to_world(board, torch.cat([edge, torch.zeros(len(edge), 1)], -1))
    assert torch.linalg.norm(rim[..., :2] - torch.tensor(ROBOT_BASE.p[:2]), dim=-1).min() > 0.1


def test_a_reset_lays_out_the_board_and_reads_the_displaced_pieces(env):
    u: SetupChessEnv = env.unwrapped
    for seed in range(3):
        env.reset(seed=seed)
        torch.testing.assert_close(u.board.pose.p[0], torch.tensor([BOARD_X, 0.0, BOARD_TOP]))
        local = points_in_frame(u.board.pose, u.piece_poses()[..., :3])[0]
        at_home = (local - HOME).abs().amax(-1) < 1e-5
        assert int(at_home.sum()) == 32 - NUM_DISPLACED
        displaced = [spec.name for spec, ok in zip(PIECES, at_home.tolist(), strict=True) if not ok]
        assert u.task_state()["displaced"] == displaced
        board_yaw = yaw_of(u.board.pose.q[0].tolist())
        for k, piece in enumerate(u.pieces):
            turn = (yaw_of(piece.pose.q[0].tolist()) - board_yaw - float(TURN[k]) + math.pi) % (2 * math.pi) - math.pi
            assert abs(turn) < 1e-4, "upright and turned as at home, the knights' heads to the other side"
        assert u.evaluate()["pieces_home"].tolist() == [29] and u.stage_progress()[0].tolist() == [0.0]
        # put the displaced pieces home one by one: 3 stages each, success with the last
        for n, name in enumerate(displaced, 1):
            k = _index(name)
            put_at_rest(u.pieces[k], u.board, HOME[k].tolist(), yaw_quat(TURN[k]).tolist())
            assert u.stage_progress()[0].tolist() == [9.0 if n == NUM_DISPLACED else 3.0 * n]
            assert bool(u.evaluate()["success"][0]) == (n == NUM_DISPLACED)


def test_every_home_square_has_a_grasp_clear_of_its_neighbours_and_only_across_a_diagonal():
    """The solver's gripper model (``required_height``) on the starting position: at every home square some
    closing axis lets the fingers down between the neighbours at a height the piece can be held at, while the
    board's own axes, where a neighbour stands 1.2 cm from the base on that axis, do not for a pawn."""
    board = np.array([BOARD_X, 0.0])
    homes = [board + HOME[k, :2].numpy() for k in range(len(PIECES))]
    for k, spec in enumerate(PIECES):
        others = [(homes[j], KINDS[s.kind]) for j, s in enumerate(PIECES) if j != k]
        needs = [required_height(homes[k], others, m * math.pi / 4) for m in range(4)]
        highest = KINDS[spec.kind].highest_grasp
        assert min(needs[1], needs[3]) <= highest, f"{spec.name}: no diagonal grasp ({needs})"
        if spec.kind == "pawn":  # (a taller piece may be held high enough for the fingers to pass over a pawn)
            assert min(needs[0], needs[2]) > highest, f"{spec.name}: a finger would come down on a neighbour"


def test_a_held_piece_on_its_square_reads_grasped_and_not_after_a_reset(env):
    u: SetupChessEnv = env.unwrapped
    env.reset(seed=0)
    u._hold_corner_rook()
    home, _ = u.squares_taken()
    assert home.all(), "the rook stands on its square"
    assert u.pieces_grasped()[0].tolist() == [k == 0 for k in range(32)]
    assert not u.evaluate()["success"].any()
    env.reset(seed=1)
    assert u.agent.grasped(u.pieces)[0, 0], "PhysX still reports the held rook's contacts ..."
    assert not u.pieces_grasped().any(), "... which the hand, far from it now, does not hold"
