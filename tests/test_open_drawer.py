import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.drawer_chest import HANDLE_POSITIONS
from manilong_ms.tasks.short_horizon.open_drawer import CHEST_XY, CHEST_XY_RANGE, CHEST_YAW, CHEST_YAW_RANGE

TASK = "ManiLong-OpenDrawer-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, control_mode="pd_joint_pos", obs_mode="state_dict")
    yield e
    e.close()


def _chest_xy_yaw(env) -> tuple[np.ndarray, float]:
    pose = env.unwrapped.chest.pose
    w, z = float(pose.q[0, 0]), float(pose.q[0, 3])
    return pose.p[0, :2].numpy(), 2 * math.atan2(z, w)


def _open(env, drawer: int, opening: float) -> None:
    u = env.unwrapped
    qpos = torch.zeros(1, 3)
    qpos[0, u.drawer_dofs[drawer]] = opening
    u.chest.set_qpos(qpos)


def test_success_is_false_at_reset_and_the_chest_stays_in_its_range(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        assert torch.equal(u.drawer_openings(), torch.zeros(1, 3)), "drawers must start closed"
        xy, yaw = _chest_xy_yaw(env)
        assert np.all(np.abs(xy - CHEST_XY) <= np.array(CHEST_XY_RANGE) + 1e-6), xy
        assert abs(yaw - CHEST_YAW) <= CHEST_YAW_RANGE + 1e-6, yaw
        variations.add(int(u.variation[0]))
    assert variations == {0, 1, 2}, "all three drawers should be sampled"


def test_task_state_handle_is_on_the_chosen_drawer_and_moves_with_it(env):
    u = env.unwrapped
    env.reset(seed=5, options=dict(variation=1))
    state = u.task_state()
    xy, yaw = _chest_xy_yaw(env)
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy, hz = HANDLE_POSITIONS[1]
    expected = np.array([xy[0] + c * hx - s * hy, xy[1] + s * hx + c * hy, hz])
    np.testing.assert_allclose(state["handle"].p, expected, atol=1e-5)
    np.testing.assert_allclose(state["pull_direction"], [-s, c, 0.0], atol=1e-5)
    _open(env, 1, 0.2)
    moved = u.task_state()["handle"].p
    np.testing.assert_allclose(moved, expected + 0.2 * np.array([-s, c, 0.0]), atol=1e-5)
