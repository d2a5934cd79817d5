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

from manilong_ms.datasets import Job, Plan, generate
from manilong_ms.eval.evaluate import EvalRun, evaluate_policy
from manilong_ms.eval.protocol import Protocol
from manilong_ms.eval.run_folder import one_shot_demos
from manilong_ms.policy import DEFAULT_ESTIMATOR, POLICIES, Estimator, PolicyOptions, policy_factory
from manilong_ms.usage import AtLeast, Exists, Task


@dataclass
class EvalBench:
    """Seconds per decision of each policy, split into the policy's act (perception: routing, matching,
    Procrustes), point-cloud capture, planning and simulation, and episodes per minute: of the CPU worker pool
    (WORKERS single-env processes, EPISODES new layouts) and, when CUDA is present, of lockstep batches of each
    of NUM_ENVS episodes on physx_cuda (WORKERS planner processes); TASK imitates one demonstration
    (DATA/<task>/oneshot/episode_000000.h5, or one recorded into a temporary folder)."""

    task: Annotated[str, Task()] = "ManiLong-StackBlocks-v1"
    """the task whose one demonstration the policies imitate"""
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

    def run(self) -> dict:
        rows = []
        setups = [("cpu", 0, self.episodes)]
        if torch.cuda.is_available():
            setups += [("cuda", n, n) for n in self.num_envs]
        with tempfile.TemporaryDirectory() as tmp:
            data = Path(self.data) if self.data else Path(tmp)
            if not (data / self.task / "oneshot" / "episode_000000.h5").exists():
                generate(Plan([Job(self.task, "oneshot", 1)]), data)
            demos = {self.task: one_shot_demos(data, self.task)}
            runs = [(p, m) for p in self.policies for m in (self.matcher if p == "manilong" else (None,))]
            for (policy, matcher), (device, num_envs, episodes) in itertools.product(runs, setups):
                start = time.perf_counter()
                options = PolicyOptions(estimator=matcher) if matcher else PolicyOptions()
                run = EvalRun(
                    policy,
                    policy_factory(policy, options),
                    demos,
                    Path(tmp) / f"{policy}-{matcher}-{device}-{num_envs}",
                    Protocol(seeds=1, trials=episodes, budget=self.budget),
                    workers=self.workers,
                    num_envs=num_envs,
                    backend=device,
                    wandb_mode="disabled",
                )
                results = evaluate_policy(run)
                minutes = (time.perf_counter() - start) / 60
                row = results["tasks"][self.task]
                rows.append(
                    dict(
                        policy=policy,
                        matcher=matcher,
                        device=device,
                        workers=self.workers,
                        num_envs=num_envs,
                        episodes=row["episodes"],
                        episodes_per_minute=row["episodes"] / minutes,
                        seconds_per_decision=row["seconds_per_decision"],
                        perception_per_decision=row["perception_per_decision"],
                        success_mean=row["success_mean"],
                    )
                )
        report = dict(task=self.task, rows=rows)
        if not torch.cuda.is_available():
            report["cuda"] = "skipped: no CUDA device (the batched physx_cuda rows need one)"
        if self.json:
            print(json.dumps(report, indent=2))
        else:
            for r in rows:
                split = (r["seconds_per_decision"] or {}) | (r["perception_per_decision"] or {})
                parts = "  ".join(f"{k} {v:.3f}" for k, v in split.items())
                name = r["policy"] + (f"-{r['matcher']}" if r["matcher"] else "")
                print(
                    f"{name:22s} {r['device']:4s} x{r['num_envs']:<3d} {r['episodes_per_minute']:6.2f} "
                    f"episodes/min  s/decision: {parts}"
                )
            if "cuda" in report:
                print(report["cuda"])
        return report
