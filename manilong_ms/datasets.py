"""Demonstration datasets: splits and seeds, parallel generation, the manifest, and its check.

Layout of a dataset folder::

    DIR/manifest.json
    DIR/<task id>/<split>/episode_<index>.h5|.json     (see ``manilong_ms.demos``)

Splits are disjoint by construction: episode ``k`` of split ``s`` uses seed ``SPLIT_OFFSETS[s] + k``; when the
solver fails on it, attempt ``a`` uses that plus ``a * ATTEMPT_STRIDE`` (so episode k of a task always gets
the same seed, and failed attempts are recorded). ``eval`` seeds are listed in the manifest, never generated.
Episode ``k`` of the ``variations`` split is recorded with the task variation ``k`` (``reset_options``); the other
splits take the variation the seed samples.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np
import torch
from tqdm import tqdm

import manilong_ms
from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.cache import atomic_write_text
from manilong_ms.demos import DemoError, episode_name, finished_episodes, load_demo, make_demo_env, record_episode
from manilong_ms.pools import spawn_pool
from manilong_ms.ranks import Ranks, process_group
from manilong_ms.tasks.registry import get_task, suite_tasks

SPLIT_OFFSETS = {"train": 0, "oneshot": 10_000_000, "eval": 20_000_000, "variations": 30_000_000}
VARIATIONS = "variations"
"""the split whose episode ``k`` is the one-shot demonstration of the task's variation ``k``"""
ATTEMPT_STRIDE = 1_000_000
MAX_ATTEMPTS = 5
MANIFEST = "manifest.json"
FORMAT = "manilong-ms demos v1"

TRAIN_DEMOS = 100  # the paper's count per short-horizon training task
EVAL_EPISODES = 100


def reset_options(split: str, index: int) -> dict:
    """The reset options of episode ``index`` of ``split``: the variation, for the ``variations`` split."""
    return {"variation": index} if split == VARIATIONS else {}


def episode_seed(split: str, index: int, attempt: int = 0) -> int:
    """The seed of attempt ``attempt`` at episode ``index`` of ``split``."""
    if split not in SPLIT_OFFSETS:
        raise ValueError(f"unknown split {split!r}; splits are {', '.join(SPLIT_OFFSETS)}")
    if not 0 <= index < ATTEMPT_STRIDE or not 0 <= attempt < MAX_ATTEMPTS:
        raise ValueError(f"episode index {index} / attempt {attempt} out of range")
    return SPLIT_OFFSETS[split] + attempt * ATTEMPT_STRIDE + index


@dataclass(frozen=True)
class Job:
    """Episodes ``range(num_episodes)`` of one task and split."""

    task: str
    split: str
    num_episodes: int


@dataclass
class Plan:
    """What a dataset holds: generation jobs, and evaluation seeds per task."""

    jobs: list[Job]
    eval_episodes: dict[str, int] = field(default_factory=dict)


def evaluated_tasks(suite: str) -> list[str]:
    """The tasks a suite evaluates one-shot: every task of it, except that the vertical slice evaluates only its
    long-horizon tasks (its short-horizon tasks are what the networks train on)."""

    tasks = suite_tasks(suite)
    return [t for t in tasks if get_task(t).level != "SH"] if suite == "slice" else tasks


def suite_plan(
    suite: str, train_demos: int = TRAIN_DEMOS, eval_episodes: int = EVAL_EPISODES, all_variations: bool = False
) -> Plan:
    """A suite's dataset: training demos of its short-horizon tasks, one one-shot demo of each task it evaluates
    (``evaluated_tasks``) and their evaluation seeds; with ``all_variations`` also one demo of every variation of
    each evaluated task (the ``variations`` split, what ``manilong eval --all-variations`` imitates)."""

    train = [Job(t, "train", train_demos) for t in suite_tasks(suite) if get_task(t).level == "SH"]
    evaluated = evaluated_tasks(suite)
    jobs = train + [Job(t, "oneshot", 1) for t in evaluated]
    if all_variations:
        jobs += [Job(t, VARIATIONS, get_task(t).info().num_variations) for t in evaluated]
    return Plan(jobs, {t: eval_episodes for t in evaluated})


