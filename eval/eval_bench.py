"""``manilong bench eval``: where an evaluation's time goes, per policy and pose estimator."""

from __future__ import annotations

import itertools
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import torch

from manilong_ms.cache import atomic_write_text
from manilong_ms.datasets import Job, Plan, evaluated_tasks, generate
from manilong_ms.eval.config import Suite
from manilong_ms.eval.evaluate import EvalRun, evaluate_policy
from manilong_ms.eval.protocol import Protocol
from manilong_ms.eval.run_folder import one_shot_demos
from manilong_ms.policy import DEFAULT_ESTIMATOR, POLICIES, Estimator, PolicyOptions, policy_factory
from manilong_ms.usage import AtLeast, Exists, Output, Task


@dataclass
class EvalBench:
    """Seconds per decision of each policy, split into the policy's act (perception: routing, matching,
    Procrustes), point-cloud capture, planning and simulation, and episodes per minute: of the CPU worker pool
    (WORKERS single-env processes, EPISODES new layouts) and, when CUDA is present, of lockstep batches of each
    of NUM_ENVS episodes on physx_cuda (WORKERS planner processes); each task imitates one demonstration
    (DATA/<task>/oneshot/episode_000000.h5, or one recorded into a temporary folder). With several tasks (a
    suite), also each policy's projected wall time of the full protocol on them."""

    task: Annotated[str, Task()] = "ManiLong-StackBlocks-v1"
    """the task whose one demonstration the policies imitate"""
    suite: Suite | None = None
    """the tasks a suite evaluates instead of TASK ('all': the 30; see ``manilong eval --suite``)"""
    data: Annotated[Path | None, Exists("dir")] = None
    """dataset folder holding DATA/<task>/oneshot/episode_000000.h5 (default: record one into a temporary folder)"""
    policies: tuple[Literal[POLICIES], ...] = POLICIES
    """policies to time"""
    episodes: Annotated[int, AtLeast(1)] = 2
    """episodes of the CPU pool per policy"""
    workers: Annotated[int, AtLeast(0)] = 1
    """single-env worker processes (0: this process; CUDA batches: motion-planner processes)"""
    num_envs: Annotated[tuple[int, ...], AtLeast(1)] = (16, 64, 256)
    """lockstep batch sizes timed on physx_cuda (only with CUDA)"""
    budget: Annotated[int, AtLeast(0)] = 0
    """decisions per episode (0: the task's)"""
    matcher: tuple[Estimator, ...] = (DEFAULT_ESTIMATOR,)
    """ManiLong-Shot's pose estimators (see ``manilong eval --matcher``), each timed in this run as its own row
    (the other policies have none)"""
    json: bool = False
    """print the report as JSON"""
    out: Annotated[Path | None, Output("file")] = None
    """also write the report there (JSON), rewritten after every row, so that an interrupted bench keeps its rows"""

    def run(self) -> dict:
        rows = []
        setups = [("cpu", 0, self.episodes)]
        if torch.cuda.is_available():
            setups += [("cuda", n, n) for n in self.num_envs]
        tasks = evaluated_tasks(self.suite) if self.suite else [self.task]
        with tempfile.TemporaryDirectory() as tmp:
            data = Path(self.data) if self.data else Path(tmp)
            missing = [t for t in tasks if not (data / t / "oneshot" / "episode_000000.h5").exists()]
            if missing:
                generate(Plan([Job(t, "oneshot", 1) for t in missing]), data, workers=max(1, self.workers))
            runs = [(p, m) for p in self.policies for m in (self.matcher if p == "manilong" else (None,))]
            for task, (policy, matcher), (device, num_envs, episodes) in itertools.product(tasks, runs, setups):
                start = time.perf_counter()
                options = PolicyOptions(estimator=matcher) if matcher else PolicyOptions()
                run = EvalRun(
                    policy,
                    policy_factory(policy, options),
                    {task: one_shot_demos(data, task)},
                    Path(tmp) / f"{task}-{policy}-{matcher}-{device}-{num_envs}",
                    Protocol(seeds=1, trials=episodes, budget=self.budget),
                    workers=self.workers,
                    num_envs=num_envs,
                    backend=device,
                    wandb_mode="disabled",
                )
                results = evaluate_policy(run)
                minutes = (time.perf_counter() - start) / 60
                row = results["tasks"][task]
                rows.append(
                    dict(
                        task=task,
                        policy=policy,
                        matcher=matcher,
                        device=device,
                        workers=self.workers,
                        num_envs=num_envs,
                        episodes=row["episodes"],
                        episodes_per_minute=row["episodes"] / minutes,
                        seconds_per_episode=row["seconds_per_episode"],
                        seconds_per_decision=row["seconds_per_decision"],
                        perception_per_decision=row["perception_per_decision"],
                        success_mean=row["success_mean"],
                    )
                )
                if self.out:
                    atomic_write_text(Path(self.out), json.dumps(self._report(tasks, rows), indent=2))
        report = self._report(tasks, rows)
        if self.json:
            print(json.dumps(report, indent=2))
        else:
            for r in rows:
                parts = _seconds((r["seconds_per_decision"] or {}) | (r["perception_per_decision"] or {}))
                print(
                    f"{r['task']:40s} {_name(r):22s} {r['device']:4s} x{r['num_envs']:<3d} "
                    f"{r['episodes_per_minute']:6.2f} episodes/min  s/decision: {parts}"
                )
            for p in report.get("projection", []):
                parts = _seconds(p["seconds_per_decision"])
                print(
                    f"projected full protocol, {p['name']} {p['device']} x{p['num_envs']}: {p['episodes']} episodes "
                    f"in {p['hours']:.1f} h on {p['workers']} worker(s), {p['serial_hours']:.1f} h on one "
                    f"({p['episodes_per_minute']:.2f} episodes/min over the tasks; s/decision, mean over the tasks: "
                    f"{parts})"
                )
            if "cuda" in report:
                print(report["cuda"])
        return report

    def _report(self, tasks: list[str], rows: list[dict]) -> dict:
        report = dict(tasks=tasks, rows=rows)
        if len(tasks) > 1:
            report["projection"] = projection(rows, Protocol(), self.workers)
        if not torch.cuda.is_available():
            report["cuda"] = "skipped: no CUDA device (the batched physx_cuda rows need one)"
        return report


