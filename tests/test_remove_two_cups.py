import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch
from mani_skill.utils.structs.pose import Pose
from scene_probes import hold_still

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets import mug_tree
from manilong_ms.tasks.long_horizon.remove_two_cups import SPOTS, TREE_XY, TREE_XY_RANGE

TASK = "ManiLong-RemoveTwoCups-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_a_spoke_threads_each_hanging_handles_opening():
    """The spoke's axis passes through the hole between the handle's bars and the wall, in the mug frame."""
    mug_in_spoke = mug_tree.hanging_pose()
    spoke_in_mug = mug_in_spoke.inv()
    origin = spoke_in_mug.p
    axis = spoke_in_mug.to_transformation_matrix()[:3, 0]
    t = -origin[1] / axis[1]  # where the axis crosses the handle's plane (mug y = 0)
    x, _, z = origin + t * axis
    cx, _, cz = mug_tree.HANDLE_OPENING_CENTER
    w, h = mug_tree.HANDLE_OPENING
    assert abs(x - cx) < w / 2 - mug_tree.SPOKE_RADIUS / 2 and abs(z - cz) < h / 2, (x, z)
    assert abs(t) < mug_tree.SPOKE_LENGTH / 2, "within the spoke's length"


def test_the_hanging_pose_is_settled_once_then_read_from_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MANILONG_CACHE_DIR", str(tmp_path))
    calls = []
    settle = mug_tree._settle_hanging
    monkeypatch.setattr(mug_tree, "_settle_hanging", lambda sim: calls.append(1) or settle(sim))
    first = mug_tree.hanging_pose()
    again = mug_tree.hanging_pose()
    assert len(calls) == 1
    np.testing.assert_allclose(again.p, first.p, atol=1e-7)


def test_the_layout_shifts_as_a_whole(env):
    u = env.unwrapped
    for seed in range(10):
        env.reset(seed=seed)
        tree = u.tree.pose.p[0, :2]
        shift = tree - torch.tensor(TREE_XY)
        assert (shift.abs() <= torch.tensor(TREE_XY_RANGE) + 1e-6).all()
        for k, spot in enumerate(u.spots):
            torch.testing.assert_close(spot.pose.p[0, :2], torch.tensor(SPOTS[k]) + shift, atol=1e-5, rtol=0)


def _move(mug, offset) -> None:
    raw = mug.pose.raw_pose.clone()
    raw[0, :3] += torch.as_tensor(offset, dtype=raw.dtype)
    mug.set_pose(Pose.create(raw))


def test_the_spoke_holds_a_mug_by_its_handle_and_one_slid_past_its_tip_falls(env):
    u = env.unwrapped
    env.reset(seed=0)
    mug = u.mugs[0]
    start = mug.pose.p[0].clone()
    _move(mug, [0.0, 0.0, 0.008])  # lifted and let go, it drops back onto the spoke
    hold_still(env, 20)
    assert torch.linalg.norm(mug.pose.p[0] - start) < 0.01
    spoke = sapien.Pose(u.tree.pose.p[0].numpy()) * mug_tree.spoke_pose(0)
    _move(mug, 0.12 * spoke.to_transformation_matrix()[:3, 0])  # out along the spoke, beyond its tip
    hold_still(env, 20)
    assert mug.pose.p[0, 2] < start[2] - 0.05, "nothing holds it there"
