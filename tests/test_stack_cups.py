import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose
from scene_probes import actor_color, hold_still

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.colors import COLORS
from manilong_ms.assets.cups import NEST_STEP
from manilong_ms.tasks.cup_stacking import CUP_MIN_DIST, SPAWN_HIGH, SPAWN_LOW

TASK = "ManiLong-StackCups-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _nest(env, cups, into, dx=0.0, dz=0.0):
    """Stands ``cups`` nested one in the next in cup ``into``, each ``dx`` further along world x and ``dz`` higher."""
    base = into.pose.p[0]
    for k, cup in enumerate(cups, start=1):
        p = base + torch.tensor([dx * k, 0.0, (NEST_STEP + dz) * k])
        cup.set_pose(Pose.create_from_pq(p[None], torch.tensor([[1.0, 0.0, 0.0, 0.0]])))


def test_success_is_false_at_reset_and_cups_stay_in_their_region(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        xy = torch.stack([c.pose.p[0, :2] for c in u.cups])
        assert (xy >= torch.tensor(SPAWN_LOW) - 1e-6).all() and (xy <= torch.tensor(SPAWN_HIGH) + 1e-6).all()
        assert torch.pdist(xy).min() >= CUP_MIN_DIST - 1e-6
        assert all(torch.allclose(c.pose.q[0], torch.tensor([1.0, 0.0, 0.0, 0.0])) for c in u.cups), "no rotation"
        variations.add(int(u.variation[0]))
    assert len(variations) > 5, "colour variations should be sampled"


def test_variation_colours_the_base_cup(env):
    u = env.unwrapped
    env.reset(seed=0, options=dict(variation=6))
    assert actor_color(u.base_cup) == pytest.approx(COLORS[6][1])
    assert all(actor_color(c) != pytest.approx(COLORS[6][1]) for c in u.stacked_cups), "the other cups differ"
    with pytest.raises(ValueError, match="out of range"):
        env.reset(seed=0, options=dict(variation=20))


def test_nested_cups_succeed_and_stay_nested(env):
    u = env.unwrapped
    env.reset(seed=1)
    _nest(env, u.stacked_cups, u.base_cup)
    assert u.evaluate()["success"].all(), "cups 1 and 3 nested in cup 2 must succeed"
    info = hold_still(env, 20)
    assert info["success"].all(), "the nested stack must stay"
    heights = torch.stack([c.pose.p[0, 2] for c in u.stacked_cups]) - u.base_cup.pose.p[0, 2]
    torch.testing.assert_close(heights, torch.tensor([NEST_STEP, 2 * NEST_STEP]), atol=2e-3, rtol=0)
