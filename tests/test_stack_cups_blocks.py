import gymnasium as gym
import pytest
import torch
from scene_probes import actor_color

import manilong_ms.tasks  # noqa: F401
from manilong_ms.tasks.long_horizon.stack_cups_blocks import (
    BLOCK_CUP_CLEARANCE,
    BLOCK_HALF,
    BLOCK_HIGH,
    BLOCK_LOW,
    BLOCK_MIN_DIST,
)

TASK = "ManiLong-StackCupsBlocks-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _color(actor) -> tuple[float, ...]:
    return tuple(round(c, 4) for c in actor_color(actor))


def test_the_block_pile_shows_the_base_cups_colour_three_times_and_cup_3s_once(env):
    for seed in range(10):
        env.reset(seed=seed)
        u = env.unwrapped
        colors = [_color(b) for b in u.blocks]
        assert colors[:3] == [_color(u.base_cup)] * 3, f"seed {seed}: blocks 0-2 in the base cup's colour"
        assert colors[3] == _color(u.cups[2]) != colors[0], f"seed {seed}: block 3 in cup 3's colour"


def test_blocks_lie_flat_in_their_region_clear_of_each_other_and_of_the_cups(env):
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        p = torch.stack([b.pose.p[0] for b in u.blocks])
        q = torch.stack([b.pose.q[0] for b in u.blocks])
        assert torch.allclose(p[:, 2], torch.full((4,), BLOCK_HALF)) and torch.allclose(q[:, 1:3], torch.zeros(4, 2))
        xy = p[:, :2]
        assert (xy >= torch.tensor(BLOCK_LOW) - 1e-6).all() and (xy <= torch.tensor(BLOCK_HIGH) + 1e-6).all()
        assert torch.pdist(xy).min() >= BLOCK_MIN_DIST - 1e-6
        cups = torch.stack([c.pose.p[0, :2] for c in u.cups])
        assert torch.cdist(xy, cups).min() >= BLOCK_CUP_CLEARANCE - 1e-6, f"seed {seed}: a block by a cup"
        names = {b.name for b in u.planning_obstacles()}
        assert {b.name for b in u.blocks} <= names, "the planner must see the blocks"
