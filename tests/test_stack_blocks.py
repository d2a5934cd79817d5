import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.tasks.long_horizon.stack_blocks import CUBE_HALF, PAD_HALF

TASK = "ManiLong-StackBlocks-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _place(cube, xyz, yaw=0.0):
    q = torch.tensor([[torch.cos(torch.tensor(yaw / 2)), 0, 0, torch.sin(torch.tensor(yaw / 2))]])
    cube.set_pose(Pose.create_from_pq(torch.tensor([xyz], dtype=torch.float32), q))


def _stack(env, cubes, dx=0.0, dy=0.0):
    pad = env.unwrapped.pad.pose.p[0]
    top = pad[2] + PAD_HALF[2]
    for k, cube in enumerate(cubes):
        _place(cube, [pad[0] + dx, pad[1] + dy, top + CUBE_HALF + 2 * CUBE_HALF * k], yaw=0.3 * k)


def test_success_is_false_at_reset(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        assert not env.unwrapped.evaluate()["success"].any(), f"success at reset for seed {seed}"
        variations.add(int(env.unwrapped.variation[0]))
    assert len(variations) > 5, "colour variations should be sampled"


def test_success_detects_a_real_stack(env):
    env.reset(seed=1)
    u = env.unwrapped
    _stack(env, u.targets)
    assert u.evaluate()["success"].all(), "four target cubes stacked on the pad must succeed"
    _stack(env, u.targets, dx=0.05)
    assert not u.evaluate()["success"].any(), "a stack 5 cm off the pad must not succeed"
    env.reset(seed=1)
    _stack(env, u.targets[:3])
    assert not u.evaluate()["success"].any(), "three cubes are not enough"
    env.reset(seed=1)
    _stack(env, u.targets[:3] + u.distractors[:1])
    assert not u.evaluate()["success"].any(), "distractors do not count"


def test_variation_option_sets_colour(env):
    env.reset(seed=0, options=dict(variation=4))
    assert int(env.unwrapped.variation[0]) == 4
    with pytest.raises(ValueError, match="out of range"):
        env.reset(seed=0, options=dict(variation=99))
