import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.drawer_chest import drawer_center
from manilong_ms.tasks.drawer_scene import CHEST_TOP, CUBE_HALF, drawer_floor
from manilong_ms.tasks.long_horizon.take_item_out_of_drawer import ITEM_IN_DRAWER_Y

TASK = "ManiLong-TakeItemOutOfDrawer-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, control_mode="pd_joint_pos", obs_mode="none")
    yield e
    e.close()


def _yaw(q) -> float:
    return 2 * math.atan2(float(q[3]), float(q[0]))


def place_item(env, link, local) -> None:
    """Puts the cube at ``local`` in the frame of ``link`` (a drawer link or the chest), edges aligned with it."""
    u = env.unwrapped
    world = link.pose * Pose.create_from_pq(torch.tensor([local], dtype=torch.float32))
    u.item.set_pose(Pose.create_from_pq(world.p, u.chest.pose.q))
    u.item.set_linear_velocity(torch.zeros(1, 3))
    u.item.set_angular_velocity(torch.zeros(1, 3))


def on_top(x: float, y: float) -> list[float]:
    """A cube resting on the chest top at (x, y) of the chest frame."""
    return [x, y, CHEST_TOP + CUBE_HALF]


def test_reset_puts_the_cube_in_the_chosen_closed_drawer_and_never_succeeds(env):
    u = env.unwrapped
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        k = int(u.variation[0])
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        assert torch.equal(u.drawer_openings(), torch.zeros(1, 3)), "drawers must start closed"
        inside = u.item_in_drawers()[0].tolist()
        assert inside == [i == k for i in range(3)], (seed, k, inside)
        local = (u.drawers[k].pose.inv() * u.item.pose).p[0].numpy()
        floor = drawer_floor(k) - float(drawer_center(k)[2])
        np.testing.assert_allclose(local, [0.0, ITEM_IN_DRAWER_Y, floor + CUBE_HALF], atol=1e-3)
        turn = _yaw(u.item.pose.q[0]) - _yaw(u.chest.pose.q[0])
        assert abs((turn + math.pi) % (2 * math.pi) - math.pi) < 1e-4
        variations.add(k)
    assert variations == {0, 1, 2}, "all three drawers should be sampled"