# ---------------------------------------------------------------------------------------------- generation
_ENVS: dict = {}


def env_and_planner(task: str, video: bool):
    """This process's CPU env (joint-position control) and motion planner for ``task``, built once."""

    key = (task, video)
    if key not in _ENVS:
        env = make_demo_env(task, render_video=video)
        env.reset(seed=0)
        _ENVS[key] = (env, MotionPlanner.for_env(env))
    return _ENVS[key]


def generate_episode(task: str, split: str, out_dir: str, index: int, point_clouds: bool, video: bool) -> dict:
    """Records episode ``index`` (trying its attempt seeds in order); runs in a worker process."""

    env, planner = env_and_planner(task, video)
    failures = []
    start = time.perf_counter()
    for attempt in range(MAX_ATTEMPTS):
        seed = episode_seed(split, index, attempt)
        rec = record_episode(
            env,
            Path(out_dir),
            index,
            seed,
            options=reset_options(split, index),
            point_clouds=point_clouds,
            video=video,
            planner=planner,
        )
        if rec.success:
            return dict(
                task=task,
                split=split,
                index=index,
                seed=seed,
                attempts=attempt + 1,
                steps=rec.steps,
                seconds=time.perf_counter() - start,
                failed_seeds=failures,
                ok=True,
            )
        failures.append(dict(seed=seed, reason=rec.failure or "goal not reached"))
    return dict(
        task=task,
        split=split,
        index=index,
        seed=None,
        attempts=MAX_ATTEMPTS,
        seconds=time.perf_counter() - start,
        failed_seeds=failures,
        ok=False,
    )


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one env per process: no thread oversubscription

    torch.set_num_threads(1)


def generate(plan: Plan, out: Path, workers: int = 1, point_clouds: bool = True, video: bool = False) -> dict:
    """Generates every missing episode of ``plan`` into ``out`` and (re)writes the manifest. Resumable:
    finished episodes (their .json exists) are skipped. Returns the manifest.

    Under ``torchrun`` each rank records its share of the plan's episodes (``Ranks.share``, fixed by the plan, so a
    rerun resumes every share) with ``workers`` processes of its own; rank 0 writes the manifest from every rank's
    results."""
    with process_group() as ranks:
        return _generate(plan, Path(out), workers, point_clouds, video, ranks)


def _generate(plan: Plan, out: Path, workers: int, point_clouds: bool, video: bool, ranks: Ranks) -> dict:
    for job in plan.jobs:
        get_task(job.task)
    every = []
    for job in plan.jobs:
        split_dir = out / job.task / job.split
        split_dir.mkdir(parents=True, exist_ok=True)
        every += [(job.task, job.split, str(split_dir), k) for k in range(job.num_episodes)]
    share = ranks.share(every)
    done = {d: finished_episodes(Path(d)) for d in dict.fromkeys(d for _, _, d, _ in share)}
    todo = [(task, split, d, k) for task, split, d, k in share if k not in done[d]]
    results: dict = {}
    start = time.perf_counter()
    desc = "generate" if ranks.world == 1 else f"generate (rank {ranks.rank}/{ranks.world})"
    bar = tqdm(total=len(share), initial=len(share) - len(todo), desc=desc, unit="demo", file=sys.stderr)
    args = [(task, split, d, k, point_clouds, video) for task, split, d, k in todo]
    if workers <= 1:
        for a in args:
            _collect(results, generate_episode(*a), bar)
    else:
        with spawn_pool(workers, _worker_init) as pool:
            for fut in as_completed([pool.submit(generate_episode, *a) for a in args]):
                _collect(results, fut.result(), bar)
    bar.close()
    everyone = ranks.gather(results)

    def manifest() -> tuple[dict, list[dict]]:
        merged = _previous_results(out)
        for part in everyone:
            merged.update(part)
        return write_manifest(out, plan, merged, point_clouds, time.perf_counter() - start), [
            r for r in merged.values() if not r["ok"]
        ]

    written, missing = ranks.on_main(manifest)
    if missing:
        raise RuntimeError(
            f"{len(missing)} episodes failed on all {MAX_ATTEMPTS} seeds: "
            + ", ".join(f"{r['task']}/{r['split']}#{r['index']}" for r in missing[:5])
        )
    return written


