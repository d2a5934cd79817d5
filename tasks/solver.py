"""Runs scripted solvers: plans each waypoint with the motion planner and steps the env along the plan.

The env must use the ``pd_joint_pos`` controller (one plan waypoint per control step, as ManiSkill's own
motion-planning solutions do). Decision points (before each waypoint) can be observed by a callback, which
is how the demonstration generator captures point clouds only where they are needed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import sapien

from manilong_ms.agents.planner import MotionPlanner, PlanResult
from manilong_ms.tasks.execution import (
    GRIPPER_CLOSED_ACTION,
    GRIPPER_OPEN_ACTION,
    Executor,
    Motion,
    PlannerPool,
    SceneBatch,
)
from manilong_ms.tasks.registry import get_solver


class SolverFailed(RuntimeError):
    """A waypoint could not be planned; the message says which and why."""


@dataclass
class SolverExecutor:
    """A scripted solver's moves on a single env: the rollouts' ``execution.Executor`` on a batch of one, with a
    label per waypoint and a callback before each (where a demonstration captures its decision frames)."""

    env: object
    planner: MotionPlanner
    on_decision: Callable[[str, bool], None] | None = None
    """called before every waypoint with its label and whether it is planned with collision checking"""
    log: list[str] = field(default_factory=list)

    def __post_init__(self):
        self.executor = Executor(SceneBatch(self.env), PlannerPool(planner=self.planner))

    @property
    def base(self):
        return self.env.unwrapped

    def qpos(self) -> np.ndarray:
        return self.base.agent.robot.get_qpos()[0].cpu().numpy()

    def decision(self, label: str, collision: bool = True) -> None:
        if self.on_decision is not None:
            self.on_decision(label, collision)

    def move(
        self,
        pose: sapien.Pose | list[sapien.Pose],
        collision: bool = True,
        linear: bool = False,
        ignore: tuple[str, ...] = (),
        label: str = "move",
        carried: tuple[str, ...] = (),
        self_motion: bool = False,
        then: sapien.Pose | None = None,
    ) -> PlanResult:
        """Plans to ``pose`` (a list gives equivalent goals, e.g. a symmetric grasp and its 180-degree flip) and
        follows the plan (``Executor.move``); raises SolverFailed if no goal can be planned. ``linear``,
        ``collision``, ``ignore``, ``carried``, ``self_motion`` and ``then`` are those of ``MotionPlanner.plan``."""
        self.decision(label, collision)
        goals = tuple(pose) if isinstance(pose, list) else (pose,)
        (result,) = self.executor.move(
            {0: Motion(goals, collision, linear, ignore, self_motion=self_motion, carried=carried, then=then)}
        ).values()
        if not result.success:
            raise SolverFailed(f"{label}: {result.reason}")
        self.log.append(f"{label}: {result.method} {len(result.path)} steps")
        return result

    def set_gripper(self, value: float, label: str) -> None:
        self.decision(label)
        self.executor.set_gripper({0: value})

    def open_gripper(self, label: str = "open") -> None:
        self.set_gripper(GRIPPER_OPEN_ACTION, label)

    def close_gripper(self, label: str = "close") -> None:
        self.set_gripper(GRIPPER_CLOSED_ACTION, label)


@dataclass
class SolveOutcome:
    success: bool
    seconds: float
    steps: int
    failure: str = ""


def run_solver(
    env,
    seed: int,
    options: dict | None = None,
    on_decision: Callable[[str, bool], None] | None = None,
    planner: MotionPlanner | None = None,
) -> SolveOutcome:
    """Resets ``env`` with ``seed`` and runs its task's scripted solver; returns the outcome. A single env is rebuilt
    for the episode, as the rollouts' are (``execution.SceneBatch.reset``): after a plain reset PhysX keeps contact
    state from the episodes before, and SlideCabinetOpenAndPlaceCups' seed 21 failed after seeds 0-20 in the same env
    and succeeded in a new one."""
    base = env.unwrapped
    start = time.perf_counter()
    options = options or {}
    if base.num_envs == 1:  # rebuilt by the unwrapped env, so that a recording wrapper keeps the options as given
        base.reset(seed=seed, options=dict(options, reconfigure=True))
    env.reset(seed=seed, options=options)
    if planner is None:
        planner = MotionPlanner.for_env(env)
    else:  # a planner reused across episodes must not check a solver's moves against the previous episode's scene
        planner.set_obstacles(base.planning_obstacles())
    executor = SolverExecutor(env, planner, on_decision=on_decision)
    failure = ""
    try:
        get_solver(base.task_id)(base, executor)
    except SolverFailed as err:
        failure = str(err)
    executor.decision("end")
    success = bool(base.evaluate()["success"][0])
    return SolveOutcome(success, time.perf_counter() - start, int(base.elapsed_steps[0]), failure)
