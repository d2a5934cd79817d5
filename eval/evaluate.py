"""One evaluation run: every missing episode of a policy on its tasks' one-shot demonstrations, in a pool of CPU
workers or in lockstep batches, resumable, then ``results.json`` and a wandb run.

A planning failure or an exception ends that episode as a failure with its reason; the run goes on. Every finished
episode is appended to ``episodes.jsonl`` at once, so a rerun skips it; ``results.json`` is rewritten from that
file. Videos are rendered in the worker pool; a batched run renders them afterwards by re-running each task's first
success and first failure there (on a single physx_cpu env, named by the outcome of that re-run).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import torch
from tqdm import tqdm

from manilong_ms.cache import atomic_write_text
from manilong_ms.demos import load_demo
from manilong_ms.eval.batches import make_batch
from manilong_ms.eval.protocol import Protocol
from manilong_ms.eval.rollout import run_batch
from manilong_ms.eval.run_folder import check_policy, claim_folder, episode_log, finished, merge_rank_logs
from manilong_ms.eval.summary import log_to_wandb, summarize
from manilong_ms.eval.workers import episode_job, episode_runner
from manilong_ms.policy.base import Policy
from manilong_ms.ranks import Ranks, process_group
from manilong_ms.tasks.execution import PlannerPool

_log = logging.getLogger("manilong_ms")

Demos = dict[str, dict[int, Path]]
"""task -> variation -> its one demonstration (``run_folder.one_shot_demos``)"""


@dataclass(frozen=True)
class EvalRun:
    """What one evaluation run is: a policy (its name, how to build it, the configuration ``results.json`` records),
    the demonstrations it imitates, its run folder and protocol, and how its episodes are run."""

    policy: str
    make_policy: Callable[[], Policy]
    demos: Demos
    out: Path
    protocol: Protocol = Protocol()
    config: dict = field(default_factory=dict)
    workers: int = 1
    """single-env worker processes (0: this process); with ``num_envs``: motion-planner processes"""
    num_envs: int = 0
    """> 0: batches of that many episodes in lockstep"""
    backend: Literal["auto", "cuda", "cpu"] = "auto"
    """of the batches: 'cuda' (one physx_cuda env), 'cpu' (single-env processes), 'auto' (cuda when present)"""
    wandb_mode: Literal["offline", "online", "disabled"] = "offline"
    arguments: dict | None = None
    """the command's (``EvalConfig.as_json``), stored in ``out/run.json``"""


def evaluate_policy(run: EvalRun) -> dict:
    """Runs every missing episode of ``run``, writes ``out/results.json`` and logs the per-task success, a table and
    the videos to wandb; returns the results.

    Under ``torchrun`` each rank runs its share of the protocol's episodes (``Ranks.share`` of the whole list, so a
    rerun gives every rank the same share and resumes it), on its own CUDA device where there is one, into its own
    log; rank 0 then merges the logs and writes the one ``results.json``, which every rank returns."""
    with process_group() as ranks:
        return _evaluate(run, ranks)


