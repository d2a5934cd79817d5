"""The sliding cabinet's joint conventions and SlideCabinetOpenAndPlaceCups' start states (what the contract test does
not check: that each door slides along its own joint towards the other half and uncovers its own half, wide enough
for the hand, that the doors' handles clear each other, where the cabinet and the cup start, and that the variation
picks the door and the half)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.cups import CUP_TOP_RADIUS
from manilong_ms.assets.sliding_cabinet import (
    CABINET_DEPTH,
    CABINET_WIDTH,
    DOOR_LIMITS,
    DOOR_NAMES,
    DOOR_SIDE,
    DOOR_TRAVEL,
    DOOR_WIDTH,
    FLOOR_TOP,
    INNER_HALF_WIDTH,
    door_boxes,
    door_center,
    gap,
    handle_in_door,
    handle_position,
)
from manilong_ms.tasks.base import np_pose, points_in_frame
from manilong_ms.tasks.long_horizon.slide_cabinet_open_and_place_cups import (
    CABINET_XY,
    CABINET_XY_RANGE,
    CABINET_YAW_RANGE,
    CUP_ABS_Y,
    CUP_X,
    DOOR_SLIDE,
    PLACE_X,
    SUCCESS_SLIDE,
    place_y,
)

HAND_WIDTH = 0.205  # the Franka hand across its closing fingers


@pytest.fixture(scope="module")
def env():
    e = gym.make("ManiLong-SlideCabinetOpenAndPlaceCups-v1", obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _in_cabinet(u, world: torch.Tensor) -> np.ndarray:
    return points_in_frame(u.cabinet.pose, world[:, None])[0, 0].numpy()


def _plate_y(u, k: int) -> tuple[float, float]:
    """The cabinet-frame y range door ``k``'s plate covers now."""
    y = _in_cabinet(u, u.doors[k].pose.p)[1]
    return y - DOOR_WIDTH / 2, y + DOOR_WIDTH / 2


def test_each_door_slides_along_its_own_joint_towards_the_other_half_and_uncovers_its_own(env):
    u = env.unwrapped
    env.reset(seed=0)
    assert [j.name for j in u.cabinet.active_joints] == ["left_joint", "right_joint"]
    limits = u.cabinet.get_qlimits()[0].numpy()
    np.testing.assert_allclose(limits, [DOOR_LIMITS, DOOR_LIMITS], atol=1e-6)
    for k, name in enumerate(DOOR_NAMES):
        u._set_doors(0.0, 0.0)
        closed = _in_cabinet(u, u.doors[k].pose.p)
        np.testing.assert_allclose(closed, door_center(k), atol=1e-5)
        lo, hi = _plate_y(u, k)
        assert (lo, hi) == pytest.approx(sorted([DOOR_SIDE[k] * INNER_HALF_WIDTH, -DOOR_SIDE[k] * 0.01]), abs=1e-4)
        u._set_doors(*(DOOR_TRAVEL if i == k else 0.0 for i in range(2)))
        moved = _in_cabinet(u, u.doors[k].pose.p) - closed
        np.testing.assert_allclose(moved, [0.0, -DOOR_SIDE[k] * DOOR_TRAVEL, 0.0], atol=1e-5, err_msg=name)
        other = _in_cabinet(u, u.doors[1 - k].pose.p)
        np.testing.assert_allclose(other, door_center(1 - k), atol=1e-5, err_msg="the other door stays closed")
        # the opened gap is in the door's own half, at its outer side wall, and no plate covers it
        gap_lo, gap_hi = gap(k, DOOR_TRAVEL)
        assert DOOR_SIDE[k] * gap_lo > 0 and DOOR_SIDE[k] * gap_hi > 0
        for j in range(2):
            lo, hi = _plate_y(u, j)
            assert hi <= gap_lo + 1e-4 or lo >= gap_hi - 1e-4, f"door {DOOR_NAMES[j]} covers {name}'s gap"
        bar = (np_pose(u.doors[k]) * sapien.Pose(p=list(handle_in_door(k)))).p
        np.testing.assert_allclose(
            _in_cabinet(u, torch.tensor(bar[None], dtype=torch.float32)), handle_position(k, DOOR_TRAVEL), atol=1e-5
        )


