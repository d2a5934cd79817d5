"""What every registered task promises, checked the same way for all of them."""

import gymnasium as gym
import pytest
import torch

from manilong_ms.tasks import TASKS


def _flat_state(env) -> torch.Tensor:
    state = env.unwrapped.get_state_dict()
    return torch.cat([v.flatten() for group in state.values() for _, v in sorted(group.items())])


@pytest.fixture(scope="module", params=sorted(TASKS))
def env(request):
    e = gym.make(request.param, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_same_seed_same_initial_state_and_different_seeds_differ(env):
    env.reset(seed=7)
    a, va = _flat_state(env), int(env.unwrapped.variation[0])
    env.reset(seed=8)
    c = _flat_state(env)
    env.reset(seed=7)
    b, vb = _flat_state(env), int(env.unwrapped.variation[0])
    assert torch.equal(a, b) and va == vb
    assert not torch.allclose(a, c)


def test_metadata_matches_the_papers_levels(env):
    info = env.unwrapped.info()
    expected = {"SH": 3, "LH-1": 6, "LH-2": 9, "LH-3": 12}
    assert info.num_interactions == expected[info.level] and info.num_variations >= 1
