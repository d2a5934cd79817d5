"""The rollout loop: a batch of one-shot episodes advanced decision by decision in lockstep (a single episode, as
the CPU worker pool runs them, is a batch of one on that worker's env and planner).

Each round: observe every env (the segmentation only for a privileged policy), let each active episode's policy
act, plan every motion, follow the plans in lockstep and set the grippers that change (``execution.Executor``, the
scripted solvers' executor). Planning takes the collision flag from the action (a linear Cartesian motion when it is
off), leaves what the gripper holds out of the obstacles and, with the gripper open, offers the pose and its half
turn about the approach axis. An episode ends when its policy is done, on success, on its decision budget, on a
planning failure, or on an exception in that episode only; its success is read when it ends, and ended episodes
hold still until the batch is done. Env ``i`` is reset on its own with its episode's seed, so its layout is the one
a single CPU env gets for that seed. A round's seconds are shared among the episodes active in it.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass

import numpy as np
import sapien

from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.demos import Demo
from manilong_ms.eval.protocol import EpisodeResult, Protocol, decision_budget, layout_seed
from manilong_ms.geometry import HALF_TURN, poses_near
from manilong_ms.policy.base import Action, Policy
from manilong_ms.tasks.execution import (
    GRIPPER_CLOSED_ACTION,
    GRIPPER_OPEN_ACTION,
    Executor,
    Motion,
    PlannerPool,
    SceneBatch,
)


def action_record(action: Action) -> dict:
    """An action as the episode record keeps it."""
    return dict(
        pose=np.round(action.pose, 5).tolist(),
        gripper_open=action.gripper_open,
        collision=action.collision,
        demo_step=action.demo_step,
    )


def gripper_command(action: Action) -> float:
    """The gripper action an action sends: the demo's own where it gives one (a partial opening), else fully open or
    closed."""
    if action.gripper_command is not None:
        return action.gripper_command
    return GRIPPER_OPEN_ACTION if action.gripper_open else GRIPPER_CLOSED_ACTION


def action_motion(action: Action, gripper_open: bool, held: tuple[str, ...]) -> Motion:
    """The motion an action asks for: its pose and, while the gripper is open, its half turn about the approach
    axis (an open parallel-jaw gripper is the same after it), and its equivalents where neither can be reached;
    collision-checked with what is held carried along (``Motion.carried``) and, while something is held, a straight
    TCP line tried first (``Motion.straight_first``: a rope's end dragged on the table); or a straight TCP line
    without collision checking, from another arm configuration where the one it starts from cannot make it
    (``Motion.self_motion``: a demo's straight line repeated from a live grasp may fold the arm into itself)."""
    goals = (sapien.Pose(action.pose),) + ((sapien.Pose(action.pose @ HALF_TURN),) if gripper_open else ())
    fallbacks = tuple(sapien.Pose(p) for p in action.equivalents)
    linear = not action.collision
    return Motion(
        goals,
        action.collision,
        linear,
        fallbacks=fallbacks,
        self_motion=linear,
        carried=held,
        straight_first=bool(held),
    )


def crash_reason(err: Exception) -> str:
    """An episode's failure reason for an exception raised in it: the error and the line that raised it."""
    return f"{type(err).__name__}: {err} | {traceback.format_exc(limit=3).splitlines()[-2].strip()}"


@dataclass
class Episode:
    """One episode of a batch as the loop carries it (episode k runs in env k)."""

    result: EpisodeResult
    policy: Policy
    active: bool = True
    recorded: bool = False
    """its success and seconds are written"""
    held: tuple[str, ...] = ()
    interactions: int = 0

    def end(self, failure: str = "", planner_failure: bool = False) -> None:
        self.active = False
        self.result.failure = failure
        self.result.planner_failures += int(planner_failure)

    def record(self, success: bool, seconds: float) -> None:
        self.result.success, self.result.seconds, self.recorded = bool(success), seconds, True


class Clock:
    """Splits wall time into the parts of ``protocol.TIMING``, each lap shared among the episodes in it."""

    def __init__(self):
        self.start = self.last = time.perf_counter()

    def lap(self, part: str, episodes: list[Episode]) -> None:
        now = time.perf_counter()
        for ep in episodes:
            ep.result.timing[part] += (now - self.last) / max(len(episodes), 1)
        self.last = now

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def _act(ep: Episode, observation) -> Action | None:
    """The episode's next action, or None when it has ended (done, crashed, or a non-finite pose)."""
    obs, seg = observation
    if len(obs.xyz) == 0:
        ep.end(f"observe: decision {ep.result.decisions + 1}: no point of the scene in the workspace (all left it)")
        return None
    try:
        action = ep.policy.act(obs, seg if ep.policy.privileged else None)
    except Exception as err:
        ep.end(crash_reason(err))
        return None
    if action is None:
        ep.active = False
        return None
    ep.result.decisions += 1
    ep.result.actions.append(action_record(action))
    if not np.all(np.isfinite(action.pose)):
        ep.end(f"planner: decision {ep.result.decisions}: the policy returned a non-finite pose", True)
        return None
    return action


def _round(batch, executor: Executor, episodes: list[Episode], clock: Clock) -> None:
    """One decision of every active episode: observe, act, move, set the grippers, read success."""
    live = [ep for ep in episodes if ep.active]
    observations = batch.observe()
    clock.lap("observe", live)
    actions = {k: a for k, ep in enumerate(episodes) if ep.active and (a := _act(ep, observations[k])) is not None}
    clock.lap("policy", live)
    motions = {
        k: action_motion(a, executor.gripper[k] > 0, episodes[k].held)
        for k, a in actions.items()
        if not poses_near(a.pose, observations[k][0].tcp_pose)
    }
    plans = executor.plan(motions)
    clock.lap("planning", [episodes[k] for k in motions])
    for k, plan in plans.items():
        if not plan.success:
            episodes[k].end(f"planner: decision_{episodes[k].result.decisions}: {plan.reason}", True)
            del actions[k]
    executor.follow({k: p.path for k, p in plans.items() if p.success})
    commands = {k: gripper_command(a) for k, a in actions.items()}
    switch = {k: c for k, c in commands.items() if abs(c - executor.gripper[k]) > 1e-3}
    if switch:
        executor.set_gripper(switch)
        holding = batch.held()
        for k in switch:
            if episodes[k].held and not holding[k]:
                episodes[k].interactions += 3
            episodes[k].held = holding[k]
    done = batch.success()
    for k in actions:
        if done[k]:
            episodes[k].active = False
    clock.lap("execution", [episodes[k] for k in actions])
    for k, ep in enumerate(episodes):  # an episode that ended this round keeps the success it ended with
        if not ep.active and not ep.recorded:
            ep.record(done[k], clock.elapsed())


def run_batch(
    batch, planners: PlannerPool | None, policies: list[Policy], demo: Demo, task: str, episodes, protocol: Protocol
) -> list[EpisodeResult]:
    """Runs ``episodes`` ((seed, trial) pairs, at most ``batch.n``) of ``task`` at once, episode k in env k with
    ``policies[k]``; returns their ``EpisodeResult``s. Never raises for what happens inside an episode."""
    budget = decision_budget(protocol, task)
    seeds = [layout_seed(protocol, s, t) for s, t in episodes]
    variation = demo.reset_options["variation"]
    eps = [
        Episode(
            EpisodeResult(task, policies[k].name, s, t, seeds[k], False, 0, 0, 0, variation, batch.sim_backend),
            policies[k],
        )
        for k, (s, t) in enumerate(episodes)
    ]
    clock = Clock()
    try:
        # spare envs (a short last batch) run the last layout, unrecorded
        batch.reset(seeds + [seeds[-1]] * (batch.n - len(eps)), demo.reset_options)
        executor = Executor(batch, planners)
        for ep in eps:
            try:
                ep.policy.reset(demo)
            except Exception as err:
                ep.end(crash_reason(err))
        clock.lap("reset", eps)
        for decision in range(1, budget + 1):  # every live episode makes its decision-th decision
            if not any(ep.active for ep in eps):
                break
            if hasattr(getattr(batch, "env", None), "decision"):  # a video.FrameRecorder captions with it
                batch.env.decision = decision
            _round(batch, executor, eps, clock)
        done = batch.success()
    except Exception as err:  # the batch itself failed (the simulator): every unfinished episode fails with it
        done = np.zeros(batch.n, dtype=bool)
        for ep in eps:
            if not ep.recorded:
                ep.end(f"batch: {type(err).__name__}: {err}")
    for k, ep in enumerate(eps):
        if not ep.recorded:  # still active when the budget ran out, or the batch failed
            ep.record(done[k], clock.elapsed())
        ep.result.interactions = ep.interactions + (2 if ep.held else 0)
        ep.result.perception = dict(ep.policy.perception)
    return [ep.result for ep in eps]


def run_episode(
    env, planner: MotionPlanner, policy: Policy, demo: Demo, task: str, seed: int, trial: int, protocol: Protocol
) -> EpisodeResult:
    """One evaluation episode on this process's single env and motion planner: a batch of one episode (``run_batch``,
    the one rollout loop); never raises for what happens inside the episode."""
    (result,) = run_batch(
        SceneBatch(env), PlannerPool(planner=planner), [policy], demo, task, [(seed, trial)], protocol
    )
    return result
