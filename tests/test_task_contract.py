"""What every registered task promises, checked the same way for all of them (a task's own test file checks only
what is particular to it: its layout ranges, its geometry)."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.decompose import decompose_rules
from manilong_ms.tasks import TASKS
from manilong_ms.tasks.base import ManiLongEnv
from manilong_ms.tasks.registry import register_task
from manilong_ms.tasks.solver import run_solver

RESET_SEEDS = 20


def _flat_state(env) -> torch.Tensor:
    state = env.unwrapped.get_state_dict()
    return torch.cat([v.flatten().float() for group in state.values() for _, v in sorted(group.items())])


def _movable_coordinates(env) -> torch.Tensor:
    """Positions of the dynamic objects and joint positions of the articulations that are not the robot's."""
    u = env.unwrapped
    parts = [a.pose.p.flatten() for a in u.scene.actors.values() if a.px_body_type == "dynamic"]
    parts += [art.get_qpos().flatten() for art in u.scene.articulations.values() if art is not u.agent.robot]
    return torch.cat(parts)


@pytest.fixture(scope="module", params=sorted(TASKS))
def env(request):
    e = gym.make(request.param, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_success_is_false_at_reset_and_seeds_reproduce(env):
    u = env.unwrapped
    sampled = set()
    for seed in range(RESET_SEEDS):
        env.reset(seed=seed)
        assert not u.evaluate()["success"].any(), f"success at reset with seed {seed}"
        sampled.add(int(u.variation[0]))
    assert len(sampled) > 1 or len(u.variation_names) == 1, "the seed should sample the variation"
    env.reset(seed=7)
    a, va = _flat_state(env), int(u.variation[0])
    env.reset(seed=8)
    c = _flat_state(env)
    env.reset(seed=7)
    assert torch.equal(a, _flat_state(env)) and va == int(u.variation[0])
    assert not torch.allclose(a, c)


def test_every_variation_is_reachable_and_honoured(env):
    u = env.unwrapped
    for v in range(len(u.variation_names)):
        env.reset(seed=v, options=dict(variation=v))
        assert int(u.variation[0]) == v
        assert not u.evaluate()["success"].any(), f"success at reset in variation {v}"
    with pytest.raises(ValueError, match="out of range"):
        env.reset(seed=0, options=dict(variation=len(u.variation_names)))


def test_every_declared_symmetry_names_objects_of_the_scene(env):
    u = env.unwrapped
    names = [name for name, _ in u.segmentation_names().values()]
    for pattern in u.symmetries:
        order, axis = u.symmetry(pattern)
        assert order >= 0 and order != 1, f"{pattern}: order {order} (0 for any turn, else at least 2)"
        assert axis in ("x", "y", "z"), f"{pattern}: axis {axis!r} (x, y or z)"
        assert any(u.symmetry(name) == (order, axis) for name in names), f"{pattern} names no object of the scene"


def test_every_declared_grip_axis_names_objects_of_the_scene(env):
    u = env.unwrapped
    names = [name for name, _ in u.segmentation_names().values()]
    for pattern, axis in u.grip_axes.items():
        assert axis in ("x", "y", "z"), f"{pattern}: axis {axis!r} (x, y or z)"
        assert any(u.grip_axis(name) == axis for name in names), f"{pattern} names no object of the scene"


def test_holding_still_never_succeeds_and_nothing_drifts(env):
    env.reset(seed=0)
    start = _movable_coordinates(env)
    hold = env.unwrapped.agent.robot.get_qpos()[0, :8].clone()
    hold[7] = 1.0  # arm targets where it stands, gripper open
    for _ in range(50):
        _, _, _, _, info = env.step(hold)
        assert not info["success"].any()
    drift = (_movable_coordinates(env) - start).abs().max()
    assert drift < 2e-3, f"an object or joint drifted {1000 * drift:.1f} mm while the robot held still"


def test_near_misses_read_as_declared(env):
    """Each task's table of state edits: valid goal states succeed, near misses (2-3 cm off, the wrong target,
    a distractor, tilted, upside down, a joint short of its threshold) do not."""
    u = env.unwrapped
    env.reset(seed=0)
    probes = u.near_misses()
    assert {p.success for p in probes} == {True, False}, "declare valid goal states and near misses"
    wrong = []
    for seed in (0, 1):
        for probe in probes:
            env.reset(seed=seed)
            probe.edit(u)
            if bool(u.evaluate()["success"][0]) != probe.success:
                wrong.append(f"{probe.name} (seed {seed}): expected success={probe.success}")
    assert not wrong, "; ".join(wrong)


class _ActionRecorder(gym.Wrapper):
    """Passes every reset and step through and keeps each action and, after the reset and every step, what a
    demonstration records for the rule decomposer: the finger opening and the arm's joint velocities."""

    def __init__(self, env):
        super().__init__(env)
        self.actions, self.openings, self.qvels = [], [], []

    def _record(self) -> None:
        agent = self.env.unwrapped.agent
        self.openings.append(float(agent.gripper_opening[0]))
        self.qvels.append(agent.robot.get_qvel()[0, :7].numpy().copy())

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self.actions, self.openings, self.qvels = [], [], []
        self._record()
        return out

    def step(self, action):
        self.actions.append(action.clone())
        out = self.env.step(action)
        self._record()
        return out


def _rebuild(env, seed: int) -> None:
    """The resets ``run_solver`` makes with ``options=dict(reconfigure=True)``."""
    env.unwrapped.reset(seed=seed, options=dict(reconfigure=True))
    env.reset(seed=seed, options=dict(reconfigure=True))


@pytest.mark.slow
def test_the_solver_solves_a_seed_and_its_actions_replay_to_the_same_end(env):
    """The solver's rate over 100 seeds is an acceptance figure (``manilong solve --episodes 100``); here it solves
    one fixed seed; the rule decomposer splits its gripper and arm signals into valid phases, three per interaction
    and at least the task's interactions (as it splits a demonstration of it); and the actions it sent, replayed
    from the scene rebuilt with that seed, reach the same end state. Each episode rebuilds the scene
    (``reconfigure``): PhysX CPU keeps contact caches across plain resets, after which the settling at the end of
    a move can take a step more or less; from a rebuilt scene the episode is the same to the bit, so any
    difference is a real source of non-determinism (an unseeded draw in the layout, say). The replay costs the
    episode's simulation, not its planning (the suite's budget grows with the tasks); that the planner plans the
    same episode twice is checked once, below."""
    env.reset(seed=4)
    planner = MotionPlanner.for_env(env)
    start = _movable_coordinates(env)
    recorder = _ActionRecorder(env)
    first = run_solver(recorder, 4, options=dict(reconfigure=True), planner=planner)
    assert first.success, first.failure
    command = torch.stack(recorder.actions).reshape(len(recorder.actions), -1)[:, -1].numpy()
    phases = decompose_rules(command, np.array(recorder.openings), np.stack(recorder.qvels)).phases
    # a door or lid pushed with the fingers closed, or a transit with them closed, is one cycle more than RLBench's
    assert len(phases) >= env.unwrapped.num_interactions, [(p.stage, p.start, p.end) for p in phases]
    a = _movable_coordinates(env)
    _rebuild(env, 4)
    for action in recorder.actions:
        env.step(action)
    assert int(env.unwrapped.elapsed_steps[0]) == first.steps
    torch.testing.assert_close(a, _movable_coordinates(env), atol=1e-6, rtol=0)
    assert (a - start).abs().max() > 0.03


@pytest.mark.slow
def test_the_solver_plans_the_same_episode_twice():
    """The planner's part of a solver's determinism, on one task whose solver plans free paths round obstacles:
    two episodes of the same seed send the same actions."""
    e = gym.make("ManiLong-StackBlocks-v1", obs_mode="none", control_mode="pd_joint_pos")
    try:
        planner = MotionPlanner.for_env(e)
        runs = []
        for _ in range(2):
            recorder = _ActionRecorder(e)
            assert run_solver(recorder, 4, options=dict(reconfigure=True), planner=planner).success
            runs.append(torch.stack(recorder.actions))
        torch.testing.assert_close(runs[0], runs[1], atol=0, rtol=0)
    finally:
        e.close()


@pytest.mark.parametrize(
    "level, interactions, variations, problem",
    [
        ("LH-4", 3, ("a",), "not one of"),
        ("SH", 6, ("a",), "SH tasks have 3 interactions"),
        ("SH", 3, ("a", "a"), "distinct"),
    ],
)
def test_registration_refuses_inconsistent_metadata(level, interactions, variations, problem):
    cls = type("Bad", (ManiLongEnv,), dict(level=level, num_interactions=interactions, variation_names=variations))
    with pytest.raises(ValueError, match=problem):
        register_task("ManiLong-Bad-v1", max_episode_steps=10)(cls)


def test_registration_checks_the_papers_row():
    cls = type("Wrong", (ManiLongEnv,), dict(level="LH-1", num_interactions=6, variation_names=("a",)))
    with pytest.raises(ValueError, match="the paper has it at SH with 3 interactions"):
        register_task("ManiLong-TurnTap-v9", max_episode_steps=10)(cls)
