"""The envs a batch of evaluation episodes runs in: one ManiSkill env holding ``num_envs`` sub-scenes
(``execution.SceneBatch`` on ``physx_cuda``: one batched point-cloud capture per decision round, every sub-scene
stepped at once), or a vector of single-env CPU processes, each a one-env ``SceneBatch`` (``ProcessBatch``:
physx_cpu holds one env, so this is how the lockstep logic runs, and is tested, without a GPU)."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import torch

from manilong_ms.agents.planner import Box
from manilong_ms.demos import make_demo_env
from manilong_ms.tasks.execution import SceneBatch


def scene_batch(task: str, num_envs: int = 1, sim_backend: str = "physx_cpu", **env_kwargs) -> SceneBatch:
    """A ``SceneBatch`` of ``num_envs`` envs of ``task`` (reset once, so that it can be queried)."""
    env = make_demo_env(task, num_envs=num_envs, sim_backend=sim_backend, **env_kwargs)
    env.reset(seed=0)
    return SceneBatch(env)


def _batch_worker(conn, task: str) -> None:
    """Serves one one-env ``SceneBatch`` over a pipe: (method, args) in, (ok, result or error) out."""
    torch.set_num_threads(1)
    batch = scene_batch(task)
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
    """``num_envs`` single-env CPU processes driven as one batch (the interface of ``SceneBatch``)."""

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


def make_batch(task: str, num_envs: int, backend: str, device: int | None = None) -> SceneBatch | ProcessBatch:
    """``cuda``: one env of ``num_envs`` on physx_cuda, simulated and rendered on CUDA device ``device`` (None:
    ManiSkill's default); ``cpu``: ``num_envs`` single-env processes."""
    if backend == "cuda":
        on = "" if device is None else f":{device}"
        return scene_batch(task, num_envs, f"physx_cuda{on}", render_backend=f"sapien_cuda{on}")
    return scene_batch(task) if num_envs == 1 else ProcessBatch(task, num_envs)
