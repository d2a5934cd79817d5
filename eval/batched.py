"""The rollout loop: a batch of one-shot episodes advanced decision by decision in lockstep (a single episode, as
the CPU worker pool runs them, is a batch of one on that worker's env and planner).

A batch is either one ManiSkill env holding ``num_envs`` episodes (``SceneBatch`` on ``physx_cuda``: one batched
point-cloud capture per decision round, every sub-scene stepped at once) or a vector of single-env CPU processes,
each a one-env ``SceneBatch`` (``ProcessBatch``: physx_cpu holds one env, so this is how the lockstep logic runs,
and is tested, without a GPU). Each round: observe every env, let each active episode's policy act, plan every
motion in a pool of motion-planner processes, follow the joint paths in lockstep (a shorter path holds its last
target, an env without a motion holds its last target), then set the grippers that change, likewise. An episode
ends when its policy is done, on success, on its decision budget, on a planning failure, or on an exception in
that episode only; its success is read when it ends, and ended episodes hold still until the batch is done.
Env ``i`` is reset on its own with its episode's seed, so its layout is the one a single CPU env gets for that
seed. A round's seconds are shared among the episodes active in it.
"""

from __future__ import annotations

import multiprocessing as mp
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import sapien
import torch

from manilong_ms.agents.planner import Box, MotionPlanner, PlanResult
from manilong_ms.geometry import poses_near
from manilong_ms.tasks.solver import (
    GRIPPER_CLOSED_ACTION,
    GRIPPER_OPEN_ACTION,
    GRIPPER_STEPS,
    SETTLE_STEPS,
    SETTLE_TOL,
    plan_to_goals,
)

HALF_TURN = np.diag([-1.0, -1.0, 1.0, 1.0])
"""a half turn about the TCP's approach (z) axis"""


def action_record(action) -> dict:
    """An action as the episode record keeps it."""
    return dict(
        pose=np.round(action.pose, 5).tolist(),
        gripper_open=action.gripper_open,
        collision=action.collision,
        demo_step=action.demo_step,
    )


def motion_goals(action, gripper_open: bool) -> list[sapien.Pose]:
    """The action's pose and, while the gripper is open, its half turn about the approach axis (an open
    parallel-jaw gripper is the same after it)."""
    goals = [sapien.Pose(action.pose)]
    if gripper_open:
        goals.append(sapien.Pose(action.pose @ HALF_TURN))
    return goals


def held_objects(base) -> list[tuple[str, ...]]:
    """Per env, the names of what the gripper holds."""
    objects = base.graspable_objects()
    mask = base.agent.grasped(list(objects.values())).cpu().numpy()
    return [tuple(name for name, grasped in zip(objects, row, strict=True) if grasped) for row in mask]


def lockstep(paths: dict[int, np.ndarray], hold: np.ndarray) -> np.ndarray:
    """(T, n, 7) joint targets following every env's path at once: T is the longest path's length; a shorter path
    holds its last target, and an env without a path holds ``hold[i]`` (its last target)."""
    steps = max((len(p) for p in paths.values()), default=0)
    out = np.repeat(np.asarray(hold, dtype=np.float64)[None], steps, 0)
    for i, path in paths.items():
        out[: len(path), i] = path
        out[len(path) :, i] = path[-1]
    return out


# ------------------------------------------------------------------------------------------------ batches
class SceneBatch:
    """One env holding the batch's episodes, one per sub-scene (physx_cuda; physx_cpu holds one): a
    ``make_demo_env`` env, possibly wrapped (a video recorder around it sees every step)."""

    def __init__(self, env):
        self.env = env
        self.base = env.unwrapped
        self.n = self.base.num_envs
        self.sim_backend = self.base.backend.sim_backend

    @classmethod
    def make(cls, task: str, num_envs: int = 1, sim_backend: str = "physx_cpu") -> SceneBatch:
        from manilong_ms.demos import make_demo_env

        env = make_demo_env(task, num_envs=num_envs, sim_backend=sim_backend)
        env.reset(seed=0)
        return cls(env)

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
        return held_objects(self.base)

    def success(self) -> np.ndarray:
        return self.base.evaluate()["success"].cpu().numpy().astype(bool)

    def close(self) -> None:
        self.env.close()


def _batch_worker(conn, task: str) -> None:
    """Serves one one-env ``SceneBatch`` over a pipe: (method, args) in, (ok, result or error) out."""
    import manilong_ms.tasks  # noqa: F401

    torch.set_num_threads(1)
    batch = SceneBatch.make(task)
    while True:
        name, args = conn.recv()
        if name == "close":
            batch.close()
            conn.close()
            return
        try:
            conn.send((True, getattr(batch, name)(*args)))
        except Exception as err:  # the caller re-raises it
            conn.send((False, f"{type(err).__name__}: {err}"))


