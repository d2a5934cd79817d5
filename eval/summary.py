"""A run's ``results.json`` from its episodes (per task: success mean and std over the seeds, per variation,
interactions, planning failures, where the time went), and its wandb run."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import mani_skill
import numpy as np
import torch

import manilong_ms
from manilong_ms.eval.protocol import TIMING, Protocol
from manilong_ms.policy import PRIVILEGED
from manilong_ms.policy.base import DEFAULT_ESTIMATOR, DEFAULT_REGIONS
from manilong_ms.tasks.registry import get_task
from manilong_ms.tracking import wandb_run


def summary_of(tasks: dict[str, dict]) -> dict:
    """The summary of a run's per-task records: SH, LH and per-level means of the success means, and episodes."""

    def mean_of(keep) -> float | None:
        vals = [t["success_mean"] for t in tasks.values() if keep(t) and t["success_mean"] is not None]
        return float(np.mean(vals)) if vals else None

    levels = sorted({t["level"] for t in tasks.values()})
    return dict(
        sh_mean=mean_of(lambda t: t["level"] == "SH"),
        lh_mean=mean_of(lambda t: t["level"].startswith("LH")),
        levels={lv: mean_of(lambda t, lv=lv: t["level"] == lv) for lv in levels},
        episodes=sum(t["episodes"] for t in tasks.values()),
    )


def run_label(results: dict) -> str:
    """The policy's name, with ManiLong-Shot's ablation flags, and "(privileged)" for the oracle."""
    name, config = results["policy"], results.get("config", {})
    if name == "manilong":
        name += "-no-positioning" * (config.get("positioning") is False) + "-vlm" * (config.get("decompose") == "vlm")
        matcher = config.get("matcher", DEFAULT_ESTIMATOR)
        if matcher != DEFAULT_ESTIMATOR:
            name += f"-{matcher}"
        name += "-no-relative-moves" * (config.get("relative_moves") is False)
        regions = config.get("regions", DEFAULT_REGIONS)
        if regions != DEFAULT_REGIONS:
            name += f"-{regions}-regions"
    return f"{name} (privileged)" if results.get("privileged") else name


def log_to_wandb(results: dict, out: Path, mode: str, project: str = "manilong-ms") -> None:
    """One wandb run per evaluation folder: per-task success, the results table, the episode videos."""
    import wandb  # lazily: wandb takes seconds to import and only a logged run needs it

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
