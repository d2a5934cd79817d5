"""The one executor: how a motion or a gripper change is carried out, for the scripted solvers (a batch of one) and
for every evaluation rollout (a batch of one in a CPU worker, or many in lockstep).

A motion is planned by a ``MotionPlanner`` (screw, then RRT-Connect, or a straight TCP line; see
``agents.planner``) to the first reachable of its equivalent goals, nearest the TCP's orientation first. The plans
of a batch are followed in lockstep, one joint target per control step: a shorter path holds its last target and an
env without a motion holds its last target. Then each env that moved holds its path's end for up to
``SETTLE_STEPS`` until every arm joint is within ``SETTLE_TOL`` of it. A gripper change is ``GRIPPER_STEPS`` control
steps with the arm held where it is. A motion that cannot be planned is not executed: its ``PlanResult`` says why,
and its env holds still.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import sapien
import torch

from manilong_ms.agents.planner import Box, MotionPlanner, PlanResult
from manilong_ms.pools import spawn_pool

GRIPPER_OPEN_ACTION = 1.0  # the gripper controller's action is normalised: 1 open (0.04 m), -1 closed
GRIPPER_CLOSED_ACTION = -1.0
SETTLE_STEPS, SETTLE_TOL = 15, 2e-3
"""after a motion, hold its last target for up to this many steps until every arm joint is this close (rad)"""
GRIPPER_STEPS = 12
"""control steps a gripper action is given"""


@dataclass(frozen=True)
class Motion:
    """One TCP motion: equivalent ``goals`` (e.g. a symmetric grasp and its half turn), planned around the
    obstacles or not (``collision``), as a straight TCP line or not (``linear``), ``ignore``: the obstacles left
    out (what the gripper is about to grasp), ``carried``: those it holds, moved with the TCP and checked against the
    rest (``MotionPlanner.plan``)."""

    goals: tuple[sapien.Pose, ...]
    collision: bool = True
    linear: bool = False
    ignore: tuple[str, ...] = ()
    fallbacks: tuple[sapien.Pose, ...] = ()
    """goals tried in this order where none of ``goals`` can be reached (a held cup turned about its axis)"""
    self_motion: bool = False
    """a linear motion whose line fails may start from another arm configuration (``MotionPlanner.plan``)"""
    carried: tuple[str, ...] = ()
    then: sapien.Pose | None = None
    """where the TCP goes straight on to after this motion (``MotionPlanner.plan``)"""
    straight_first: bool = False
    """a collision-checked motion tried as a straight TCP line first (``MotionPlanner.plan``)"""


def plan_to_goals(planner: MotionPlanner, qpos: np.ndarray, motion: Motion, tcp_q: np.ndarray) -> PlanResult:
    """Plans from ``qpos`` to the first reachable of the motion's goals, tried from the orientation nearest the
    TCP's current quaternion ``tcp_q``, then of its fallbacks in their order; a failed result's reason lists every
    goal's."""
    reasons = []
    for goal in sorted(motion.goals, key=lambda g: -abs(float(np.dot(g.q, tcp_q)))) + list(motion.fallbacks):
        result = planner.plan(
            qpos,
            goal,
            motion.collision,
            motion.linear,
            motion.ignore,
            motion.self_motion,
            motion.carried,
            motion.then,
            motion.straight_first,
        )
        if result.success:
            return result
        reasons.append(result.reason)
    return PlanResult(False, reason=" | ".join(reasons))


@dataclass(frozen=True)
class PlanRequest:
    """What a planner needs to plan one env's motion: where the arm is and what is in the way."""

    qpos: np.ndarray
    tcp_q: np.ndarray
    obstacles: list[Box]
    motion: Motion


def plan_request(planner: MotionPlanner, request: PlanRequest) -> PlanResult:
    """``request`` planned against its own obstacles; a crash is that motion's failure, not the batch's."""
    try:
        planner.set_obstacles(request.obstacles)
        return plan_to_goals(planner, request.qpos, request.motion, request.tcp_q)
    except Exception as err:
        return PlanResult(False, reason=f"{type(err).__name__}: {err}")


_POOL_PLANNER: list[MotionPlanner] = []
"""the planner of a ``PlannerPool`` process (set by its initializer in that process only)"""


def _init_pool_process(arguments: dict) -> None:
    torch.set_num_threads(1)
    _POOL_PLANNER.append(MotionPlanner(**arguments))


def _plan_in_pool(request: PlanRequest) -> PlanResult:
    return plan_request(_POOL_PLANNER[0], request)


class PlannerPool:
    """Motion planners: ``planner`` in this process, or with ``workers`` > 0 one in each of that many processes,
    built from ``arguments`` (``MotionPlanner.arguments``); one request per env and round."""

    def __init__(self, arguments: dict | None = None, workers: int = 0, planner: MotionPlanner | None = None):
        self._pool = None
        self._planner = planner
        if workers > 0:
            self._pool = spawn_pool(workers, _init_pool_process, (arguments,))
        elif planner is None:
            self._planner = MotionPlanner(**arguments)

    def plan(self, requests: list[PlanRequest]) -> list[PlanResult]:
        if self._pool is None:
            return [plan_request(self._planner, r) for r in requests]
        return list(self._pool.map(_plan_in_pool, requests))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()


