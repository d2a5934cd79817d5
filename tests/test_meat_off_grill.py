import math

import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.tasks.short_horizon.meat_off_grill import (
    GRILL_XY,
    GRILL_XY_RANGE,
    GRILL_YAW_RANGE,
)
from manilong_ms.tasks.solver import run_solver

TASK = "ManiLong-MeatOffGrill-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _grill_xy_yaw(env) -> tuple[torch.Tensor, float]:
    pose = env.unwrapped.grill.pose
    return pose.p[0, :2], 2 * math.atan2(float(pose.q[0, 3]), float(pose.q[0, 0]))


def _place(env, k: int, local_x: float, local_y: float, z: float) -> None:
    """Lays meat ``k`` at (local_x, local_y) of the grill frame, its origin at height ``z``, turned as the grill."""
    u = env.unwrapped
    xy, yaw = _grill_xy_yaw(env)
    c, s = math.cos(yaw), math.sin(yaw)
    p = torch.tensor([[xy[0] + c * local_x - s * local_y, xy[1] + s * local_x + c * local_y, z]])
    q = torch.tensor([[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]])
    u.meats[k].set_pose(Pose.create_from_pq(p, q))


def _meat_poses(env) -> torch.Tensor:
    return torch.cat([m.pose.raw_pose for m in env.unwrapped.meats])


def test_success_is_false_at_reset_and_the_layout_stays_in_its_range(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        assert not u.meats_in_volume().any(), f"a meat starts in the volume for seed {seed}"
        xy, yaw = _grill_xy_yaw(env)
        assert (torch.abs(xy - torch.tensor(GRILL_XY)) <= torch.tensor(GRILL_XY_RANGE) + 1e-6).all(), xy
        assert abs(yaw) <= GRILL_YAW_RANGE + 1e-6, yaw
        variations.add(int(u.variation[0]))
    assert variations == {0, 1}, "both meats should be sampled"


@pytest.mark.slow
def test_a_meat_held_in_the_volume_does_not_count(env):
    u = env.unwrapped
    seen = {}

    def on_decision(label: str, collision: bool) -> None:
        if label == "release":  # the meat is in the volume, still between the closed fingers
            seen.update(u.evaluate())

    outcome = run_solver(env, 4, options=dict(variation=1), on_decision=on_decision)
    assert seen["meat_in_volume"].all() and not seen["success"].any(), "a grasped meat must not succeed"
    assert outcome.success, outcome.failure