def test_the_solvers_slide_leaves_room_for_the_hand_and_the_handles_clear_the_other_door():
    for k in range(2):
        lo, hi = gap(k, DOOR_SLIDE)
        assert hi - lo == pytest.approx(DOOR_SLIDE) and hi - lo > HAND_WIDTH + 0.03
        assert lo < place_y(k) < hi and abs(place_y(k) - (lo + hi) / 2) < 1e-9
    # fully open, the back (left) door's standoffs stop short of the front (right) door's inner edge, and the
    # front door's inner edge, fully open, short of the back door's standoffs
    standoff = next(half for part, half, _ in door_boxes(0) if part == "standoff")
    front_edge_closed = door_center(1)[1] + DOOR_WIDTH / 2
    assert handle_position(0, DOOR_TRAVEL)[1] - standoff[1] > front_edge_closed + 0.005
    assert handle_position(0)[1] - standoff[1] > front_edge_closed + DOOR_TRAVEL + 0.005
    # both handle bars stand in front of both door plates
    for k in range(2):
        bar_x = handle_position(k)[0]
        assert all(bar_x < door_center(j)[0] - 0.03 for j in range(2))


def test_the_cabinet_and_the_cup_start_within_their_ranges_doors_closed(env):
    u = env.unwrapped
    sides = set()
    for seed in range(8):
        env.reset(seed=seed)
        assert torch.equal(u.cabinet.get_qpos(), torch.zeros(1, 2)), "both doors closed"
        p, q = u.cabinet.pose.p[0].numpy(), u.cabinet.pose.q[0].numpy()
        assert abs(p[0] - CABINET_XY[0]) <= CABINET_XY_RANGE[0] + 1e-6
        assert abs(p[1] - CABINET_XY[1]) <= CABINET_XY_RANGE[1] + 1e-6 and abs(p[2]) < 1e-6
        yaw = 2 * math.atan2(q[3], q[0])
        assert abs(q[1]) < 1e-6 and abs(q[2]) < 1e-6 and abs(yaw) <= CABINET_YAW_RANGE + 1e-6
        cup = u.cup.pose.p[0].numpy()
        assert CUP_X[0] - 1e-6 <= cup[0] <= CUP_X[1] + 1e-6 and abs(cup[2]) < 1e-6
        assert CUP_ABS_Y[0] - 1e-6 <= abs(cup[1]) <= CUP_ABS_Y[1] + 1e-6
        up = u.cup.pose.to_transformation_matrix()[0, :3, 2].numpy()
        assert up[2] > 1 - 1e-6, "the cup stands upright"
        local = _in_cabinet(u, u.cup.pose.p)
        clear = CUP_TOP_RADIUS + 0.02
        outside = local[0] < -CABINET_DEPTH / 2 - clear or abs(local[1]) > CABINET_WIDTH / 2 + clear
        assert outside, "the cup stands clear of the cabinet"
        sides.add(bool(cup[1] > 0))
        assert not u.evaluate()["success"].any()
    assert sides == {True, False}, "the cup stands on either side"


def test_the_variation_picks_the_door_and_the_half(env):
    u = env.unwrapped
    for v in range(2):
        env.reset(seed=0, options=dict(variation=v))
        assert u.task_state()["door"] == v
        np.testing.assert_allclose(_in_cabinet(u, u.handle_positions()), handle_position(v), atol=1e-5)
        for door in range(2):
            for half in range(2):
                opening = [0.0, 0.0]
                opening[door] = DOOR_SLIDE
                u._set_doors(*opening)
                u._put_cup((PLACE_X, DOOR_SIDE[half] * abs(place_y(0)), FLOOR_TOP))
                expected = door == v and half == v
                assert bool(u.evaluate()["success"][0]) == expected, (v, door, half)
        u._put_cup((PLACE_X, DOOR_SIDE[v] * abs(place_y(0)), FLOOR_TOP))
        u._set_doors(*(SUCCESS_SLIDE + 0.005 if i == v else 0.0 for i in range(2)))
        assert bool(u.evaluate()["success"][0]), "just past RLBench's 6 cm"
        u._set_doors(*(SUCCESS_SLIDE - 0.005 if i == v else 0.0 for i in range(2)))
        assert not bool(u.evaluate()["success"][0])
