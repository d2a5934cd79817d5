"""A run folder: which run it holds (``run.json``), its finished episodes (``episodes.jsonl``, so that a rerun
resumes), and the one-shot demonstrations a run imitates."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from manilong_ms.cache import atomic_write_text
from manilong_ms.datasets import VARIATIONS
from manilong_ms.demos import DemoError, episode_name, load_demo
from manilong_ms.policy.base import Policy
from manilong_ms.ranks import Ranks
from manilong_ms.tasks.registry import get_task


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


def check_policy(make_policy: Callable[[], Policy], demos: list[Path]) -> Policy:
    """The policy built here and reset on each of ``demos``, so that a bad checkpoint, a demonstration the policy
    cannot take or an unreachable VLM is refused (by its own error) before a folder is claimed or a worker
    started."""
    policy = make_policy()
    for path in demos:
        policy.reset(load_demo(path))
    return policy


EPISODES = "episodes.jsonl"


def episode_log(out: Path, ranks: Ranks) -> Path:
    """Where this process appends its finished episodes: ``out/episodes.jsonl``, or under torchrun its rank's own
    ``out/episodes.rank<r>.jsonl`` (``merge_rank_logs`` folds them in)."""
    return out / (EPISODES if ranks.world == 1 else f"episodes.rank{ranks.rank}.jsonl")


def _logs(out: Path) -> list[Path]:
    return [p for p in [out / EPISODES, *sorted(out.glob("episodes.rank*.jsonl"))] if p.exists()]


def finished(out: Path) -> dict[tuple[str, int | None, int, int], dict]:
    """Episodes already in ``out/episodes.jsonl`` and in any rank's log not merged yet, by (task, variation, seed,
    trial)."""
    rows = [json.loads(line) for path in _logs(out) for line in path.read_text().splitlines() if line.strip()]
    return {(r["task"], r.get("variation"), r["seed"], r["trial"]): r for r in rows}


def merge_rank_logs(out: Path) -> None:
    """Folds the ranks' logs into ``out/episodes.jsonl`` (rewritten atomically, each episode once, in its order
    there then rank by rank), then removes them. Run by rank 0 once every rank has finished."""
    ranked = _logs(out)[1:] if (out / EPISODES).exists() else _logs(out)
    if not ranked:
        return
    rows = finished(out).values()
    atomic_write_text(out / EPISODES, "".join(json.dumps(r) + "\n" for r in rows))
    for path in ranked:
        path.unlink()


def one_shot_demos(data: Path, task: str, all_variations: bool = False) -> dict[int, Path]:
    """The demonstrations a task is evaluated with, by variation: ``data/<task>/oneshot/episode_000000.h5``, or
    with ``all_variations`` one per variation from ``data/<task>/variations/``. Raises DemoError naming what is
    missing."""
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
