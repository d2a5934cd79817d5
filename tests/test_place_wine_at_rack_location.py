import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.wine_rack import (
    BOARD,
    BOTTLE_MASS,
    BOTTLE_RADIUS,
    BOTTLE_REST_Z,
    DOWEL_TOP_Z,
    DOWEL_X,
    SIDE_X,
    SLOT_RADIUS,
    SLOT_X,
    SLOT_Z,
    rack_boxes,
)
from manilong_ms.tasks.base import np_pose
from manilong_ms.tasks.sampling import yaw_of
from manilong_ms.tasks.short_horizon.place_wine_at_rack_location import (
    BASE_XY,
    BASE_XY_RANGE,
    BASE_YAW,
    BASE_YAW_RANGE,
    BOTTLE_IN_BASE,
    END_Y,
    GRASP_Z,
    RACK_IN_BASE,
)

TASK = "ManiLong-PlaceWineAtRackLocation-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_the_layout_is_rlbenchs_moved_by_the_sampled_base(env):
    u = env.unwrapped
    variations = set()
    offset = np.subtract(BOTTLE_IN_BASE, RACK_IN_BASE)
    for seed in range(20):
        env.reset(seed=seed)
        rack, bottle = np_pose(u.rack), np_pose(u.bottle)
        yaw = yaw_of(rack.q)
        assert abs(yaw - BASE_YAW) <= BASE_YAW_RANGE + 1e-5
        c, s = math.cos(yaw), math.sin(yaw)
        base_xy = rack.p[:2] - np.array([[c, -s], [s, c]]) @ RACK_IN_BASE
        assert np.all(np.abs(base_xy - BASE_XY) <= np.array(BASE_XY_RANGE) + 1e-5), base_xy
        np.testing.assert_allclose(bottle.p[:2] - rack.p[:2], np.array([[c, -s], [s, c]]) @ offset, atol=1e-5)
        assert bottle.p[2] == pytest.approx(0.0, abs=1e-6) and rack.p[2] == pytest.approx(0.0, abs=1e-6)
        axis = bottle.to_transformation_matrix()[:3, 2]
        assert axis[2] == pytest.approx(1.0, abs=1e-6), "the bottle starts upright"
        variations.add(int(u.variation[0]))
    assert variations == {0, 1, 2}, "all three slots should be chosen"


def test_the_slots_are_the_grooves_and_a_bottle_there_clears_the_side_boards():
    for x in SLOT_X:
        left, right = max(d for d in DOWEL_X if d < x), min(d for d in DOWEL_X if d > x)
        assert abs(x - (left + right) / 2) < 0.003, "each success volume runs along a groove between two dowels"
    sides = [pose.p[0] for _, pose in rack_boxes()[:2]]
    assert sides == pytest.approx(list(SIDE_X))
    assert all(pose.p[2] + half[2] <= DOWEL_TOP_Z[1] + 1e-9 for half, pose in rack_boxes()[:2])
    # at the side boards' top the bottle resting in an outer groove is narrower than at its axis
    half_width = math.sqrt(BOTTLE_RADIUS**2 - (BOTTLE_REST_Z - DOWEL_TOP_Z[1]) ** 2)
    assert min(SLOT_X) - half_width - (SIDE_X[0] + BOARD / 2) > 0.002
    assert SIDE_X[1] - BOARD / 2 - (max(SLOT_X) + half_width) > 0.002
    assert BOTTLE_REST_Z - BOTTLE_RADIUS < SLOT_Z + SLOT_RADIUS, "a resting bottle overlaps its slot's cylinder"


def test_a_bottle_put_in_a_slot_settles_there_and_counts(env):
    u = env.unwrapped
    env.reset(seed=3, options=dict(variation=1))
    assert u.bottle.mass[0].item() == pytest.approx(BOTTLE_MASS, rel=0.02)  # PhysX's cylinders are polygonal
    u._put_bottle(SLOT_X[1], END_Y, BOTTLE_REST_Z + 0.01)
    hold = torch.cat([u.agent.robot.get_qpos()[0, :7], torch.ones(1)])
    for _ in range(30):
        env.step(hold)
    bottom = u._bottle_bottom_local()[0]
    assert bottom[2].item() == pytest.approx(BOTTLE_REST_Z, abs=0.003), "it rests on the two dowels of the groove"
    assert bottom[0].item() == pytest.approx(SLOT_X[1], abs=0.004)
    assert u.evaluate()["success"].all()


def test_task_state_points_at_the_chosen_slot_and_the_bottles_middle(env):
    u = env.unwrapped
    for k in range(3):
        env.reset(seed=5, options=dict(variation=k))
        state = u.task_state()
        rack = np_pose(u.rack)
        assert state["slot"] == k
        np.testing.assert_allclose(state["slot_direction"], rack.to_transformation_matrix()[:3, 1], atol=1e-6)
        assert state["slot_direction"][2] == pytest.approx(0.0, abs=1e-6)
        to_rack = rack.inv().to_transformation_matrix()
        release = to_rack[:3, :3] @ state["release"] + to_rack[:3, 3]
        assert release == pytest.approx([SLOT_X[k], END_Y, release[2]], abs=1e-5)
        slide = state["slide_end"] - state["slide_start"]
        assert np.linalg.norm(slide) == pytest.approx(0.2, abs=1e-5)
        np.testing.assert_allclose(slide / 0.2, state["slot_direction"], atol=1e-5)
        np.testing.assert_allclose(state["grasp_point"], np_pose(u.bottle).p + [0.0, 0.0, GRASP_Z], atol=1e-5)