def _seconds(split: dict[str, float]) -> str:
    return "  ".join(f"{k} {v:.3f}" for k, v in split.items())


def _name(row: dict) -> str:
    return row["policy"] + (f"-{row['matcher']}" if row["matcher"] else "")


def projection(rows: list[dict], protocol: Protocol, workers: int) -> list[dict]:
    """Each policy's (and setup's) wall time for ``protocol`` on the tasks of ``rows``: on the CPU pool, every
    task's episodes at its measured seconds per episode, one after another (``serial_hours``) and ``workers`` at
    once (``hours``; the workers' start-up left out, and their cores assumed free); in CUDA batches, at the batch's
    measured episodes per minute. ``seconds_per_decision``: each part's mean over the tasks."""
    per_task = protocol.seeds * protocol.trials
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((_name(r), r["device"], r["num_envs"]), []).append(r)
    out = []
    for (name, device, num_envs), group in groups.items():
        if device == "cpu":
            serial = sum(per_task * r["seconds_per_episode"] for r in group) / 60
            minutes = serial / max(workers, 1)
        else:
            minutes = serial = sum(per_task / r["episodes_per_minute"] for r in group)
        episodes = per_task * len(group)
        parts = [r["seconds_per_decision"] or {} for r in group]
        split = {k: sum(p.get(k, 0.0) for p in parts) / len(parts) for k in dict.fromkeys(k for p in parts for k in p)}
        out.append(
            dict(
                name=name,
                device=device,
                num_envs=num_envs,
                workers=max(workers, 1),
                tasks=len(group),
                episodes=episodes,
                hours=minutes / 60,
                serial_hours=serial / 60,
                seconds_per_decision=split,
                episodes_per_minute=episodes / minutes,
            )
        )
    return out
