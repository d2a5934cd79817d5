"""One-shot evaluation: episodes of a policy imitating one demonstration, on new layouts, in a pool of CPU workers.

Protocol (the paper's, configurable): per task ``seeds`` x ``trials`` episodes; episode (s, t) uses the layout seed
``episode_seed("eval", s * trials + t)``, disjoint from the demonstration's (``oneshot`` split) and from the
training data; the demonstration's variation is kept; at most ``budget`` decisions (25 SH, 50 LH). With
``all_variations`` every variation of a task is evaluated with its own demonstration (``variations`` split,
episode v shows variation v), each on the same ``seeds`` x ``trials`` layout seeds, and a seed's rate pools the
variations. Each decision:
observe (point cloud; the segmentation only for the privileged oracle), act, plan to the pose, follow the plan, set
the gripper. Planning takes the collision flag from the action (a linear Cartesian motion when it is off), leaves
what the gripper holds out of the obstacles and, with the gripper open, offers the pose and its half turn about the
approach axis, the one nearest the current orientation first, as the scripted solvers do. A planning failure or
an exception ends that episode as a failure with its reason; the run goes on. Every finished episode is appended
to ``episodes.jsonl`` at once, so a rerun skips it; ``results.json`` is rewritten from that file.
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from tqdm import tqdm

import manilong_ms
from manilong_ms.cache import atomic_write_text
from manilong_ms.policy import DEFAULT_ESTIMATOR, POLICIES, Estimator
from manilong_ms.usage import AtLeast, Exists, Task
from manilong_ms.video import FrameRecorder, header, outcome_text

DEFAULT_BUDGET = {"SH": 25, "LH": 50}
TIMING = ("reset", "observe", "policy", "planning", "execution")
"""parts of an episode's time: env + policy reset, point-cloud capture, the policy's act (perception), motion
planning, following the plans in simulation (and gripper actions)"""


@dataclass(frozen=True)
class Protocol:
    seeds: int = 5
    trials: int = 25
    budget: int = 0
    """decisions per episode (0: 25 for SH tasks, 50 for LH tasks)"""
    videos: int = 0
    """episodes per task (the first trials of seed 0, first variation) also written as mp4 to ``out/videos``; when
    those show no success (or no failure) and the task has one, its first is re-run with a video afterwards"""
    all_variations: bool = False
    """every variation of each task, one demonstration each (else the one demonstration's variation only)"""


def decision_budget(protocol: Protocol, task: str) -> int:
    """The most decisions an episode of ``task`` may take under ``protocol``."""
    from manilong_ms.tasks.registry import get_task

    return protocol.budget or DEFAULT_BUDGET[get_task(task).level[:2]]


@dataclass
class EpisodeResult:
    task: str
    policy: str
    seed: int
    trial: int
    env_seed: int
    success: bool
    decisions: int
    interactions: int
    """physical interactions completed: 3 per object grasped and released again, 2 for one still held"""
    planner_failures: int
    variation: int | None = None
    """the task variation (the demonstration's)"""
    simulator: str = "physx_cpu"
    failure: str = ""
    seconds: float = 0.0
    timing: dict = field(default_factory=lambda: dict.fromkeys(TIMING, 0.0))
    """seconds spent in each part of the loop over the whole episode"""
    perception: dict = field(default_factory=dict)
    """of ``timing['reset']`` and ``timing['policy']``, the seconds of each part of the policy's perception"""
    actions: list[dict] = field(default_factory=list)


def run_episode(env, planner, policy, demo, task: str, seed: int, trial: int, protocol: Protocol) -> EpisodeResult:
    """One evaluation episode on this process's single env and motion planner: a batch of one episode
    (``batched.run_batch``, the one rollout loop); never raises for what happens inside the episode."""
    from manilong_ms.eval.batched import PlannerPool, SceneBatch, run_batch

    batch, planners = SceneBatch(env), PlannerPool(planner=planner)
    (result,) = run_batch(batch, planners, [policy], demo, task, [(seed, trial)], protocol)
    return result


# ------------------------------------------------------------------------------------------------ workers
_WORKER: dict = {}


@contextmanager
def episode_runner(make_policy: Callable[[], object], workers: int, policy=None) -> Iterator[Callable]:
    """``run(fn, jobs, desc=None)``, which yields ``fn(*job)`` of each job as it finishes (with a progress bar
    named ``desc``): in ``workers`` single-env worker processes, each with its own policy from ``make_policy``
    (they start on the first job), or, for 0, one after another in this process (with ``policy`` if given)."""
    if workers == 0:
        _WORKER["policy"] = policy or make_policy()

        def run(fn, jobs, desc=None):
            for job in tqdm(jobs, desc=desc, disable=desc is None):
                yield fn(*job)

        yield run
        return
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(make_policy, max(1, (os.cpu_count() or 1) // workers)),
    )

    def run(fn, jobs, desc=None):
        futures = [pool.submit(fn, *job) for job in jobs]
        for fut in tqdm(as_completed(futures), total=len(futures), desc=desc, disable=desc is None):
            yield fut.result()

    with pool:
        yield run


def _init_worker(make_policy: Callable[[], object], threads: int) -> None:
    import torch

    import manilong_ms.tasks  # noqa: F401

    torch.set_num_threads(threads)
    _WORKER["policy"] = make_policy()


def _episode_job(task: str, demo_path: str, seed: int, trial: int, protocol: Protocol, video_dir: str | None) -> dict:
    """One episode in a worker; ``video_dir``: where its mp4 goes (None: no video)."""
    from manilong_ms.datasets import env_and_planner
    from manilong_ms.demos import load_demo

    video = video_dir is not None
    env, planner = env_and_planner(task, video=video)
    if video:
        env = FrameRecorder(env)
    key = ("demo", demo_path)
    if key not in _WORKER:
        _WORKER[key] = load_demo(Path(demo_path))
    result = run_episode(env, planner, _WORKER["policy"], _WORKER[key], task, seed, trial, protocol)
    if video:
        env.decision = result.decisions  # not the round in which the policy stopped
        budget = decision_budget(protocol, task)
        title = header(task, result.variation, result.policy, result.env_seed)
        end = outcome_text(result.success, result.decisions, budget, result.failure)
        name = f"{task}_var{result.variation}_seed{seed}_trial{trial}_{'success' if result.success else 'failure'}"
        env.save(Path(video_dir) / f"{name}.mp4", title, end, result.success, budget)
    return asdict(result)


class RunFolderError(ValueError):
    """A run folder holds the episodes of another run."""


def claim_folder(out: Path, identity: dict, arguments: dict | None = None) -> None:
    """Marks ``out`` as the folder of the run ``identity`` (``out/run.json``: policy, configuration, decision
    budget), so that rerunning it resumes; a folder holding another run's episodes is refused, since they would
    be skipped and counted as this run's. ``arguments`` (the command's, verbatim) are stored beside the identity
    as the latest invocation's: they may differ between the invocations of one run (more seeds, other workers).
    (A folder from before ``run.json`` is taken as it is.)"""
    path = out / "run.json"
    identity = json.loads(json.dumps(identity))  # as stored: tuples are lists
    if path.exists():
        held = json.loads(path.read_text())
        held.pop("arguments", None)
        if held != identity:
            raise RunFolderError(
                f"{out} holds the episodes of another run ({json.dumps(held, sort_keys=True)}), not of this one "
                f"({json.dumps(identity, sort_keys=True)}): give another --out"
            )
    out.mkdir(parents=True, exist_ok=True)
    stored = identity if arguments is None else dict(identity, arguments=arguments)
    atomic_write_text(path, json.dumps(stored, indent=2, sort_keys=True))


def check_policy(make_policy: Callable[[], object], demos: list[Path]):
    """The policy built here and reset on each of ``demos``, so that a bad checkpoint, a demonstration the policy
    cannot take or an unreachable VLM is refused (by its own error) before a folder is claimed or a worker
    started."""
    from manilong_ms.demos import load_demo

    policy = make_policy()
    for path in demos:
        policy.reset(load_demo(path))
    return policy


def finished(out: Path) -> dict[tuple[str, int | None, int, int], dict]:
    """Episodes already in ``out/episodes.jsonl``, by (task, variation, seed, trial)."""
    path = out / "episodes.jsonl"
    if not path.exists():
        return {}
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {(r["task"], r.get("variation"), r["seed"], r["trial"]): r for r in rows}


def one_shot_demos(data: Path, task: str, all_variations: bool = False) -> dict[int, Path]:
    """The demonstrations a task is evaluated with, by variation: ``data/<task>/oneshot/episode_000000.h5``, or
    with ``all_variations`` one per variation from ``data/<task>/variations/``. Raises DemoError naming what is
    missing."""
    from manilong_ms.datasets import VARIATIONS
    from manilong_ms.demos import DemoError, episode_name, load_demo
    from manilong_ms.tasks.registry import get_task

    count = get_task(task).info().num_variations
    split, indices = (VARIATIONS, range(count)) if all_variations else ("oneshot", range(1))
    paths = [data / task / split / f"{episode_name(k)}.h5" for k in indices]
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise DemoError(
            f"{task}: {len(missing)} one-shot demonstration(s) missing, e.g. {missing[0]} "
            f"(manilong generate --task {task} --split {split})"
        )
    demos = {}
    for k, path in zip(indices, paths, strict=True):
        variation = load_demo(path).reset_options.get("variation")
        if variation is None:
            raise DemoError(f"{path} does not record its task variation (an older demo): regenerate it")
        if all_variations and variation != k:
            raise DemoError(f"{path} shows variation {variation}, not {k}: not a {VARIATIONS} split episode")
        demos[variation] = path
    return demos


def evaluate_policy(
    policy_name: str,
    make_policy: Callable[[], object],
    demos: dict[str, dict[int, Path]],
    out: Path,
    protocol: Protocol = Protocol(),
    workers: int = 1,
    config: dict | None = None,
    wandb_mode: str = "offline",
    num_envs: int = 0,
    backend: str = "auto",
    arguments: dict | None = None,
) -> dict:
    """Runs every missing episode of ``demos`` (task -> variation -> its one demonstration, see
    ``one_shot_demos``), writes ``out/results.json`` and logs the per-task success, a table and the videos to wandb
    (``wandb_mode``: offline, online or disabled). ``num_envs`` > 0: batches of that many episodes in lockstep
    (``manilong_ms.eval.batched``; ``backend`` cuda: one physx_cuda env, cpu: single-env processes, auto: cuda
    when present) with ``workers`` planner processes; else a pool of ``workers`` single-env processes. ``arguments``
    (the command's, ``EvalConfig.as_json``) are stored in ``out/run.json``. Videos are
    rendered in that pool; a batched run renders them afterwards by re-running each task's first success and
    first failure there (on a single physx_cpu env, named by the outcome of that re-run)."""
    policy = check_policy(make_policy, [path for by_var in demos.values() for path in list(by_var.values())[:1]])
    claim_folder(out, dict(policy=policy_name, config=config or {}, budget=protocol.budget), arguments)
    done = finished(out)
    videos = str(out / "videos")
    jobs = [
        (task, str(path), s, t, protocol, videos if s == 0 and t < protocol.videos and v == min(by_var) else None)
        for task, by_var in demos.items()
        for v, path in sorted(by_var.items())
        for s in range(protocol.seeds)
        for t in range(protocol.trials)
        if (task, v, s, t) not in done
    ]
    with open(out / "episodes.jsonl", "a") as log:

        def write(row: dict) -> None:
            log.write(json.dumps(row) + "\n")
            log.flush()

        if num_envs > 0:
            import torch

            if backend == "auto":
                backend = "cuda" if torch.cuda.is_available() else "cpu"
            _run_batched(policy_name, make_policy, jobs, protocol, num_envs, workers, backend, write)
            jobs = []
        with episode_runner(make_policy, workers, policy) as run:  # a batched run starts workers only for videos
            for row in run(_episode_job, jobs, f"eval {policy_name}"):
                write(row)
            for _ in run(_episode_job, _missing_videos(out, demos, protocol)):
                pass
    results = summarize(policy_name, list(finished(out).values()), demos, protocol, config or {})
    atomic_write_text(out / "results.json", json.dumps(results, indent=2))
    if wandb_mode != "disabled":
        log_to_wandb(results, out, wandb_mode)
    return results


def _missing_videos(out: Path, demos: dict[str, dict[int, Path]], protocol: Protocol) -> list[tuple]:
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


def _run_batched(policy_name, make_policy, jobs, protocol, num_envs, workers, backend, write) -> None:
    """The jobs of each (task, demonstration) in batches of ``num_envs`` episodes (see ``evaluate_policy``)."""
    from manilong_ms.demos import load_demo
    from manilong_ms.eval.batched import PlannerPool, make_batch, run_batch

    groups: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for task, path, s, t, *_ in jobs:
        groups.setdefault((task, path), []).append((s, t))
    policies = [make_policy() for _ in range(num_envs)]
    with tqdm(total=len(jobs), desc=f"eval {policy_name} ({backend}, {num_envs} envs)") as bar:
        for task in dict.fromkeys(task for task, _ in groups):
            batch = make_batch(task, num_envs, backend)
            planners = PlannerPool(batch.planner_arguments(), workers)
            try:
                for (of, path), episodes in groups.items():
                    if of != task:
                        continue
                    demo = load_demo(Path(path))
                    for i in range(0, len(episodes), num_envs):
                        chunk = episodes[i : i + num_envs]
                        for result in run_batch(batch, planners, policies, demo, task, chunk, protocol):
                            write(asdict(result))
                        bar.update(len(chunk))
            finally:
                planners.close()
                batch.close()


def log_to_wandb(results: dict, out: Path, mode: str, project: str = "manilong-ms") -> None:
    """One wandb run per evaluation folder: per-task success, the results table, the episode videos."""
    import wandb

    from manilong_ms.tracking import wandb_run

    run = wandb_run(
        project=project,
        mode=mode,
        dir=str(out),
        name=f"eval-{results['policy']}",
        job_type="eval",
        config=dict(protocol=results["protocol"], **results["config"]),
    )
    rows = [[t, r["level"], r["success_mean"], r["success_std"], r["episodes"]] for t, r in results["tasks"].items()]
    run.log(
        {f"success/{t}": r["success_mean"] for t, r in results["tasks"].items()}
        | dict(results=wandb.Table(columns=["task", "level", "success_mean", "success_std", "episodes"], data=rows))
        | {f"video/{v.stem}": wandb.Video(str(v), format="mp4") for v in sorted((out / "videos").glob("*.mp4"))}
    )
    run.summary.update({k: v for k, v in results["summary"].items() if not isinstance(v, dict)})
    run.finish()


def summarize(
    policy: str, rows: list[dict], demos: dict[str, dict[int, Path]], protocol: Protocol, config: dict
) -> dict:
    """The ``results.json`` document from per-episode rows."""
    import mani_skill
    import torch

    from manilong_ms.eval.report import summary_of
    from manilong_ms.policy import PRIVILEGED
    from manilong_ms.tasks.registry import get_task

    tasks, kept = {}, []
    for task in sorted(demos):
        mine = [  # this protocol's episodes: a folder may also hold those of a larger or another variation's run
            r
            for r in rows
            if r["task"] == task
            and r.get("variation") in demos[task]
            and r["seed"] < protocol.seeds
            and r["trial"] < protocol.trials
        ]
        kept += mine

        def rates(key: str, values, mine=mine) -> dict:
            """Success rate of the episodes with each of ``values`` of ``key`` (those that have any)."""
            groups = {v: [r["success"] for r in mine if r.get(key) == v] for v in values}
            return {v: float(np.mean(oks)) for v, oks in groups.items() if oks}

        per_seed = list(rates("seed", range(protocol.seeds)).values())
        per_variation = {str(v): rate for v, rate in rates("variation", sorted(demos[task])).items()}
        info = get_task(task).info()
        decisions = sum(r["decisions"] for r in mine)
        tasks[task] = dict(
            level=info.level,
            num_interactions=info.num_interactions,
            episodes=len(mine),
            success_mean=float(np.mean(per_seed)) if per_seed else None,
            success_std=float(np.std(per_seed)) if per_seed else None,
            per_seed=per_seed,
            per_variation=per_variation,
            interactions_mean=float(np.mean([min(r["interactions"], info.num_interactions) for r in mine]))
            if mine
            else None,
            planner_failures=int(sum(r["planner_failures"] for r in mine)),
            seconds_per_decision={
                part: sum(r["timing"][part] for r in mine) / decisions for part in TIMING if part != "reset"
            }
            if decisions
            else None,
            perception_per_decision={  # the IN_RESET parts run once per episode: their share of each decision
                part: sum(r.get("perception", {}).get(part, 0.0) for r in mine) / decisions
                for part in sorted({p for r in mine for p in r.get("perception", {})})
            }
            if decisions
            else None,
            seconds_per_episode=float(np.mean([r["seconds"] for r in mine])) if mine else None,
            failures=sorted({r["failure"].split(":")[0] for r in mine if r["failure"]}),
            demos={str(v): str(p) for v, p in sorted(demos[task].items())},
        )

    return dict(
        policy=policy,
        privileged=policy in PRIVILEGED,
        protocol=asdict(protocol),
        config=config,
        versions=dict(manilong_ms=manilong_ms.__version__, mani_skill=mani_skill.__version__, torch=torch.__version__),
        simulator="ManiSkill3 / SAPIEN " + " + ".join(sorted({r.get("simulator", "physx_cpu") for r in kept})),
        tasks=tasks,
        summary=summary_of(tasks),
    )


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
        import tempfile

        import torch

        from manilong_ms.cli import generate
        from manilong_ms.policy import PolicyOptions, policy_factory

        rows = []
        setups = [("cpu", 0, self.episodes)]
        if torch.cuda.is_available():
            setups += [("cuda", n, n) for n in self.num_envs]
        with tempfile.TemporaryDirectory() as tmp:
            data = Path(self.data) if self.data else Path(tmp)
            if not (data / self.task / "oneshot" / "episode_000000.h5").exists():
                generate(self.task, num_demos=1, split="oneshot", out=data)
            demos = {self.task: one_shot_demos(data, self.task)}
            runs = [(p, m) for p in self.policies for m in (self.matcher if p == "manilong" else (None,))]
            for (policy, matcher), (device, num_envs, episodes) in itertools.product(runs, setups):
                start = time.perf_counter()
                options = PolicyOptions(estimator=matcher) if matcher else PolicyOptions()
                results = evaluate_policy(
                    policy,
                    policy_factory(policy, options),
                    demos,
                    Path(tmp) / f"{policy}-{matcher}-{device}-{num_envs}",
                    Protocol(seeds=1, trials=episodes, budget=self.budget),
                    self.workers,
                    wandb_mode="disabled",
                    num_envs=num_envs,
                    backend=device,
                )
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
