"""The dishwasher asset's joint conventions and EmptyDishwasher's start state (what the contract test does not
check: that the door swings down towards the robot about its bottom hinge, the basket slides out of the front
carrying the success volume, where the plate starts and where the solver puts it down)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.dishwasher import (
    DOOR_SIZE,
    HINGE,
    PLATE_BOTTOM,
    PLATE_X,
    PLATE_Z,
    RACK_CENTER,
    SLOT_YS,
    SUCCESS_HALF,
)
from manilong_ms.tasks.base import ROBOT_BASE, points_in_frame
from manilong_ms.tasks.long_horizon.empty_dishwasher import PUT_X, PUT_Y


@pytest.fixture(scope="module")
def env():
    e = gym.make("ManiLong-EmptyDishwasher-v1", obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _local(u, world_point) -> np.ndarray:
    return points_in_frame(u.dishwasher.pose, world_point)[0].numpy()


def test_the_door_swings_down_towards_the_robot_about_its_bottom_hinge(env):
    u = env.unwrapped
    env.reset(seed=0)
    top = torch.tensor([[0.0, 0.0, DOOR_SIZE[2]]])
    closed = _local(u, (u.door.pose * Pose.create_from_pq(top)).p)
    np.testing.assert_allclose(closed, [HINGE[0], 0.0, HINGE[2] + DOOR_SIZE[2]], atol=1e-4)
    u._set_joints(math.pi / 2)
    flat = _local(u, (u.door.pose * Pose.create_from_pq(top)).p)
    np.testing.assert_allclose(flat, [HINGE[0] - DOOR_SIZE[2], 0.0, HINGE[2]], atol=1e-4)
    assert _local(u, u.handle_position())[2] < HINGE[2], "the handle hangs under the opened door"
    robot = torch.tensor(ROBOT_BASE.p[:2])
    assert torch.linalg.norm(u.door.pose.p[0, :2] - robot) > 0.2, "the flat door stays clear of the robot's base"


def test_the_basket_slides_out_of_the_front_carrying_the_success_volume(env):
    u = env.unwrapped
    env.reset(seed=0)
    assert u.plate_in_rack().all() and not u.evaluate()["success"].any()
    back = RACK_CENTER[0] + SUCCESS_HALF[0] - 0.08
    u._put_plate((back, 0.0, PLATE_Z))  # upright at the back of the basket
    assert u.plate_in_rack().all()
    u._set_joints(0.0, rack=0.36)
    np.testing.assert_allclose(_local(u, u.rack.pose.p), [RACK_CENTER[0] - 0.36, 0.0, RACK_CENTER[2]], atol=1e-4)
    assert not u.plate_in_rack().any(), "the plate stayed where it was; the volume moved out with the basket"
    u._put_plate((back - 0.36, 0.0, PLATE_Z))
    assert u.plate_in_rack().all()
    u._put_plate((back - 0.36, 0.0, PLATE_Z + 0.05 + 2 * 0.069))  # above it, clear of the 5 cm volume
    assert not u.plate_in_rack().any()


def test_the_plate_starts_upright_in_a_slot_of_the_closed_dishwasher(env):
    u = env.unwrapped
    slots = set()
    for seed in range(8):
        env.reset(seed=seed)
        assert torch.equal(u.dishwasher.get_qpos(), torch.zeros(1, 2)), "door closed, basket in"
        local = _local(u, u.plate.pose.p)
        assert local[0] == pytest.approx(PLATE_X, abs=1e-4) and local[2] == pytest.approx(PLATE_Z, abs=1e-4)
        assert min(abs(local[1] - y) for y in SLOT_YS) < 1e-4
        slots.add(round(float(local[1]), 3))
        axis = u.plate.pose.to_transformation_matrix()[0, :3, 0]  # the plate's axis: across the basket
        across = u.dishwasher.pose.to_transformation_matrix()[0, :3, 1]
        assert abs(float(axis @ across)) == pytest.approx(1.0, abs=1e-5)
        assert float(u.plate_world_points()[0, :, 2].min()) == pytest.approx(PLATE_BOTTOM, abs=1e-3)
    assert len(slots) > 1, "the slot is sampled"


def test_the_plate_is_put_down_beside_the_door_on_the_side_nearer_the_robot(env):
    u = env.unwrapped
    robot = torch.tensor(ROBOT_BASE.p[:2], dtype=torch.float32)
    for seed in range(8):
        env.reset(seed=seed)
        side = float(u.put_side()[0])
        here = u.put_point()[0, :2]
        other = u.dishwasher_point((PUT_X, -side * PUT_Y, 0.0))[0, :2]
        assert torch.linalg.norm(here - robot) <= torch.linalg.norm(other - robot) + 1e-6
        assert abs(_local(u, u.put_point())[1]) - 0.069 > DOOR_SIZE[1] / 2, "clear of the opened door"