class ProcessBatch:
    """``num_envs`` single-env CPU processes driven as one batch."""

    def __init__(self, task: str, num_envs: int):
        ctx = mp.get_context("spawn")
        self.n = num_envs
        self.sim_backend = "physx_cpu"
        self._conns, self._procs = [], []
        for _ in range(num_envs):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_batch_worker, args=(child, task), daemon=True)
            proc.start()
            self._conns.append(parent)
            self._procs.append(proc)

    def _all(self, name: str, per_env_args: list[tuple] | None = None) -> list:
        for i, conn in enumerate(self._conns):
            conn.send((name, per_env_args[i] if per_env_args else ()))
        replies = [conn.recv() for conn in self._conns]
        for ok, value in replies:
            if not ok:
                raise RuntimeError(f"batch env {name}: {value}")
        return [value for _, value in replies]

    def planner_arguments(self) -> dict:
        return self._all("planner_arguments")[0]  # the same robot in every process

    def reset(self, seeds: list[int], options: dict) -> None:
        self._all("reset", [([s], options) for s in seeds])

    def observe(self) -> list:
        return [obs[0] for obs in self._all("observe")]

    def obstacles(self) -> list[list[Box]]:
        return [boxes[0] for boxes in self._all("obstacles")]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        states = self._all("state")
        return np.concatenate([q for q, _ in states]), np.concatenate([t for _, t in states])

    def step(self, actions: np.ndarray) -> None:
        self._all("step", [(actions[i : i + 1],) for i in range(self.n)])

    def held(self) -> list[tuple[str, ...]]:
        return [h[0] for h in self._all("held")]

    def success(self) -> np.ndarray:
        return np.concatenate(self._all("success"))

    def close(self) -> None:
        for conn, proc in zip(self._conns, self._procs, strict=True):
            conn.send(("close", ()))
            proc.join(timeout=30)


def make_batch(task: str, num_envs: int, backend: str) -> SceneBatch | ProcessBatch:
    """``cuda``: one env of ``num_envs`` on physx_cuda; ``cpu``: ``num_envs`` single-env processes."""
    if backend == "cuda":
        return SceneBatch.make(task, num_envs, "physx_cuda")
    return SceneBatch.make(task) if num_envs == 1 else ProcessBatch(task, num_envs)


# ------------------------------------------------------------------------------------------------ planning
@dataclass(frozen=True)
class PlanRequest:
    qpos: np.ndarray
    goals: list
    tcp_q: np.ndarray
    obstacles: list[Box]
    collision: bool
    linear: bool
    ignore: tuple[str, ...]


_PLANNER: dict = {}


def _init_planner(arguments: dict) -> None:
    torch.set_num_threads(1)
    _PLANNER["planner"] = MotionPlanner(**arguments)


def _plan(request: PlanRequest) -> PlanResult:
    planner = _PLANNER["planner"]
    r = request
    try:
        planner.set_obstacles(r.obstacles)
        return plan_to_goals(planner, r.qpos, r.goals, r.tcp_q, r.collision, r.linear, r.ignore)
    except Exception as err:  # one request's crash is its episode's planning failure, not the batch's
        return PlanResult(False, reason=f"{type(err).__name__}: {err}")


class PlannerPool:
    """Motion planners in ``workers`` processes built from ``arguments`` (``MotionPlanner.arguments``), or with
    ``workers`` 0 in this process (``planner``: this process's own, else one built from ``arguments``); one
    request per env and round."""

    def __init__(self, arguments: dict | None = None, workers: int = 0, planner: MotionPlanner | None = None):
        self._pool = None
        if workers > 0:
            ctx = mp.get_context("spawn")
            self._pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_planner, initargs=(arguments,))
        elif planner is not None:
            _PLANNER["planner"] = planner
        else:
            _init_planner(arguments)

    def plan(self, requests: list[PlanRequest]) -> list[PlanResult]:
        if self._pool is None:
            return [_plan(r) for r in requests]
        return list(self._pool.map(_plan, requests))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()


# ------------------------------------------------------------------------------------------------ rollouts
def _crash(err: Exception) -> str:
    """An episode's failure reason for an exception raised in it: the error and the line that raised it."""
    return f"{type(err).__name__}: {err} | {traceback.format_exc(limit=3).splitlines()[-2].strip()}"


