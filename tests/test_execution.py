"""The one executor: what a scripted solver executes while it records a demonstration, replayed through the
rollouts' executor (a one-env ``SceneBatch``, and a batch of two single-env processes in lockstep), reaches the
same states."""

import numpy as np
import pytest

from manilong_ms.demos import make_demo_env
from manilong_ms.eval.batches import ProcessBatch
from manilong_ms.tasks.execution import Executor, PlannerPool, SceneBatch
from manilong_ms.tasks.solver import run_solver

TASK, SEED = "ManiLong-OpenDrawer-v1", 3


def _state(executor: Executor) -> np.ndarray:
    """The env's full simulation state: every actor's and articulation's pose, velocities and joints."""
    return executor.scene.base.get_state().cpu().numpy()[0]


@pytest.fixture(scope="module")
def recorded():
    """The solver's run on ``SEED``: each executed joint-path following and gripper change, with the env's full
    state and the joint positions after it, and the env."""
    env = make_demo_env(TASK)
    calls = []
    follow, set_gripper = Executor.follow, Executor.set_gripper

    def recording_follow(self, paths):
        follow(self, paths)
        calls.append(("follow", {k: p.copy() for k, p in paths.items()}, _state(self), self.scene.state()[0][0]))

    def recording_gripper(self, commands):
        set_gripper(self, commands)
        calls.append(("set_gripper", dict(commands), _state(self), self.scene.state()[0][0]))

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(Executor, "follow", recording_follow)
        patch.setattr(Executor, "set_gripper", recording_gripper)
        outcome = run_solver(env, SEED)
    assert outcome.success, outcome.failure
    yield calls, env
    env.close()


def _replay(executor: Executor, calls, envs: list[int]) -> list[np.ndarray]:
    """The recorded calls, each given to every env of ``envs``; the joint positions (n, dof) after each."""
    after = []
    for kind, arg, *_ in calls:
        (value,) = arg.values()
        getattr(executor, kind)({k: value for k in envs})
        after.append(executor.scene.state()[0])
    return after


@pytest.mark.slow
def test_a_solved_demonstration_replayed_through_the_rollout_executor_reaches_the_same_states(recorded):
    calls, env = recorded
    assert [kind for kind, *_ in calls].count("set_gripper") >= 2 and len(calls) >= 5
    batch = SceneBatch(env)
    batch.reset([SEED], {})  # the rollouts' reset: the env rebuilt, the layout the seed draws
    executor = Executor(batch, PlannerPool(batch.planner_arguments()))
    for kind, arg, state, _ in calls:
        (value,) = arg.values()
        getattr(executor, kind)({0: value})
        np.testing.assert_allclose(_state(executor), state, atol=1e-6, err_msg=f"after {kind}")
    assert bool(batch.success()[0])


@pytest.mark.slow
def test_two_envs_in_lockstep_each_reach_the_solver_states(recorded):
    calls, _ = recorded
    batch = ProcessBatch(TASK, 2)
    try:
        batch.reset([SEED, SEED], {})
        executor = Executor(batch, PlannerPool(batch.planner_arguments()))
        after = _replay(executor, calls, [0, 1])
        assert bool(batch.success().all())
    finally:
        batch.close()
    for qpos, (kind, *_, solver_qpos) in zip(after, calls, strict=True):
        np.testing.assert_allclose(qpos, np.stack([solver_qpos, solver_qpos]), atol=1e-6, err_msg=f"after {kind}")
