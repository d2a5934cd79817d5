import math

import gymnasium as gym
import pytest
import sapien
import torch
from mani_skill.utils.structs.pose import Pose
from scene_probes import hold_still

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.mug_tree import spoke_pose
from manilong_ms.tasks.base import np_pose
from manilong_ms.tasks.long_horizon.place_two_cups import (
    MUG_HIGH,
    MUG_LOW,
    MUG_MIN_DIST,
    TREE_XY,
    TREE_XY_RANGE,
    TREE_YAW,
)
from manilong_ms.tasks.mug_tree_scene import UNLOAD
from manilong_ms.tasks.sampling import yaw_of

TASK = "ManiLong-PlaceTwoCups-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_layout_ranges_and_the_distractor_hung_on_spoke_3(env):
    u = env.unwrapped
    for seed in range(10):
        env.reset(seed=seed)
        tree = u.tree.pose
        assert (tree.p[0, :2] - torch.tensor(TREE_XY)).abs().le(torch.tensor(TREE_XY_RANGE) + 1e-6).all()
        assert abs(yaw_of(tree.q[0].tolist())) <= TREE_YAW + 1e-5
        xy = torch.stack([m.pose.p[0, :2] for m in u.mugs[:3]])
        assert (xy >= torch.tensor(MUG_LOW) - 1e-6).all() and (xy <= torch.tensor(MUG_HIGH) + 1e-6).all()
        assert torch.pdist(xy).min() >= MUG_MIN_DIST - 1e-6
        threaded = u.threaded(u.mugs)[0]
        assert threaded.tolist() == [[False] * 4] * 3 + [[False, False, False, True]], f"seed {seed}"


def test_a_mug_let_go_over_its_hanging_place_hangs_threaded_and_succeeds_with_another(env):
    """The success test where physics puts a mug: dropped from 1 cm above where it would hang, the handle lands
    on the spoke and the spoke still threads it once it has swung to rest."""
    u = env.unwrapped
    env.reset(seed=2)
    for k in (0, 1):
        pose = np_pose(u.tree) * spoke_pose(k) * u.hanging
        raw = u.mugs[k].pose.raw_pose.clone()
        raw[0] = torch.tensor([*(pose.p + [0.0, 0.0, UNLOAD]), *pose.q])
        u.mugs[k].set_pose(Pose.create(raw))
    info = hold_still(env, 40)
    threaded = u.threaded(u.mugs[:2])[0]
    assert threaded[0, 0] and threaded[1, 1]
    assert bool(info["success"][0])


def test_a_mug_resting_against_a_spoke_from_outside_is_not_threaded(env):
    u = env.unwrapped
    env.reset(seed=0)
    mug_in_spoke = u.hanging
    # the mug 4.5 cm lower: the spoke passes over the handle's top bar, outside the loop
    pose = np_pose(u.tree) * spoke_pose(0) * sapien.Pose(p=[0.0, 0.0, -0.045]) * mug_in_spoke
    raw = u.mugs[0].pose.raw_pose.clone()
    raw[0] = torch.tensor([*pose.p, *pose.q])
    u.mugs[0].set_pose(Pose.create(raw))
    assert not u.threaded([u.mugs[0]])[0].any()
    assert math.isfinite(float(u.stage_progress()[1][0]))
