"""The fridge asset's joint conventions and PutBottleInFridge's start state (what the contract test does not check:
that the top door swings out towards the robot about its vertical hinge on the fridge's right front edge, the success
box rides with the fridge, and where the bottle starts)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.fridge import HANDLE_Y, HINGE_XY, SHELF_TOPS, handle_point
from manilong_ms.tasks.base import ROBOT_BASE, points_in_frame
from manilong_ms.tasks.long_horizon.put_bottle_in_fridge import (
    BOTTLE_X,
    BOTTLE_Y,
    FRIDGE_YAW,
    FRIDGE_YAW_RANGE,
    HANDLE_GRASP_Z,
    PLACE_XY,
    TOP,
)


@pytest.fixture(scope="module")
def env():
    e = gym.make("ManiLong-PutBottleInFridge-v1", obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _in_fridge(u, points) -> np.ndarray:
    return points_in_frame(u.fridge.pose, points)[0].numpy()


def _handle(u) -> torch.Tensor:
    return (u.doors[TOP].pose * Pose.create_from_pq(torch.tensor([handle_point(TOP, HANDLE_GRASP_Z)]))).p


def test_the_top_door_swings_out_towards_the_robot_about_its_right_front_hinge(env):
    u = env.unwrapped
    env.reset(seed=0)
    x, y = HINGE_XY
    hx = handle_point(TOP, HANDLE_GRASP_Z)[0]
    closed = _in_fridge(u, _handle(u))
    np.testing.assert_allclose(closed, [x + hx, y + HANDLE_Y, HANDLE_GRASP_Z], atol=1e-4)
    assert y < 0, "the hinge is on the fridge's right (-y) seen from the front"
    base = ROBOT_BASE.p[:2]
    far = np.linalg.norm(_handle(u)[0, :2].numpy() - base)
    u._set_doors(math.pi / 2)
    assert float(u.top_door_angle()[0]) == pytest.approx(math.pi / 2, abs=1e-4), "positive angles open"
    opened = _in_fridge(u, _handle(u))
    np.testing.assert_allclose(opened, [x - HANDLE_Y, y + hx, HANDLE_GRASP_Z], atol=1e-4)  # out of the front
    assert np.linalg.norm(_handle(u)[0, :2].numpy() - base) < far - 0.2, "it swings towards the robot"
    assert float(u.door_angles()[0, 1 - TOP]) == pytest.approx(0.0, abs=1e-6), "the bottom door stays shut"


def test_the_success_box_rides_with_the_fridge(env):
    u = env.unwrapped
    env.reset(seed=0)
    place = (*PLACE_XY, SHELF_TOPS[0])
    u._set_doors(math.pi / 2)
    u._put_bottle(place)
    assert u.bottle_in_box().all() and u.bottle_in_compartment().all()
    moved = u.fridge.pose.raw_pose.clone()
    moved[:, 0] += 0.3  # the fridge 30 cm further off; the bottle stays where it was
    u.fridge.set_pose(Pose.create(moved))
    assert not u.bottle_in_box().any(), "the box moved away with the fridge"
    u._put_bottle(place)
    assert u.bottle_in_box().all() and u.bottle_in_compartment().all()


def test_the_bottle_starts_upright_in_front_of_the_fridge_with_both_doors_closed(env):
    u = env.unwrapped
    for seed in range(5):
        env.reset(seed=seed)
        assert torch.equal(u.fridge.get_qpos(), torch.zeros(1, 2)), "both doors closed"
        local = _in_fridge(u, u.bottle.pose.p[:, None])[0]
        assert BOTTLE_X[0] - 1e-4 <= local[0] <= BOTTLE_X[1] + 1e-4
        assert BOTTLE_Y[0] - 1e-4 <= local[1] <= BOTTLE_Y[1] + 1e-4
        assert local[2] == pytest.approx(0.0, abs=1e-4), "standing on the table"
        w, qx, qy, _ = u.bottle.pose.q[0].tolist()
        assert 1 - 2 * (qx * qx + qy * qy) > 0.9999, "upright"
        fridge = u.fridge.pose
        yaw = 2 * math.atan2(float(fridge.q[0, 3]), float(fridge.q[0, 0]))
        assert abs(yaw - FRIDGE_YAW) <= FRIDGE_YAW_RANGE + 1e-4, "the open front faces the robot's base"
