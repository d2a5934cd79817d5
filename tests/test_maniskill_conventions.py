"""Every task meets ManiSkill's conventions: registered on ``import manilong_ms``, its state dict carries the task's
own state, its ``state`` observation carries the objects and the goal, float rewards in every reward mode with a
``fail`` entry, and the agent's five control modes (``pd_ee_delta_pos`` among them)."""

import subprocess
import sys

import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.tasks import TASKS


@pytest.fixture(scope="module", params=sorted(TASKS))
def env(request):
    e = gym.make(request.param, obs_mode="state", control_mode="pd_ee_delta_pos", reward_mode="normalized_dense")
    yield e
    e.close()


def _success_probe(u):
    return next(p for p in u.near_misses() if p.success)


def test_importing_the_package_registers_every_task_with_maniskill_and_gymnasium():
    code = (
        "import gymnasium, manilong_ms; from mani_skill.utils.registration import REGISTERED_ENVS; "
        f"ids = {sorted(TASKS)!r}; "
        "print([i for i in ids if i not in REGISTERED_ENVS or i not in gymnasium.registry])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout + out.stderr


def test_a_restored_state_evaluates_the_same_in_another_episode(env):
    u = env.unwrapped
    env.reset(seed=3)
    _success_probe(u).edit(u)
    assert u.evaluate()["success"].all()
    state = u.get_state_dict()
    assert "task" in state and "variation" in state["task"]
    other = (int(u.variation[0]) + 1) % len(u.variation_names)
    env.reset(seed=11, options=dict(variation=other))
    u.set_state_dict(state)
    assert u.evaluate()["success"].all(), "the restored state should succeed as it did where it was saved"


def test_the_state_observation_carries_the_objects_and_the_goal(env):
    u = env.unwrapped
    obs, _ = env.reset(seed=0, options=dict(variation=0))
    extra = u.task_observation()
    assert extra["variation"].argmax(-1).tolist() == [0]
    movable = [a for a in u.scene.actors.values() if a.px_body_type != "static"]
    movable += [a for a in u.scene.articulations.values() if a is not u.agent.robot]
    assert movable and all(f"{a.name}_pose" in extra for a in movable)
    for obj in movable:
        pose = obj.pose
        obj.set_pose(Pose.create_from_pq(pose.p + torch.tensor([0.05, 0.0, 0.0]), pose.q))
    moved = u.get_obs()
    assert obs.shape == moved.shape
    assert (moved - obs).abs().max() > 0.049, "the state observation must change when every object moves 5 cm"


def test_rewards_are_float_and_stage_based(env):
    u = env.unwrapped
    env.reset(seed=1)
    _, reward, _, _, info = env.step(torch.zeros(env.action_space.shape))
    assert reward.dtype == torch.float32 and "fail" in info and not info["fail"].any()
    at_reset = float(reward[0])
    assert 0.0 <= at_reset < 1.0 / (u.num_interactions + 1) + 1e-6, "no stage is done at reset"
    _success_probe(u).edit(u)
    done = float(u.compute_normalized_dense_reward(None, None, u.get_info())[0])
    assert done == pytest.approx(1.0) and done > at_reset
    expected = {"sparse": 1.0, "dense": u.num_interactions + 1.0, "none": 0.0}
    try:
        for mode, value in expected.items():
            u._reward_mode = mode
            reward = u.get_reward(None, None, u.get_info())
            assert reward.dtype == torch.float32 and reward.tolist() == [value], mode
    finally:
        u._reward_mode = "normalized_dense"


def test_pd_ee_delta_pos_moves_the_tcp_by_the_commanded_translation(env):
    env.reset(seed=0)
    assert env.action_space.shape == (4,)
    tcp = env.unwrapped.agent.tcp.pose.p[0].clone()
    up = torch.tensor([0.0, 0.0, 1.0, 1.0])  # +z by the full 0.1 m a step (the PD target lags), gripper open
    for _ in range(3):
        env.step(up)
    rise = env.unwrapped.agent.tcp.pose.p[0] - tcp
    assert rise[2] > 0.1 and rise[:2].abs().max() < 0.02, rise
