import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.shape_sorter import (
    CLEARANCE,
    HOLES,
    INTERIOR_HALF,
    MIN_COLLISION_WIDTH,
    PLATE_HALF,
    SHAPE_NAMES,
    WALL_HALF_OUTER,
    WALL_THICKNESS,
    convex_partition,
    hole_outline,
    plate_pieces,
    polygon_width,
    shape_specs,
)
from manilong_ms.tasks.sampling import yaw_of
from manilong_ms.tasks.short_horizon.place_shape_in_shape_sorter import (
    SHAPE_MIN_DIST,
    SHAPE_SPAWN_HIGH,
    SHAPE_SPAWN_LOW,
    SORTER_XY,
    SORTER_XY_RANGE,
    SORTER_YAW_RANGE,
    _symmetric_turns,
)

TASK = "ManiLong-PlaceShapeInShapeSorter-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _edge_points(polygon: np.ndarray, n: int = 40) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
    return np.vstack([a + (b - a) * t for a, b in zip(polygon, np.roll(polygon, -1, 0), strict=True)])


def _distance_to_boundary(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    out = np.full(len(points), np.inf)
    for a, b in zip(polygon, np.roll(polygon, -1, 0), strict=True):
        t = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        out = np.minimum(out, np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1))
    return out


def _in_shape_frame(name: str) -> np.ndarray:
    """The shape's outline placed at its hole, in the sorter frame."""
    x, y, yaw = HOLES[name]
    c, s = math.cos(yaw), math.sin(yaw)
    return shape_specs()[name].outline @ np.array([[c, s], [-s, c]]) + [x, y]


def test_the_layout_stays_in_its_ranges(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        sorter = u.sorter.pose
        assert np.all(np.abs(sorter.p[0, :2].numpy() - SORTER_XY) <= np.array(SORTER_XY_RANGE) + 1e-6)
        assert abs(yaw_of(sorter.q[0].tolist())) <= SORTER_YAW_RANGE + 1e-6
        xy = torch.stack([shape.pose.p[0, :2] for shape in u.shapes])
        low, high = torch.tensor(SHAPE_SPAWN_LOW), torch.tensor(SHAPE_SPAWN_HIGH)
        assert (xy >= low - 1e-6).all() and (xy <= high + 1e-6).all()
        gaps = torch.cdist(xy, xy) + torch.eye(len(SHAPE_NAMES))
        assert gaps.min() >= SHAPE_MIN_DIST - 1e-6
        for shape, spec in zip(u.shapes, u.specs, strict=True):
            assert float(shape.pose.p[0, 2]) == pytest.approx(spec.height / 2), "shapes stand on the table"
            assert abs(float(shape.pose.q[0, 1])) + abs(float(shape.pose.q[0, 2])) < 1e-6, "upright"
        variations.add(int(u.variation[0]))
    assert variations == set(range(5)), "every shape should be asked for"


def test_the_shapes_are_tiled_by_their_convex_pieces():
    for spec in shape_specs().values():
        assert sum(_area(p) for p in spec.pieces) == pytest.approx(_area(spec.outline), rel=1e-9)
        for piece in spec.pieces:
            turns = np.cross(np.roll(piece, -1, 0) - piece, np.roll(piece, -2, 0) - np.roll(piece, -1, 0))
            assert (turns >= -1e-12).all(), f"{spec.name}: a piece is not convex"


def test_every_hole_clears_its_shape_by_the_clearance_and_lies_over_the_interior():
    inner_wall = WALL_HALF_OUTER - WALL_THICKNESS
    for name in SHAPE_NAMES:
        hole, shape = hole_outline(name), _in_shape_frame(name)
        gap = _distance_to_boundary(_edge_points(shape), hole)
        assert gap.min() == pytest.approx(CLEARANCE, abs=1e-6), name
        assert _area(hole) > _area(shape)
        assert np.abs(hole).max() < min(inner_wall, INTERIOR_HALF) - 0.003, f"{name}: the hole must open inside"
    for i, a in enumerate(SHAPE_NAMES):
        for b in SHAPE_NAMES[i + 1 :]:
            assert _distance_to_boundary(_edge_points(hole_outline(a)), hole_outline(b)).min() > 0.01, (a, b)


def test_the_plate_is_the_square_less_the_holes_exactly():
    square = PLATE_HALF * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    holes = [hole_outline(name) for name in SHAPE_NAMES]
    pieces = convex_partition([square, *holes])
    assert sum(_area(p) for p in pieces) == pytest.approx(4 * PLATE_HALF**2 - sum(_area(h) for h in holes))
    for name in SHAPE_NAMES:  # no piece reaches into a shape standing in its hole
        points = _edge_points(_in_shape_frame(name), 10)
        for piece in pieces:
            edges = np.roll(piece, -1, 0) - piece
            inside = (edges[None, :, 0] * (points[:, None, 1] - piece[None, :, 1])) - (
                edges[None, :, 1] * (points[:, None, 0] - piece[None, :, 0])
            ) > 1e-9
            assert not inside.all(1).any(), f"a plate piece covers part of the {name}"
    collision = plate_pieces(collision=True)
    assert len(collision) <= len(pieces)
    widths = [polygon_width(np.asarray(p.vertices[:, :2])) for p in collision]
    assert min(widths) >= MIN_COLLISION_WIDTH - 1e-9


def test_task_state_points_at_the_chosen_shape_and_its_hole(env):
    u = env.unwrapped
    for variation in range(5):
        env.reset(seed=3, options=dict(variation=variation))
        state = u.task_state()
        assert state["shape"] == variation and state["spec"].name == SHAPE_NAMES[variation]
        np.testing.assert_allclose(state["shape_pose"].p, u.shapes[variation].pose.p[0].numpy(), atol=1e-6)
        hole = u.sorter.pose.p[0].numpy()[:2]
        np.testing.assert_allclose(state["hole"].p[:2], u.target_hole()[0, :2].numpy(), atol=1e-6)
        assert np.linalg.norm(state["hole"].p[:2] - hole) < 0.08
        expected_yaw = HOLES[SHAPE_NAMES[variation]][2] + yaw_of(u.sorter.pose.q[0].tolist())
        assert math.cos(yaw_of(state["hole"].q) - expected_yaw) == pytest.approx(1.0)


@pytest.mark.parametrize("symmetry", [0, 1, 3, 4, 5])
def test_symmetric_turns_are_the_equivalent_turns_smallest_first(symmetry):
    turns = _symmetric_turns(2.5, symmetry)
    assert len(turns) == max(symmetry, 1)
    assert abs(turns[0]) <= (math.pi / symmetry if symmetry else 0.0) + 1e-9
    assert all(abs(a) <= abs(b) for a, b in zip(turns, turns[1:], strict=False))
    for turn in turns if symmetry else []:
        assert math.cos(symmetry * (turn - 2.5)) == pytest.approx(1.0)
