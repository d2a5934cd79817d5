"""Where evaluation episodes run: a pool of single-env worker processes (or this process), each keeping its policy
and the demonstrations it has loaded between episodes, and each episode on that process's env of its task."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from manilong_ms.datasets import env_and_planner
from manilong_ms.demos import Demo, load_demo
from manilong_ms.eval.protocol import Protocol, decision_budget
from manilong_ms.eval.rollout import run_episode
from manilong_ms.policy.base import Policy
from manilong_ms.pools import spawn_pool
from manilong_ms.video import FrameRecorder, header, outcome_text


@dataclass
class Worker:
    """What a worker keeps between its episodes: its policy and the demonstrations it has loaded."""

    policy: Policy
    demos: dict[str, Demo] = field(default_factory=dict)

    def demo(self, path: str) -> Demo:
        if path not in self.demos:
            self.demos[path] = load_demo(Path(path))
        return self.demos[path]


_POOL_WORKER: list[Worker] = []
"""the ``Worker`` of a pool process (set by its initializer, in that process only)"""


def _init_pool_process(make_policy: Callable[[], Policy], threads: int, visible_gpu: str | None) -> None:
    if visible_gpu is not None:  # before anything in this process starts CUDA
        os.environ["CUDA_VISIBLE_DEVICES"] = visible_gpu
    torch.set_num_threads(threads)
    _POOL_WORKER.append(Worker(make_policy()))


def _in_pool_process(fn: Callable, *job) -> object:
    return fn(_POOL_WORKER[0], *job)


@contextmanager
def episode_runner(
    make_policy: Callable[[], Policy],
    workers: int,
    policy: Policy | None = None,
    sharing: int = 1,
    visible_gpu: str | None = None,
) -> Iterator[Callable]:
    """``run(fn, jobs, desc=None)``, which yields ``fn(worker, *job)`` of each job as it finishes (with a progress
    bar named ``desc``; ``fn`` a module-level function, ``worker`` a ``Worker``): in ``workers`` single-env
    processes, each with its own policy from ``make_policy`` (they start on the first job), or, for 0, one after
    another in this process (with ``policy`` if given). ``sharing``: the commands' processes on this machine that
    run such pools (torchrun's ranks), which split its cores; ``visible_gpu``: the workers' ``CUDA_VISIBLE_DEVICES``
    (None: inherited)."""
    if workers == 0:
        worker = Worker(policy or make_policy())

        def run(fn, jobs, desc=None):
            for job in tqdm(jobs, desc=desc, disable=desc is None):
                yield fn(worker, *job)

        yield run
        return
    threads = max(1, (os.cpu_count() or 1) // (workers * sharing))
    pool = spawn_pool(workers, _init_pool_process, (make_policy, threads, visible_gpu))

    def run(fn, jobs, desc=None):
        futures = [pool.submit(_in_pool_process, fn, *job) for job in jobs]
        for fut in tqdm(as_completed(futures), total=len(futures), desc=desc, disable=desc is None):
            yield fut.result()

    with pool:
        yield run


def episode_job(
    worker: Worker, task: str, demo_path: str, seed: int, trial: int, protocol: Protocol, video_dir: str | None
) -> dict:
    """One episode on a new env of ``task`` (an ``EpisodeResult`` as a dict); ``video_dir``: where its mp4 goes
    (None: no video)."""
    video = video_dir is not None
    env, planner = env_and_planner(task, video=video)
    if video:
        env = FrameRecorder(env)
    result = run_episode(env, planner, worker.policy, worker.demo(demo_path), task, seed, trial, protocol)
    if video:
        env.decision = result.decisions  # not the round in which the policy stopped
        budget = decision_budget(protocol, task)
        title = header(task, result.variation, result.policy, result.env_seed)
        end = outcome_text(result.success, result.decisions, budget, result.failure)
        name = f"{task}_var{result.variation}_seed{seed}_trial{trial}_{'success' if result.success else 'failure'}"
        env.save(Path(video_dir) / f"{name}.mp4", title, end, result.success, budget)
    return asdict(result)
