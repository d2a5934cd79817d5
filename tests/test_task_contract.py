"""What every registered task promises, checked the same way for all of them."""

import gymnasium as gym
import pytest
import torch

from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.tasks import TASKS
from manilong_ms.tasks.solver import run_solver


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


def test_holding_still_never_succeeds(env):
    env.reset(seed=0)
    hold = env.unwrapped.agent.robot.get_qpos()[0, :8].clone()
    hold[7] = 1.0  # arm targets where it stands, gripper open
    for _ in range(50):
        _, _, _, _, info = env.step(hold)
        assert not info["success"].any()


def test_metadata_matches_the_papers_levels(env):
    info = env.unwrapped.info()
    expected = {"SH": 3, "LH-1": 6, "LH-2": 9, "LH-3": 12}
    assert info.num_interactions == expected[info.level] and info.num_variations >= 1


@pytest.mark.slow
def test_the_solver_solves_a_seed_and_reproduces_its_episode(env):
    """The solver's rate over 100 seeds is an acceptance figure (``manilong solve --episodes 100``); here it solves
    one fixed seed, twice, to the same end state (two episodes a task: the suite's budget grows with the tasks)."""
    env.reset(seed=4)
    planner = MotionPlanner.for_env(env)  # one planner for all episodes, as ``manilong solve`` and demos use it

    def positions():
        return torch.cat([o.pose.raw_pose[:, :3] for o in env.unwrapped.graspable_objects().values()])

    start = positions()
    first = run_solver(env, 4, planner=planner)
    a = positions()
    again = run_solver(env, 4, planner=planner)
    b = positions()
    assert first.success and again.success, (first.failure, again.failure)
    # the same plans, each from where the previous move ended; PhysX CPU keeps contact caches across resets, so
    # the settling at the end of a move can take a step more or less and the end state agrees to within a
    # centimetre (stacked cups settle the most), while the objects did move
    assert abs(first.steps - again.steps) <= 5
    torch.testing.assert_close(a, b, atol=1e-2, rtol=0)
    assert (a - start).abs().max() > 0.03
