"""Speed benchmarks, always as ratios to ManiSkill's own ``PickCube-v1`` measured in the same run."""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import gymnasium as gym
import mani_skill.envs  # noqa: F401  (registers PickCube-v1, the reference task)
import numpy as np
import torch
from tqdm import tqdm

from manilong_ms.datasets import env_and_planner, generate_episode
from manilong_ms.tasks.registry import TASKS
from manilong_ms.tasks.solver import run_solver
from manilong_ms.usage import AtLeast, Task

REFERENCE_TASK = "PickCube-v1"


def _steps_per_second(env: gym.Env, steps: int, seed: int = 0) -> float:
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    low, high = env.action_space.low, env.action_space.high
    actions = [torch.as_tensor(rng.uniform(low, high, shape).astype(np.float32) * 0.1) for _ in range(steps)]
    env.step(actions[0])
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps / (time.perf_counter() - start)


class _ActionLog(gym.Wrapper):
    """Passes every step through and keeps its action."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.actions: list[torch.Tensor] = []

    def step(self, action):
        self.actions.append(torch.as_tensor(action).clone())
        return self.env.step(action)


def _solver_actions(env: gym.Env, seed: int) -> list[torch.Tensor]:
    """The control actions of the task's scripted solver on ``seed`` (``env`` in ``pd_joint_pos``)."""
    log = _ActionLog(env)
    run_solver(log, seed)
    return log.actions


def _replay_steps_per_second(env: gym.Env, actions: list[torch.Tensor], seed: int) -> float:
    """Control steps per second replaying ``actions`` from ``seed``'s layout, rebuilt as ``run_solver`` rebuilds it:
    the task's objects grasped, dragged and put down, which small random arm moves never do."""
    env.unwrapped.reset(seed=seed, options=dict(reconfigure=True))
    env.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return len(actions) / (time.perf_counter() - start)


def seconds_per_call(fn: Callable[[], object], repeats: int, cuda: bool = False) -> float:
    """Median seconds per call after one warm-up call (the first render compiles shaders, the first
    network call allocates); with ``cuda``, the device is synchronised around every call."""
    fn()
    times = []
    for _ in range(repeats):
        if cuda:
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if cuda:
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def _median(values: list[float]) -> float:
    return float(np.median(values))


def _make(task: str, control_mode: str = "pd_joint_delta_pos", **kwargs) -> gym.Env:
    return gym.make(task, control_mode=control_mode, reward_mode="sparse", **kwargs)


@dataclass
class SimBench:
    """Control steps per second and seconds per point-cloud capture, ours against PickCube-v1."""

    tasks: Annotated[list[str], Task()] = field(default_factory=list)
    """task ids to measure (default: every registered ManiLong task)"""
    steps: Annotated[int, AtLeast(1)] = 500
    """control steps timed per task"""
    captures: Annotated[int, AtLeast(1)] = 5
    """point-cloud captures timed per task and round"""
    rounds: Annotated[int, AtLeast(1)] = 3
    """rounds per task, each timing the reference and the task back to back"""
    sim_backend: Literal["physx_cpu", "physx_cuda"] = "physx_cpu"
    """the simulator (physx_cuda needs a GPU)"""
    while_solving: bool = False
    """also time the steps of the task's scripted solution (seed 0) replayed: the task's objects grasped and moved
    (a rope dragged), not only the arm's small random moves"""
    json: bool = False
    """print the report as JSON"""

    def run(self) -> dict:
        task_ids = self.tasks or sorted(TASKS)
        ref_env = _make(REFERENCE_TASK, obs_mode="state_dict", sim_backend=self.sim_backend)
        ref_pc_env = _make(REFERENCE_TASK, obs_mode="pointcloud", sim_backend=self.sim_backend)
        ref_pc_env.reset(seed=0)

        def ref_capture() -> float:
            return seconds_per_call(lambda: ref_pc_env.unwrapped.get_obs(), self.captures)

        rows, ref_steps, ref_captures = [], [], []
        for task in tqdm(task_ids, desc="bench sim"):
            env = _make(task, obs_mode="state_dict", sim_backend=self.sim_backend)
            # the reference is measured again beside every round of every task, and each ratio is the median over
            # rounds of ratios measured back to back: the load of a shared machine changes within a run
            pairs = [
                (_steps_per_second(ref_env, self.steps), _steps_per_second(env, self.steps)) for _ in range(self.rounds)
            ]
            captures = [
                (ref_capture(), seconds_per_call(env.unwrapped.capture_point_cloud, self.captures))
                for _ in range(self.rounds)
            ]
            env.close()
            ref_steps += [r for r, _ in pairs]
            ref_captures += [r for r, _ in captures]
            row = dict(
                task=task,
                steps_per_second=_median([t for _, t in pairs]),
                steps_ratio_to_reference=_median([t / r for r, t in pairs]),
                seconds_per_capture=_median([t for _, t in captures]),
                capture_ratio_to_reference=_median([t / r for r, t in captures]),
            )
            if self.while_solving:
                solving = _make(task, "pd_joint_pos", obs_mode="state_dict", sim_backend=self.sim_backend)
                actions = _solver_actions(solving, 0)
                solved = [
                    (_steps_per_second(ref_env, self.steps), _replay_steps_per_second(solving, actions, 0))
                    for _ in range(self.rounds)
                ]
                solving.close()
                ref_steps += [r for r, _ in solved]
                row.update(
                    solving_steps=len(actions),
                    solving_steps_per_second=_median([t for _, t in solved]),
                    solving_ratio_to_reference=_median([t / r for r, t in solved]),
                )
            rows.append(row)
        ref_env.close()
        ref_pc_env.close()
        ref_sps, ref_capture_s = _median(ref_steps), _median(ref_captures)
        report = dict(
            backend=self.sim_backend,
            controller="pd_joint_delta_pos",
            solving_controller="pd_joint_pos",
            reward_mode="sparse",
            reference=dict(
                task=REFERENCE_TASK,
                steps_per_second=ref_sps,
                seconds_per_capture=ref_capture_s,
                capture="obs_mode=pointcloud get_obs, 1 camera 128x128",
            ),
            ours_capture="capture_point_cloud: 4 cameras 128x128, crop, self-filter, voxel, FPS to 4096",
            tasks=rows,
        )
        if self.json:
            print(json.dumps(report, indent=2))
        else:
            print(f"reference {REFERENCE_TASK}: {ref_sps:.0f} steps/s, {ref_capture_s * 1000:.0f} ms per point cloud")
            for r in rows:
                solving = (
                    f"  solving {r['solving_steps_per_second']:6.0f} steps/s (x{r['solving_ratio_to_reference']:.2f})"
                    if "solving_steps_per_second" in r
                    else ""
                )
                print(
                    f"{r['task']:32s} {r['steps_per_second']:8.0f} steps/s (x{r['steps_ratio_to_reference']:.2f})"
                    f"  {r['seconds_per_capture'] * 1000:7.0f} ms/capture (x{r['capture_ratio_to_reference']:.2f})"
                    + solving
                )
        return report


