"""The oven asset's joint conventions and the two oven tasks' start states (what the contract test does not check:
that the door swings down towards the robot about its bottom hinge, the rack slides out of the front, the success
volume rides on the rack, and where the tray starts)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.oven import DOOR_SIZE, FRONT_X, HINGE, OVEN_TOP, RACK_CENTER, RACK_TOP, TRAY_SIZE
from manilong_ms.tasks.base import points_in_frame


@pytest.fixture(scope="module")
def take():
    e = gym.make("ManiLong-TakeTrayOutOfOven-v1", obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _in_oven(u, link_point) -> np.ndarray:
    return points_in_frame(u.oven.pose, link_point)[0].numpy()


def test_the_door_swings_down_towards_the_robot_about_its_bottom_hinge(take):
    u = take.unwrapped
    take.reset(seed=0)
    top = torch.tensor([[0.0, 0.0, DOOR_SIZE[2]]])
    closed = _in_oven(u, (u.door.pose * Pose.create_from_pq(top)).p)
    np.testing.assert_allclose(closed, [HINGE[0], 0.0, HINGE[2] + DOOR_SIZE[2]], atol=1e-4)
    u._set_joints(math.pi / 2)
    flat = _in_oven(u, (u.door.pose * Pose.create_from_pq(top)).p)
    np.testing.assert_allclose(flat, [HINGE[0] - DOOR_SIZE[2], 0.0, HINGE[2]], atol=1e-4)
    assert _in_oven(u, u.handle_position())[2] < HINGE[2], "the handle hangs under the opened door"


def test_the_rack_slides_out_of_the_front_carrying_the_success_volume(take):
    u = take.unwrapped
    take.reset(seed=0)
    assert u.tray_in_rack().all() and not u.evaluate()["success"].any()
    on_rack = RACK_TOP + TRAY_SIZE[2] / 2
    u._put_tray((RACK_CENTER[0] + 0.1, 0.0, on_rack))  # at the back of the rack
    assert u.tray_in_rack().all()
    u._set_joints(0.0, rack=0.3)
    np.testing.assert_allclose(_in_oven(u, u.rack.pose.p), [RACK_CENTER[0] - 0.3, 0.0, RACK_CENTER[2]], atol=1e-4)
    assert not u.tray_in_rack().any(), "the tray stayed where it was; the volume moved out with the rack"
    u._put_tray((RACK_CENTER[0] - 0.3, 0.0, on_rack))
    assert u.tray_in_rack().all()


def test_the_trays_start_on_the_rack_and_on_the_oven_top_with_the_door_closed(take):
    put = gym.make("ManiLong-PutTrayInOven-v1", obs_mode="none", control_mode="pd_joint_pos")
    try:
        for env, z in ((take, RACK_TOP), (put, OVEN_TOP)):
            u = env.unwrapped
            for seed in range(5):
                env.reset(seed=seed)
                assert torch.equal(u.oven.get_qpos(), torch.zeros(1, 2)), "door closed, rack in"
                local = _in_oven(u, u.tray.pose.p)
                assert local[2] == pytest.approx(z + TRAY_SIZE[2] / 2, abs=1e-4)
                near_edge = local[0] - TRAY_SIZE[0] / 2
                if env is take:  # inside, 2.4 cm behind the front face, out over the rack's front edge
                    assert FRONT_X + 0.015 < near_edge < FRONT_X + 0.035
                else:  # on the top, out over its front edge by 3-4.5 cm
                    assert FRONT_X - 0.046 < near_edge < FRONT_X - 0.029
    finally:
        put.close()
