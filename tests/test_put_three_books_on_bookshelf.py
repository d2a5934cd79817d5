import math

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch
from scene_probes import hold_still

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.bookshelf import (
    BOOK_HALF,
    CEILING,
    FRONT_X,
    INNER_BACK_X,
    INNER_HALF_WIDTH,
    LEVEL_TOPS,
    REST_HALF,
    SHELF_DEPTH,
    SHELF_HEIGHT,
    SHELF_WIDTH,
    TOP_VOLUME,
    bookshelf_boxes,
)
from manilong_ms.tasks.base import ROBOT_BASE, np_pose
from manilong_ms.tasks.long_horizon.put_three_books_on_bookshelf import (
    GRIP_DEPTH,
    ORDER,
    OVERHANG,
    PAD_REACH,
    PLACE_OVERHANG,
    PUSH_IN,
    REST_X,
    REST_Y,
    REST_YAW_RANGE,
    SHELF_X,
    SHELF_Y,
    SHELF_YAW_RANGE,
    STAGGER,
    books_at,
    sample_layout,
    stack_slot,
)
from manilong_ms.tasks.sampling import boxes_overlap, yaw_of

TASK = "ManiLong-PutThreeBooksOnBookshelf-v1"
HAND_HALF_LENGTH = 0.104  # the Franka hand reaches this far from the TCP along the fingers' closing axis
FINGER_BODY_BEHIND_TIPS = 0.0142  # the closed fingers' bodies, wider than the pads, start this far behind the tips


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _yaws(q: torch.Tensor) -> np.ndarray:
    return np.array([yaw_of(row) for row in q.tolist()])


def test_layouts_stay_in_their_ranges_and_the_pile_clear_of_the_bookshelf():
    torch.manual_seed(0)
    n = 2000
    layout = sample_layout(n)
    shelf, rest = layout["bookshelf"], layout["book_rest"]
    assert (shelf.p[:, 0] >= SHELF_X[0] - 1e-6).all() and (shelf.p[:, 0] <= SHELF_X[1] + 1e-6).all()
    assert (rest.p[:, 0] >= REST_X[0] - 1e-6).all() and (rest.p[:, 0] <= REST_X[1] + 1e-6).all()
    assert (rest.p[:, 1].abs() >= REST_Y[0] - 1e-6).all() and (rest.p[:, 1].abs() <= REST_Y[1] + 1e-6).all()
    away = -torch.sign(rest.p[:, 1]) * shelf.p[:, 1]
    assert (away >= SHELF_Y[0] - 1e-6).all() and (away <= SHELF_Y[1] + 1e-6).all(), "the bookshelf on the other side"
    assert {1.0, -1.0} == set(torch.sign(rest.p[:, 1]).tolist()), "the pile on either side"
    assert np.abs(_yaws(shelf.q)).max() <= SHELF_YAW_RANGE + 1e-5
    assert torch.allclose(rest.p[:, 2], torch.tensor(REST_HALF[2]))
    bearing = np.arctan2(rest.p[:, 1].numpy() - ROBOT_BASE.p[1], rest.p[:, 0].numpy() - ROBOT_BASE.p[0])
    assert np.abs(np.angle(np.exp(1j * (_yaws(rest.q) - bearing)))).max() <= REST_YAW_RANGE + 1e-5
    # the pile (rest and books) never meets the bookshelf's footprint grown by 1 cm
    half = torch.tensor([SHELF_DEPTH / 2 + 0.01, SHELF_WIDTH / 2 + 0.01, SHELF_HEIGHT / 2])
    centre = shelf.p + torch.tensor([0.0, 0.0, SHELF_HEIGHT / 2])
    hits = boxes_overlap(rest.p, rest.q, torch.tensor(REST_HALF), centre, shelf.q, half)
    for k in range(3):
        book = layout[f"book{k}"]
        hits |= boxes_overlap(book.p, book.q, torch.tensor(BOOK_HALF), centre, shelf.q, half)
    assert not hits.any()


def test_the_pile_is_staggered_towards_the_robot_and_stands():
    torch.manual_seed(1)
    layout = sample_layout(500)
    rest = layout["book_rest"]
    spines = []
    for level, k in enumerate(reversed(ORDER)):  # bottom to top
        book = layout[f"book{k}"]
        local = (rest.inv() * book).p  # rest frame, z from the rest box's centre
        assert torch.allclose(local[:, 2], torch.tensor(REST_HALF[2] + (2 * level + 1) * BOOK_HALF[2]), atol=1e-5)
        spines.append(local[:, 0] - BOOK_HALF[0])
    spines = torch.stack(spines, 1)
    torch.testing.assert_close(spines[:, 0], torch.full((500,), -REST_HALF[0] - OVERHANG), atol=2e-3, rtol=0)
    torch.testing.assert_close(spines.diff(dim=1), torch.full((500, 2), -STAGGER), atol=4e-3, rtol=0)
    # the pads (GRIP_DEPTH + PAD_REACH in from the spine) stay in front of what lies under the grasped book
    assert OVERHANG - GRIP_DEPTH - PAD_REACH >= 0.006 and STAGGER - GRIP_DEPTH - PAD_REACH >= 0.011
    # the pile's centre of mass (and the upper books' on the ones below them) is inside its support's edge
    centres = spines + BOOK_HALF[0]
    assert (centres.mean(1) > -REST_HALF[0] + 0.015).all()
    assert (centres[:, 1:].mean(1) > spines[:, 0] + 0.015).all() and (centres[:, 2] > spines[:, 1] + 0.015).all()
    # the hand, 20.8 cm long across the held book, clears the table at the bottom book
    assert 2 * REST_HALF[2] + BOOK_HALF[2] - HAND_HALF_LENGTH > 0.02