def _collect(results: dict, res: dict, bar) -> None:
    results[(res["task"], res["split"], res["index"])] = res
    bar.update(1)
    if not res["ok"]:
        tqdm.write(f"{res['task']} {res['split']} episode {res['index']}: no seed solved", file=sys.stderr)


def _previous_results(out: Path) -> dict:
    """Per-episode facts from an earlier manifest (attempts, failed seeds), to keep them across resumes."""
    path = out / MANIFEST
    if not path.exists():
        return {}
    old = json.loads(path.read_text())
    return {
        (task, split, ep["index"]): dict(task=task, split=split, ok=True, **ep)
        for task, info in old.get("tasks", {}).items()
        for split, part in info.get("splits", {}).items()
        for ep in part.get("episodes", [])
    }


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_manifest(out: Path, plan: Plan, results: dict, point_clouds: bool, seconds: float) -> dict:
    """Writes ``out/manifest.json`` from the files on disk (sizes, checksums) and the generation results. Splits an
    earlier manifest lists and ``plan`` does not are kept, so datasets can be built up one task at a time."""

    old = json.loads((out / MANIFEST).read_text()) if (out / MANIFEST).exists() else {}
    tasks: dict = old.get("tasks", {})
    for job in plan.jobs:
        split_dir = out / job.task / job.split
        info = tasks.setdefault(job.task, dict(level=get_task(job.task).level, splits={}))
        episodes = []
        for k in sorted(finished_episodes(split_dir)):
            if k >= job.num_episodes:
                continue
            files = {}
            for ext in ("h5", "json"):
                p = split_dir / f"{episode_name(k)}.{ext}"
                files[ext] = dict(path=str(p.relative_to(out)), bytes=p.stat().st_size, sha256=file_sha256(p))
            seed = json.loads((split_dir / f"{episode_name(k)}.json").read_text())["episodes"][0]["episode_seed"]
            res = results.get((job.task, job.split, k), {})
            episodes.append(
                dict(
                    index=k,
                    seed=int(seed),
                    attempts=res.get("attempts", 1),
                    failed_seeds=res.get("failed_seeds", []),
                    steps=res.get("steps"),
                    files=files,
                )
            )
        info["splits"][job.split] = dict(requested=job.num_episodes, episodes=episodes)
    for task, n in plan.eval_episodes.items():
        info = tasks.setdefault(task, dict(level=get_task(task).level, splits={}))
        info["splits"]["eval"] = dict(requested=n, seeds=[episode_seed("eval", k) for k in range(n)])
    episodes = [e for t in tasks.values() for p in t["splits"].values() for e in p.get("episodes", [])]
    now = datetime.now(timezone.utc).isoformat(timespec="seconds")
    manifest = dict(
        format=FORMAT,
        package_version=manilong_ms.__version__,
        created=old.get("created", now),
        updated=now,
        generation_seconds=old.get("generation_seconds", 0.0) + seconds,
        point_clouds=point_clouds,
        split_seed_offsets=SPLIT_OFFSETS,
        attempt_stride=ATTEMPT_STRIDE,
        total_bytes=sum(f["bytes"] for e in episodes for f in e["files"].values()),
        num_episodes=len(episodes),
        tasks=tasks,
    )
    atomic_write_text(out / MANIFEST, json.dumps(manifest, indent=2))
    return manifest


# ------------------------------------------------------------------------------------------------- check
def missing_manifest(out: Path) -> str | None:
    """What is wrong with ``out`` when it has no manifest: an unfinished generation (episodes but no manifest
    yet) or not a dataset at all; None when the manifest is there."""
    out = Path(out)
    if (out / MANIFEST).exists():
        return None
    recorded = sum(len(finished_episodes(d)) for d in out.glob("*/*") if d.is_dir())
    if recorded:
        return (
            f"{out} has no {MANIFEST} yet: its generation is unfinished ({recorded} episodes recorded); rerun the "
            "same manilong generate command to resume it"
        )
    return f"{out} has no {MANIFEST}: not a dataset made by manilong generate"