@dataclass
class GpuBench:
    """Builds every task with NUM_ENVS parallel envs on physx_cuda, resets, steps, captures batched point
    clouds and prints steps per second. Skips cleanly (exit 0) without CUDA."""

    num_envs: Annotated[int, AtLeast(1)] = 64
    """parallel envs (sub-scenes) per task"""
    steps: Annotated[int, AtLeast(1)] = 200
    """batched control steps timed per task"""
    captures: Annotated[int, AtLeast(1)] = 3
    """batched point-cloud captures timed per task"""
    json: bool = False
    """print the report as JSON"""

    def run(self) -> dict:
        if not torch.cuda.is_available():
            report = dict(skipped="no CUDA device: the GPU check needs physx_cuda")
            print(json.dumps(report))
            return report
        rows = []
        for task in [REFERENCE_TASK, *sorted(TASKS)]:
            env = _make(task, num_envs=self.num_envs, sim_backend="physx_cuda", obs_mode="state_dict")
            sps = _steps_per_second(env, self.steps)
            row = dict(
                task=task, num_envs=self.num_envs, steps_per_second=sps, env_steps_per_second=sps * self.num_envs
            )
            if task != REFERENCE_TASK:
                pc = env.unwrapped.capture_point_cloud()
                row["point_cloud_shape"] = list(pc.xyz.shape)
                row["seconds_per_batched_capture"] = seconds_per_call(
                    env.unwrapped.capture_point_cloud, self.captures, cuda=True
                )
                row["success_at_reset"] = float(env.unwrapped.evaluate()["success"].float().mean())
            env.close()
            rows.append(row)
        report = dict(device=torch.cuda.get_device_name(0), tasks=rows)
        print(json.dumps(report, indent=2) if self.json else "\n".join(map(str, rows)))
        return report


@dataclass
class GenerateBench:
    """Demonstrations per minute per worker for each task, with and without decision-frame point clouds
    (one worker process, scripted solver, files written to a temporary folder)."""

    tasks: Annotated[list[str], Task()] = field(default_factory=list)
    """task ids to measure (default: every registered ManiLong task)"""
    demos: Annotated[int, AtLeast(1)] = 3
    """demonstrations recorded per task and setting"""
    json: bool = False
    """print the report as JSON"""

    def run(self) -> dict:

        rows = []
        for task in self.tasks or sorted(TASKS):
            env_and_planner(task, video=False)  # build the env outside the timing
            row = dict(task=task)
            for label, pcs in (("with_point_clouds", True), ("without_point_clouds", False)):
                with tempfile.TemporaryDirectory() as tmp:
                    start = time.perf_counter()
                    for k in range(self.demos):
                        generate_episode(task, "train", str(Path(tmp)), k, point_clouds=pcs, video=False)
                    minutes = (time.perf_counter() - start) / 60
                row[f"demos_per_minute_{label}"] = self.demos / minutes
            rows.append(row)
        report = dict(workers=1, demos_per_task=self.demos, tasks=rows)
        if self.json:
            print(json.dumps(report, indent=2))
        else:
            for r in rows:
                print(
                    f"{r['task']:34s} {r['demos_per_minute_with_point_clouds']:6.1f} demos/min with point clouds, "
                    f"{r['demos_per_minute_without_point_clouds']:6.1f} without"
                )
        return report