def _evaluate(run: EvalRun, ranks: Ranks) -> dict:
    protocol, out = run.protocol, run.out
    policy = check_policy(
        run.make_policy, [path for by_var in run.demos.values() for path in list(by_var.values())[:1]]
    )
    ranks.on_main(
        lambda: claim_folder(out, dict(policy=run.policy, config=run.config, budget=protocol.budget), run.arguments)
    )
    done = finished(out)
    videos = str(out / "videos")
    every = [
        (
            (task, v, s, t),
            (task, str(path), s, t, protocol, videos if s == 0 and t < protocol.videos and v == min(by_var) else None),
        )
        for task, by_var in run.demos.items()
        for v, path in sorted(by_var.items())
        for s in range(protocol.seeds)
        for t in range(protocol.trials)
    ]
    share = ranks.share(every)
    jobs = [job for key, job in share if key not in done]
    desc = f"eval {run.policy}" if ranks.world == 1 else f"eval {run.policy} (rank {ranks.rank}/{ranks.world})"
    if ranks.world > 1:
        _log.info("rank %d of %d: %d of its %d episodes to run", ranks.rank, ranks.world, len(jobs), len(share))
    runner = episode_runner(run.make_policy, run.workers, policy, ranks.local_world, _visible_gpu(ranks))
    with runner as run_jobs:  # batched: workers only for videos
        with open(episode_log(out, ranks), "a") as log:

            def write(row: dict) -> None:
                log.write(json.dumps(row) + "\n")
                log.flush()

            if run.num_envs > 0:
                _run_batched(run, jobs, write, desc, ranks.cuda_device())
                jobs = []
            for row in run_jobs(episode_job, jobs, desc):
                write(row)
        ranks.barrier()
        if ranks.main:
            merge_rank_logs(out)
            for _ in run_jobs(episode_job, _missing_videos(out, run.demos, protocol)):
                pass

    def results() -> dict:
        summary = summarize(run.policy, list(finished(out).values()), run.demos, protocol, run.config)
        atomic_write_text(out / "results.json", json.dumps(summary, indent=2))
        if run.wandb_mode != "disabled":
            log_to_wandb(summary, out, run.wandb_mode)
        return summary

    return ranks.on_main(results)


def _visible_gpu(ranks: Ranks) -> str | None:
    """What this rank's worker processes set ``CUDA_VISIBLE_DEVICES`` to (so they render on the rank's device, not
    all on the first), or None without CUDA or with one rank."""
    device = ranks.cuda_device()
    if device is None or ranks.world == 1:
        return None
    listed = os.environ.get("CUDA_VISIBLE_DEVICES")
    return listed.split(",")[device] if listed else str(device)


def _missing_videos(out: Path, demos: Demos, protocol: Protocol) -> list[tuple]:
    """Jobs that re-run (seeds reproduce) each task's first success and first failure with a video, where
    ``out/videos`` has none of that outcome for the task yet."""
    if protocol.videos <= 0:
        return []
    rows = sorted(finished(out).values(), key=lambda r: (r.get("variation") or 0, r["seed"], r["trial"]))
    jobs = []
    for task, by_var in demos.items():
        shown = {p.stem.rsplit("_", 1)[1] for p in (out / "videos").glob(f"{task}_var*.mp4")}
        for outcome in ("success", "failure"):
            first = next(
                (
                    r
                    for r in rows
                    if r["task"] == task and r.get("variation") in by_var and r["success"] == (outcome == "success")
                ),
                None,
            )
            if outcome not in shown and first is not None:
                path = str(by_var[first["variation"]])
                jobs.append((task, path, first["seed"], first["trial"], protocol, str(out / "videos")))
    return jobs


def _run_batched(run: EvalRun, jobs: list[tuple], write: Callable[[dict], None], desc: str, device: int | None) -> None:
    """The jobs of each (task, demonstration) in batches of ``run.num_envs`` episodes (on CUDA device ``device``
    with the cuda backend)."""
    backend = run.backend
    if backend == "auto":
        backend = "cuda" if torch.cuda.is_available() else "cpu"
    groups: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for task, path, s, t, *_ in jobs:
        groups.setdefault((task, path), []).append((s, t))
    policies = [run.make_policy() for _ in range(run.num_envs)]
    with tqdm(total=len(jobs), desc=f"{desc} ({backend}, {run.num_envs} envs)") as bar:
        for task in dict.fromkeys(task for task, _ in groups):
            batch = make_batch(task, run.num_envs, backend, device)
            planners = PlannerPool(batch.planner_arguments(), run.workers)
            try:
                for (of, path), episodes in groups.items():
                    if of != task:
                        continue
                    demo = load_demo(Path(path))
                    for i in range(0, len(episodes), run.num_envs):
                        chunk = episodes[i : i + run.num_envs]
                        for result in run_batch(batch, planners, policies, demo, task, chunk, run.protocol):
                            write(asdict(result))
                        bar.update(len(chunk))
            finally:
                planners.close()
                batch.close()
