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
import torch

from manilong_ms.agents.planner import MotionPlanner, PlanResult
from manilong_ms.tasks.registry import get_solver

GRIPPER_OPEN_ACTION = 1.0  # the gripper controller's action is normalised: 1 open (0.04 m), -1 closed
GRIPPER_CLOSED_ACTION = -1.0
SETTLE_STEPS, SETTLE_TOL = 15, 2e-3
"""after a motion, hold its last target for up to this many steps until every arm joint is this close (rad)"""
GRIPPER_STEPS = 12
"""control steps a gripper action is given"""


class SolverFailed(RuntimeError):
    """A waypoint could not be planned; the message says which and why."""


def plan_to_goals(
    planner: MotionPlanner,
    qpos: np.ndarray,
    goals: list[sapien.Pose],
    tcp_q: np.ndarray,
    collision: bool = True,
    linear: bool = False,
    ignore: tuple[str, ...] = (),
) -> PlanResult:
    """Plans from ``qpos`` to the first reachable of equivalent ``goals``, tried from the orientation nearest the
    TCP's current quaternion ``tcp_q``; a failed result's reason lists every goal's."""
    reasons = []
    for goal in sorted(goals, key=lambda g: -abs(float(np.dot(g.q, tcp_q)))):
        result = planner.plan(qpos, goal, collision=collision, linear=linear, ignore=ignore)
        if result.success:
            return result
        reasons.append(result.reason)
    return PlanResult(False, reason=" | ".join(reasons))


@dataclass
class Executor:
    """Executes TCP-pose waypoints on a single CPU env."""

    env: object
    planner: MotionPlanner
    on_decision: Callable[[str, bool], None] | None = None
    """called before every waypoint with its label and whether it is planned with collision checking"""
    gripper: float = GRIPPER_OPEN_ACTION
    log: list[str] = field(default_factory=list)

    @property
    def base(self):
        return self.env.unwrapped

    def qpos(self) -> np.ndarray:
        return self.base.agent.robot.get_qpos()[0].cpu().numpy()

    def _step(self, arm_q: np.ndarray):
        action = np.hstack([arm_q, self.gripper]).astype(np.float32)
        return self.env.step(torch.from_numpy(action)[None] if self.base.num_envs > 1 else action)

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
        settle: int = SETTLE_STEPS,
        tol: float = SETTLE_TOL,
    ) -> PlanResult:
        """Plans to ``pose`` (screw, then RRT-Connect; a list gives equivalent goals, e.g. a symmetric grasp and
        its 180-degree flip, tried from the orientation nearest the current TCP's), follows the plan, then holds
        the last target for up to ``settle`` steps until every arm joint is within ``tol`` rad of it; raises
        SolverFailed if no goal can be planned. ``linear``, ``collision`` and ``ignore`` are those of
        ``MotionPlanner.plan``; obstacles are refreshed from the env's current state first."""
        self.decision(label, collision)
        self.planner.set_obstacles(self.base.planning_obstacles())
        tcp_q = self.base.agent.tcp.pose.q[0].cpu().numpy()
        goals = pose if isinstance(pose, list) else [pose]
        result = plan_to_goals(self.planner, self.qpos(), goals, tcp_q, collision, linear, ignore)
        if not result.success:
            raise SolverFailed(f"{label}: {result.reason}")
        for q in result.path:
            self._step(q)
        for _ in range(settle):
            if np.abs(self.qpos()[:7] - result.path[-1]).max() < tol:
                break
            self._step(result.path[-1])
        self.log.append(f"{label}: {result.method} {len(result.path)} steps")
        return result

    def set_gripper(self, value: float, label: str, steps: int = GRIPPER_STEPS) -> None:
        self.decision(label)
        self.gripper = value
        arm_q = self.qpos()[:7]
        for _ in range(steps):
            self._step(arm_q)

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
    """Resets ``env`` with ``seed`` and runs its task's scripted solver; returns the outcome."""
    base = env.unwrapped
    start = time.perf_counter()
    env.reset(seed=seed, options=options or {})
    if planner is None:
        planner = MotionPlanner.for_env(env)
    else:  # a planner reused across episodes must not plan against the previous episode's scene
        planner.set_obstacles(base.planning_obstacles())
    executor = Executor(env, planner, on_decision=on_decision)
    failure = ""
    try:
        get_solver(base.task_id)(base, executor)
    except SolverFailed as err:
        failure = str(err)
    executor.decision("end")
    success = bool(base.evaluate()["success"][0])
    return SolveOutcome(success, time.perf_counter() - start, int(base.elapsed_steps[0]), failure)