def run_batch(batch, planners: PlannerPool, policies: list, demo, task: str, episodes: list[tuple[int, int]], protocol):
    """Runs ``episodes`` ((seed, trial) pairs, at most ``batch.n``) of ``task`` at once, episode k in env k with
    ``policies[k]``; returns their ``EpisodeResult``s. Never raises for what happens inside an episode."""
    from manilong_ms.datasets import episode_seed
    from manilong_ms.eval.rollout import EpisodeResult, decision_budget

    n = len(episodes)
    budget = decision_budget(protocol, task)
    seeds = [episode_seed("eval", s * protocol.trials + t) for s, t in episodes]
    seeds += [seeds[-1]] * (batch.n - n)  # spare envs (a short last batch) run the last layout, unrecorded
    variation = demo.reset_options["variation"]
    results = [
        EpisodeResult(task, policies[k].name, s, t, seeds[k], False, 0, 0, 0, variation, batch.sim_backend)
        for k, (s, t) in enumerate(episodes)
    ]
    start = time.perf_counter()
    active = np.zeros(batch.n, dtype=bool)
    active[:n] = True
    recorded = np.zeros(n, dtype=bool)  # an ended episode's success and seconds are written
    held: list[tuple[str, ...]] = [()] * batch.n
    interactions = [0] * n
    gripper = np.full(batch.n, GRIPPER_OPEN_ACTION)
    clock = time.perf_counter()

    def lap(part: str, envs) -> None:
        nonlocal clock
        now = time.perf_counter()
        share = (now - clock) / max(len(envs), 1)
        for k in envs:
            results[k].timing[part] += share
        clock = now

    def end(k: int, failure: str = "", planner_failure: bool = False) -> None:
        active[k] = False
        results[k].failure = failure
        results[k].planner_failures += int(planner_failure)

    def step_all(targets: np.ndarray) -> None:
        batch.step(np.hstack([targets, gripper[:, None]]))

    try:
        batch.reset(seeds, demo.reset_options)
        for k in range(n):
            try:
                policies[k].reset(demo)
            except Exception as err:
                end(k, _crash(err))
        qpos, _ = batch.state()
        targets = qpos[:, :7].astype(np.float64)
        lap("reset", range(n))
        for decision in range(1, budget + 1):  # every live episode makes its decision-th decision
            live = [k for k in range(n) if active[k]]
            if not live:
                break
            if hasattr(getattr(batch, "env", None), "decision"):  # a video.FrameRecorder captions with it
                batch.env.decision = decision
            observations = batch.observe()
            lap("observe", live)
            actions = {}
            for k in live:
                try:
                    obs, seg = observations[k]
                    action = policies[k].act(obs, seg if policies[k].privileged else None)
                except Exception as err:
                    end(k, _crash(err))
                    continue
                if action is None:
                    active[k] = False
                    continue
                results[k].decisions += 1
                results[k].actions.append(action_record(action))
                if not np.all(np.isfinite(action.pose)):
                    end(k, f"planner: decision {results[k].decisions}: the policy returned a non-finite pose", True)
                    continue
                actions[k] = action
            lap("policy", live)
            movers = [k for k, a in actions.items() if not poses_near(a.pose, observations[k][0].tcp_pose)]
            if movers:
                obstacles = batch.obstacles()
                requests = [
                    PlanRequest(
                        observations[k][0].qpos,  # nothing has moved since the observation
                        motion_goals(actions[k], gripper[k] > 0),
                        sapien.Pose(observations[k][0].tcp_pose).q,
                        obstacles[k],
                        actions[k].collision,
                        not actions[k].collision,
                        held[k],
                    )
                    for k in movers
                ]
                plans = dict(zip(movers, planners.plan(requests), strict=True))
                lap("planning", movers)
                paths = {}
                for k, plan in plans.items():
                    if plan.success:
                        paths[k] = plan.path
                    else:
                        end(k, f"planner: decision_{results[k].decisions}: {plan.reason}", True)
                        del actions[k]
                for targets_now in lockstep(paths, targets):
                    targets[:] = targets_now
                    step_all(targets)
                for _ in range(SETTLE_STEPS):
                    q = batch.state()[0][:, :7]
                    if all(np.abs(q[k] - paths[k][-1]).max() < SETTLE_TOL for k in paths):
                        break
                    step_all(targets)
            switch = [k for k, a in actions.items() if a.gripper_open != (gripper[k] > 0)]
            if switch:
                q = batch.state()[0][:, :7]
                for k in switch:
                    gripper[k] = GRIPPER_OPEN_ACTION if actions[k].gripper_open else GRIPPER_CLOSED_ACTION
                    targets[k] = q[k]
                for _ in range(GRIPPER_STEPS):
                    step_all(targets)
                holding = batch.held()
                for k in switch:
                    if held[k] and not holding[k]:
                        interactions[k] += 3
                    held[k] = holding[k]
            done = batch.success()
            for k in actions:
                if done[k]:
                    active[k] = False
            lap("execution", list(actions))
            for k in range(n):  # an episode that ended this round keeps the success it ended with
                if not active[k] and not recorded[k]:
                    results[k].success, results[k].seconds, recorded[k] = (
                        bool(done[k]),
                        time.perf_counter() - start,
                        True,
                    )
        done = batch.success()
    except Exception as err:  # the batch itself failed (the simulator): every unfinished episode fails with it
        done = np.zeros(batch.n, dtype=bool)
        for k in range(n):
            if not recorded[k]:
                end(k, f"batch: {type(err).__name__}: {err}")
    for k in range(n):
        if not recorded[k]:  # still active when the budget ran out, or the batch failed
            results[k].success, results[k].seconds = bool(done[k]), time.perf_counter() - start
        results[k].interactions = interactions[k] + (2 if held[k] else 0)
        results[k].perception = dict(policies[k].perception)
    return results