def check_dataset(out: Path, replay_states: bool = True) -> list[str]:
    """Validates a dataset folder; returns the problems found (empty when it is sound).

    Checks: the manifest parses; every listed file exists with the recorded size and checksum; every episode
    loads (robot state per step, actions, env states); its point clouds are present when the manifest says so;
    the seeds of the splits are disjoint; and (``replay_states``) resetting the task with the episode's seed
    reproduces the recorded initial env state, so the episode can be replayed."""
    out = Path(out)
    path = out / MANIFEST
    if problem := missing_manifest(out):
        return [problem]
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        return [f"{path}: not valid JSON ({err})"]
    problems: list[str] = []
    for task, info in manifest.get("tasks", {}).items():
        split_of: dict[int, str] = {}
        for split, part in info.get("splits", {}).items():
            for s in part.get("seeds", [e["seed"] for e in part.get("episodes", [])]):
                if s in split_of:
                    problems.append(f"{task}: seed {s} is in both the {split_of[s]} and the {split} split")
                split_of[s] = split
            if "episodes" in part and len(part["episodes"]) < part["requested"]:
                problems.append(f"{task}/{split}: {len(part['episodes'])} of {part['requested']} episodes")
            for ep in part.get("episodes", []):
                problems += _check_episode(out, task, ep, manifest.get("point_clouds", True))
        if replay_states:
            problems += _check_initial_states(out, task, info)
    return problems


def _check_episode(out: Path, task: str, ep: dict, point_clouds: bool) -> list[str]:
    problems = []
    for f in ep["files"].values():
        p = out / f["path"]
        if not p.exists():
            return [f"{p}: missing"]
        if p.stat().st_size != f["bytes"]:
            problems.append(f"{p}: size {p.stat().st_size} bytes, manifest says {f['bytes']} (truncated or changed)")
        elif file_sha256(p) != f["sha256"]:
            problems.append(f"{p}: checksum does not match the manifest")
    if problems:
        return problems
    h5 = out / ep["files"]["h5"]["path"]
    try:
        demo = load_demo(h5)
    except DemoError as err:
        return [str(err)]
    T = len(demo.actions)
    if demo.task_id != task or demo.seed != ep["seed"]:
        problems.append(f"{h5}: holds {demo.task_id} seed {demo.seed}, manifest says {task} seed {ep['seed']}")
    for k, v in demo.robot.items():
        if len(v) != (T if k == "gripper_command" else T + 1):
            problems.append(f"{h5}: robot/{k} has {len(v)} rows for {T} actions")
    if point_clouds and not all("xyz" in fr and "seg" in fr for fr in demo.decisions):
        problems.append(f"{h5}: decision frames without point clouds")
    with h5py.File(h5) as f:
        if "env_states" not in f["traj_0"]:
            problems.append(f"{h5}: no env_states (cannot be replayed)")
    return problems


def _check_initial_states(out: Path, task: str, info: dict) -> list[str]:

    episodes = [(split, ep) for split, part in info["splits"].items() for ep in part.get("episodes", [])]
    if not episodes:
        return []
    env = make_demo_env(task)
    problems = []
    try:
        for split, ep in episodes:
            h5 = out / ep["files"]["h5"]["path"]
            if not h5.exists():
                continue
            # rebuilt as the recording was (``solver.run_solver``): a task that draws its objects' shapes when the
            # scene is built (EmptyContainer) keeps the previous episode's after a plain reset
            env.unwrapped.reset(seed=ep["seed"], options=dict(reset_options(split, ep["index"]), reconfigure=True))
            state = env.unwrapped.get_state_dict()
            try:
                with h5py.File(h5) as f:
                    rec = f["traj_0"]["env_states"]
                    for group, objects in state.items():
                        for name, now in objects.items():
                            first = rec[group][name][0]
                            if not np.allclose(now[0].cpu().numpy(), first, atol=1e-4):
                                problems.append(
                                    f"{h5}: reset with seed {ep['seed']} does not give the recorded "
                                    f"initial state of {name}"
                                )
                                break
            except (OSError, KeyError) as err:
                problems.append(f"{h5}: unreadable env states ({err})")
    finally:
        env.close()
    return problems