def test_the_top_volume_is_the_top_level_of_the_bookshelf():
    boxes = {name: (np.array(half), np.array(centre)) for name, half, centre in bookshelf_boxes()}
    top_of = {name: c[2] + h[2] for name, (h, c) in boxes.items()}
    bottom_of = {name: c[2] - h[2] for name, (h, c) in boxes.items()}
    assert (top_of["base"], top_of["shelf_middle"], top_of["shelf_upper"]) == pytest.approx(LEVEL_TOPS)
    assert LEVEL_TOPS == pytest.approx((0.03, 0.17, 0.31)) and CEILING == pytest.approx(bottom_of["top"])
    assert np.diff([*LEVEL_TOPS, CEILING]) - 0.015 * np.array([1, 1, 0]) == pytest.approx([0.125] * 3)
    low, high = TOP_VOLUME
    assert low == pytest.approx((FRONT_X, -INNER_HALF_WIDTH, LEVEL_TOPS[2]))
    assert high == pytest.approx((INNER_BACK_X, INNER_HALF_WIDTH, CEILING))
    back_h, back_c = boxes["back"]
    left_h, left_c = boxes["left"]
    assert back_c[0] - back_h[0] == pytest.approx(INNER_BACK_X) and left_c[1] - left_h[1] == pytest.approx(high[1])
    assert all(c[0] - h[0] >= FRONT_X - 1e-9 for h, c in boxes.values()), "nothing sticks out of the front"
    # three books fit under the ceiling with room for the last one's insertion, and pushed in they fit the depth
    assert LEVEL_TOPS[2] + 4 * 2 * BOOK_HALF[2] < CEILING
    assert FRONT_X + PUSH_IN + 2 * BOOK_HALF[0] < INNER_BACK_X - 0.03
    # the pads stay 1 cm out of the front at the release, the closed fingers' bodies out of it at the push
    assert PLACE_OVERHANG - GRIP_DEPTH - PAD_REACH >= 0.01 and PUSH_IN < FINGER_BODY_BEHIND_TIPS


def test_a_pile_of_books_on_the_top_shelf_stands_and_the_volume_ends_at_the_front(env):
    u = env.unwrapped
    env.reset(seed=2)
    assert u.evaluate()["books_on_shelf"].tolist() == [0]
    pushed = {k: (x, 0.0, z) for k, (x, z) in zip(ORDER, map(stack_slot, range(3)), strict=True)}
    books_at(pushed)(u)
    assert u.evaluate()["success"].all()
    info = hold_still(env, 20)
    assert info["success"].all(), "the pile on the shelf must stand"
    assert u.stage_progress()[0].tolist() == [9.0]
    shelf = np_pose(u.bookshelf)
    for k, (x, y, z) in pushed.items():
        local = shelf.inv() * np_pose(u.books[k])
        assert local.p == pytest.approx([x, y, z], abs=2e-3)
    # the top book's centre just in front of the front plane, then just under the ceiling
    top = ORDER[-1]
    x, _, z = pushed[top]
    for p, inside in (((FRONT_X - 0.001, 0.0, z), False), ((FRONT_X + 0.001, 0.0, z), True)):
        books_at({top: p})(u)
        assert u.evaluate()["books_on_shelf"].tolist() == [2 + inside]
    books_at({top: (x, 0.0, CEILING + 0.001)})(u)
    assert u.evaluate()["books_on_shelf"].tolist() == [2]


def test_task_state_grasps_the_top_book_by_the_middle_of_its_spine(env):
    u = env.unwrapped
    env.reset(seed=3)
    state = u.task_state()
    assert state["order"] == ["book2", "book1", "book0"]
    top = state["books"]["book2"]
    assert top.p[2] == max(p.p[2] for p in state["books"].values())
    grasp = top.inv() * sapien.Pose(p=state["grasp_points"]["book2"])
    assert grasp.p == pytest.approx([-BOOK_HALF[0] + GRIP_DEPTH, 0.0, 0.0], abs=1e-5)
    names = {box.name for box in u.planning_obstacles()}
    assert {"table", "book_rest", "book0", "book1", "book2", "bookshelf_shelf_upper", "bookshelf_top"} <= names
    stages, distance = u.stage_progress()
    assert float(stages[0]) == 0.0
    tcp = u.agent.tcp.pose.p[0].numpy()
    assert float(distance[0]) == pytest.approx(float(np.linalg.norm(tcp - state["grasp_points"]["book2"])), abs=1e-4)
    assert math.isclose(float(u.rest.pose.p[0, 2]), REST_HALF[2], abs_tol=1e-6)


def test_the_held_probe_fails_only_because_the_book_is_held(env):
    u = env.unwrapped
    env.reset(seed=4)
    probe = next(p for p in u.near_misses() if p.name.endswith("still held"))
    probe.edit(u)
    result = u.evaluate()
    assert result["books_on_shelf"].tolist() == [3], "all three books are in the top level"
    assert u.agent.is_grasping(u.books[ORDER[-1]]).all() and not result["success"].any()
