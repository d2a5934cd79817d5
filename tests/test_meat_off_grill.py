import math

import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.tasks.short_horizon.meat_off_grill import (
    GRILL,
    GRILL_XY,
    GRILL_XY_RANGE,
    GRILL_YAW_RANGE,
    VOLUME_CENTER,
    VOLUME_HALF,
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


def test_zero_actions_never_succeed_and_the_meats_stay_on_the_grate(env):
    for variation in range(2):
        env.reset(seed=variation, options=dict(variation=variation))
        start = _meat_poses(env)
        hold = env.unwrapped.agent.robot.get_qpos()[0, :8].clone()
        hold[7] = 1.0
        for _ in range(50):
            _, _, _, _, info = env.step(hold)
            assert not info["success"].any()
        moved = torch.linalg.norm(_meat_poses(env)[:, :3] - start[:, :3], dim=-1)
        assert moved.max() < 2e-3, f"the meats must rest on the grate, moved {moved.tolist()}"
        assert (_meat_poses(env)[:, 2] > GRILL.height).all()


def test_success_detects_the_chosen_meat_in_the_volume(env):
    u = env.unwrapped
    vx, vy = VOLUME_CENTER[0], VOLUME_CENTER[1]
    for chosen in range(2):
        shape = u.meat_shapes[chosen]
        edge = vy + VOLUME_HALF[1] + shape.half_size[1]  # the meat just clear of the volume's +y side
        env.reset(seed=3, options=dict(variation=chosen))
        _place(env, chosen, vx, vy, shape.rest_height)
        assert u.evaluate()["success"].all(), "the chosen meat lying in the volume must succeed"
        _place(env, chosen, vx, edge - 0.01, shape.rest_height)
        assert u.evaluate()["success"].all(), "overlapping the volume by 1 cm (centre outside) must succeed"
        _place(env, chosen, vx, edge + 0.05, shape.rest_height)
        assert not u.evaluate()["success"].any(), "5 cm beside the volume must not succeed"
        _place(env, chosen, vx, vy, 2 * VOLUME_HALF[2] + shape.half_size[2] + 0.05)
        assert not u.evaluate()["success"].any(), "5 cm above the volume must not succeed"
        env.reset(seed=3, options=dict(variation=chosen))
        other = 1 - chosen
        _place(env, other, vx, vy, u.meat_shapes[other].rest_height)
        assert not u.evaluate()["success"].any(), "the other meat does not count"


def test_variation_option_sets_the_meat(env):
    env.reset(seed=0, options=dict(variation=1))
    assert int(env.unwrapped.variation[0]) == 1
    assert env.unwrapped.task_state()["name"] == "steak"
    with pytest.raises(ValueError, match="out of range"):
        env.reset(seed=0, options=dict(variation=2))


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