class Scene(Protocol):
    """What the executor drives: ``n`` envs stepped together (``SceneBatch``, or single-env processes)."""

    n: int

    def state(self) -> tuple[np.ndarray, np.ndarray]: ...

    def obstacles(self) -> list[list[Box]]: ...

    def step(self, actions: np.ndarray) -> None: ...


class SceneBatch:
    """One env holding a batch of episodes, one per sub-scene (physx_cuda; physx_cpu holds one): a
    ``demos.make_demo_env`` env, possibly wrapped (a video recorder around it sees every step)."""

    def __init__(self, env):
        self.env = env
        self.base = env.unwrapped
        self.n = self.base.num_envs
        self.sim_backend = self.base.backend.sim_backend

    def planner_arguments(self) -> dict:
        return MotionPlanner.arguments(self.env)

    def reset(self, seeds: list[int], options: dict) -> None:
        # A single env is rebuilt for every episode (reconfigure, 0.2-0.3 s; the same layout): after a plain reset
        # PhysX keeps contact state from the episodes before, which moved one seed's post-contact poses by up to
        # 3 mm depending on what the env had run. Sub-scenes of a GPU env cannot be rebuilt one by one.
        rebuild = dict(reconfigure=True) if self.n == 1 else {}
        for i, seed in enumerate(seeds):  # one at a time: env i draws the layout a single env draws for its seed
            env_idx = torch.tensor([i], device=self.base.device)
            self.env.reset(seed=seed, options=dict(options, **rebuild, env_idx=env_idx))

    def observe(self) -> list:
        return self.base.observations()

    def obstacles(self) -> list[list[Box]]:
        return [self.base.planning_obstacles(i) for i in range(self.n)]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (n, dof) and TCP quaternions (n, 4)."""
        return self.base.agent.robot.get_qpos().cpu().numpy(), self.base.agent.tcp.pose.q.cpu().numpy()

    def step(self, actions: np.ndarray) -> None:
        self.env.step(torch.as_tensor(actions, dtype=torch.float32, device=self.base.device))

    def held(self) -> list[tuple[str, ...]]:
        """Per env, the names of what the gripper holds."""
        objects = self.base.graspable_objects()
        mask = self.base.agent.grasped(list(objects.values())).cpu().numpy()
        return [tuple(name for name, grasped in zip(objects, row, strict=True) if grasped) for row in mask]

    def success(self) -> np.ndarray:
        return self.base.evaluate()["success"].cpu().numpy().astype(bool)

    def close(self) -> None:
        self.env.close()


def lockstep(paths: dict[int, np.ndarray], hold: np.ndarray) -> np.ndarray:
    """(T, n, 7) joint targets following every env's path at once: T is the longest path's length; a shorter path
    holds its last target, and an env without a path holds ``hold[i]`` (its last target)."""
    steps = max((len(p) for p in paths.values()), default=0)
    out = np.repeat(np.asarray(hold, dtype=np.float64)[None], steps, 0)
    for i, path in paths.items():
        out[: len(path), i] = path
        out[len(path) :, i] = path[-1]
    return out


class Executor:
    """Carries out motions and gripper changes on every env of ``scene`` at once, planned by ``planners``. It keeps
    each env's arm target and gripper command; ``sync`` takes them from the scene (after a reset)."""

    def __init__(self, scene: Scene, planners: PlannerPool):
        self.scene = scene
        self.planners = planners
        self.sync()

    def sync(self) -> None:
        """Arm targets where the arms are, grippers open (the state every episode starts in)."""
        self.targets = self.scene.state()[0][:, :7].astype(np.float64)
        self.gripper = np.full(self.scene.n, GRIPPER_OPEN_ACTION)

    def _step(self) -> None:
        self.scene.step(np.hstack([self.targets, self.gripper[:, None]]))

    def plan(self, motions: dict[int, Motion]) -> dict[int, PlanResult]:
        """Each env's motion planned from where its arm is now, against its current obstacles."""
        if not motions:
            return {}
        qpos, tcp_q = self.scene.state()
        obstacles = self.scene.obstacles()
        requests = [PlanRequest(qpos[k], tcp_q[k], obstacles[k], m) for k, m in motions.items()]
        return dict(zip(motions, self.planners.plan(requests), strict=True))

    def follow(self, paths: dict[int, np.ndarray]) -> None:
        """Every env's joint path at once, then settling at the paths' ends."""
        if not paths:
            return
        for targets in lockstep(paths, self.targets):
            self.targets[:] = targets
            self._step()
        for _ in range(SETTLE_STEPS):
            q = self.scene.state()[0][:, :7]
            if all(np.abs(q[k] - path[-1]).max() < SETTLE_TOL for k, path in paths.items()):
                break
            self._step()

    def move(self, motions: dict[int, Motion]) -> dict[int, PlanResult]:
        """Plans every env's motion and follows those that could be planned; returns every env's plan."""
        plans = self.plan(motions)
        self.follow({k: p.path for k, p in plans.items() if p.success})
        return plans

    def set_gripper(self, commands: dict[int, float]) -> None:
        """Sets the gripper command of each env in ``commands`` and gives it ``GRIPPER_STEPS`` steps, the arms of
        those envs held where they are now."""
        if not commands:
            return
        q = self.scene.state()[0][:, :7]
        for k, value in commands.items():
            self.gripper[k] = value
            self.targets[k] = q[k]
        for _ in range(GRIPPER_STEPS):
            self._step()
