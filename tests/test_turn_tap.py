import math

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.tap import (
    HANDLE_Y,
    HANDLE_Z,
    HUB_RADIUS,
    SPOKE_HALF,
    SPOKE_LENGTH,
    SPOKE_X,
    VALVE_X,
    handle_axis_points,
)
from manilong_ms.tasks.short_horizon.turn_tap import (
    GRASP_RADIUS,
    TAP_XY,
    TAP_XY_RANGE,
    TAP_YAW_RANGE,
    spoke_grasp,
)

TASK = "ManiLong-TurnTap-v1"
PAD_HALF_WIDTH = 0.00875  # the Franka finger pads: 17.5 mm wide, reaching 9.25 mm beyond the TCP
PAD_REACH = 0.00925


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _tap_xy_yaw(env) -> tuple[np.ndarray, float]:
    pose = env.unwrapped.tap.pose
    w, z = float(pose.q[0, 0]), float(pose.q[0, 3])
    return pose.p[0, :2].numpy(), 2 * math.atan2(z, w)


def test_the_tap_stays_in_its_range_and_task_state_points_at_the_chosen_handle(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        xy, yaw = _tap_xy_yaw(env)
        assert np.all(np.abs(xy - TAP_XY) <= np.array(TAP_XY_RANGE) + 1e-6), xy
        assert abs(yaw) <= TAP_YAW_RANGE + 1e-6, yaw
        assert torch.equal(u.handle_angles(), torch.zeros(1, 2)), "the handles must start at 0"
        state = u.task_state()
        k = int(u.variation[0])
        c, s = math.cos(yaw), math.sin(yaw)
        hx, hy, hz = handle_axis_points()[k]
        expected = [xy[0] + c * hx - s * hy, xy[1] + s * hx + c * hy, hz]
        np.testing.assert_allclose(state["handle_pose"].p, expected, atol=1e-5)
        np.testing.assert_allclose(state["axis"], [c, s, 0.0], atol=1e-5)  # horizontal, into the tap
        variations.add(k)
    assert variations == {0, 1}, "both handles should be sampled"


def test_the_left_handle_is_on_the_robots_left_at_the_documented_height():
    left, right = handle_axis_points()
    assert left[1] == HANDLE_Y > 0 > right[1] == -HANDLE_Y
    assert left[2] == right[2] == HANDLE_Z


def test_a_spoke_pinch_clears_the_rest_of_the_handle_and_the_valve():
    assert 2 * SPOKE_LENGTH == pytest.approx(0.06), "the cross is 6 cm across"
    # the pads, centred GRASP_RADIUS out along the spoke, stay off the crossing spokes and the hub and on the spoke
    assert GRASP_RADIUS - PAD_HALF_WIDTH > max(SPOKE_HALF, HUB_RADIUS) + 0.002
    assert GRASP_RADIUS + PAD_HALF_WIDTH <= SPOKE_LENGTH
    # with the TCP at the spokes' mid-depth the fingertips stop short of the valve body's front face
    assert VALVE_X[0] - (SPOKE_X + PAD_REACH) > 0.005


def test_spoke_grasp_approaches_along_the_axis_and_closes_across_the_upward_spoke():
    yaw = 0.3
    handle = sapien.Pose([0.1, 0.05, HANDLE_Z], [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    for flip in (False, True):
        mat = spoke_grasp(handle, flip).to_transformation_matrix()
        np.testing.assert_allclose(mat[:3, 3], handle.p + [0.0, 0.0, GRASP_RADIUS], atol=1e-6)
        np.testing.assert_allclose(mat[:3, 2], axis, atol=1e-6)
        assert abs(mat[2, 1]) < 1e-6 and abs(np.dot(mat[:3, 1], axis)) < 1e-6, "fingers close tangentially"
    a, b = (spoke_grasp(handle, flip).to_transformation_matrix() for flip in (False, True))
    np.testing.assert_allclose(a[:3, 1], -b[:3, 1], atol=1e-6)


def test_a_turned_handle_stays_where_it_is_left(env):
    env.reset(seed=1)
    u = env.unwrapped
    u.tap.set_qpos(torch.tensor([[1.0, -0.5]]))
    u.tap.set_qvel(torch.tensor([[3.0, -3.0]]))  # a flick on release: joint friction and damping stop it
    hold = torch.cat([u.agent.robot.get_qpos()[0, :7], torch.ones(1)])
    for _ in range(10):
        env.step(hold)
    torch.testing.assert_close(u.handle_angles(), torch.tensor([[1.0, -0.5]]), atol=0.05, rtol=0)
    x_axis = u.handles[0].pose.to_transformation_matrix()[0, :3, 0]
    torch.testing.assert_close(x_axis, u.tap.pose.to_transformation_matrix()[0, :3, 0], atol=1e-5, rtol=0)
