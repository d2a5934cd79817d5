"""Paper-style report over evaluation runs: a markdown table (success mean +- std over seeds per task, averages,
average rank), the paper's reported numbers beside ours where the task matches, and a bar plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from manilong_ms.cache import atomic_write_text

PAPER = {
    "ManiLong-CloseJar-v1": 96.8,
    "ManiLong-MeatOffGrill-v1": 100.0,
    "ManiLong-OpenDrawer-v1": 100.0,
    "ManiLong-TakeItemOutOfDrawer-v1": 76.0,
    "ManiLong-PutItemInDrawer-v1": 65.3,
    "ManiLong-StackBlocks-v1": 8.0,
}
"""ManiLong-Shot's success (%) in the paper (RLBench / CoppeliaSim, a different simulator)"""
PAPER_MEANS = dict(sh_mean=90.4, lh_mean=30.2)


class ReportError(ValueError):
    """A run folder has no readable results.json."""


def load_results(run: Path) -> dict:
    path = Path(run) / "results.json"
    if not path.exists():
        raise ReportError(f"{run} has no results.json (run manilong eval first)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ReportError(f"{path} is not valid JSON: {err}") from err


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


def merge_runs(results: list[dict]) -> list[dict]:
    """Runs of one policy and configuration (say, its SH and its LH tasks evaluated apart) as one column, its
    summary recomputed over all their tasks; the same task in two of them, or two protocols, is an error."""

    def protocol(r: dict) -> dict:
        return {k: r["protocol"].get(k, False) for k in ("seeds", "trials", "budget", "all_variations")}

    merged: dict[str, dict] = {}
    for r in results:
        key = json.dumps([r["policy"], r.get("config", {})], sort_keys=True)
        if key not in merged:
            merged[key] = dict(r, tasks=dict(r["tasks"]))
            continue
        into = merged[key]
        twice = sorted(set(into["tasks"]) & set(r["tasks"]))
        if twice:
            raise ReportError(f"{twice[0]} is in two runs of {_label(r)}: give each task of a policy once")
        if protocol(into) != protocol(r):
            raise ReportError(f"two runs of {_label(r)} differ in protocol: {protocol(into)} / {protocol(r)}")
        into["tasks"].update(r["tasks"])
        if r["simulator"] != into["simulator"]:
            into["simulator"] = f"{into['simulator']} + {r['simulator']}"
    for r in merged.values():
        r["summary"] = summary_of(r["tasks"])
    return list(merged.values())


def _cell(task: dict | None) -> str:
    if not task or task["success_mean"] is None:
        return "-"
    return f"{100 * task['success_mean']:.1f} ± {100 * task['success_std']:.1f}"


def average_ranks(runs: list[dict], tasks: list[str]) -> list[float]:
    """Mean over tasks of each run's rank by success (1 = best, ties share the mean rank)."""
    ranks = np.zeros(len(runs))
    for task in tasks:
        scores = np.array([r["tasks"].get(task, {}).get("success_mean") or 0.0 for r in runs])
        order = (-scores).argsort(kind="stable")
        rank = np.empty(len(runs))
        rank[order] = np.arange(1, len(runs) + 1)
        for value in np.unique(scores):  # ties share their mean rank
            rank[scores == value] = rank[scores == value].mean()
        ranks += rank
    return (ranks / max(len(tasks), 1)).tolist()


def _label(results: dict) -> str:
    """The policy's name, with ManiLong-Shot's ablation flags, and "(privileged)" for the oracle."""
    name, config = results["policy"], results.get("config", {})
    if name == "manilong":
        name += "-no-positioning" * (config.get("positioning") is False) + "-vlm" * (config.get("decompose") == "vlm")
    return f"{name} (privileged)" if results.get("privileged") else name


def _plots(results: list[dict], tasks: list[str], out: Path) -> None:
    """``success.png``: per-task bars with the std over seeds; ``interactions.png``: success against the number of
    interactions a task needs, one line per policy (mean over the tasks of each count)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(4, 1.6 * len(tasks)), 3.2))
    width = 0.8 / len(results)
    for i, r in enumerate(results):
        means = [100 * (r["tasks"].get(t, {}).get("success_mean") or 0) for t in tasks]
        stds = [100 * (r["tasks"].get(t, {}).get("success_std") or 0) for t in tasks]
        ax.bar(np.arange(len(tasks)) + i * width, means, width, yerr=stds, capsize=3, label=_label(r))
    ax.set_xticks(np.arange(len(tasks)) + width * (len(results) - 1) / 2)
    ax.set_xticklabels([t.replace("ManiLong-", "").replace("-v1", "") for t in tasks], rotation=20, fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))  # beside the bars, never over them
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for r in results:
        by_count: dict[int, list[float]] = {}
        for t in tasks:
            row = r["tasks"].get(t)
            if row and row["success_mean"] is not None:
                by_count.setdefault(row["num_interactions"], []).append(100 * row["success_mean"])
        counts = sorted(by_count)
        ax.plot(counts, [np.mean(by_count[c]) for c in counts], "o-", label=_label(r))
    ax.set_xlabel("interactions the task needs")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-5, 105)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "interactions.png", dpi=120)
    plt.close(fig)


def _variation_table(results: list[dict], tasks: list[str], names: list[str]) -> list[str]:
    """Success per task variation (runs with ``--all-variations``); nothing when every run has one per task."""
    from manilong_ms.tasks.registry import get_task

    if all(len(r["tasks"][t].get("per_variation", {})) <= 1 for r in results for t in r["tasks"]):
        return []
    lines = [
        "",
        "Success per task variation (%, each with its own demonstration, all seeds pooled):",
        "",
        "| task | variation | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for task in tasks:
        found = sorted({int(v) for r in results for v in r["tasks"].get(task, {}).get("per_variation", {})})
        labels = get_task(task).info().variation_names
        for v in found:
            cells = []
            for r in results:
                rate = r["tasks"].get(task, {}).get("per_variation", {}).get(str(v))
                cells.append("-" if rate is None else f"{100 * rate:.1f}")
            lines.append(f"| {task} | {v} ({labels[v]}) | " + " | ".join(cells) + " |")
    return lines


def render(runs: list[Path], out: Path) -> str:
    """Writes ``out/report.md``, ``out/success.png`` and ``out/interactions.png`` for the given run folders; returns
    the markdown. Runs of the same policy and configuration are one column (``merge_runs``). Privileged runs (the
    oracle) are labelled so and left out of the average rank."""
    results = merge_runs([load_results(r) for r in runs])
    tasks = sorted({t for r in results for t in r["tasks"]})
    names = [_label(r) for r in results]
    ranked = [r for r in results if not r.get("privileged")]
    shared = [t for t in tasks if all(t in r["tasks"] for r in ranked)]  # a rank needs every ranked run's result
    ranks = iter(average_ranks(ranked, shared))
    rank_cells = ["-" if r.get("privileged") else f"{next(ranks):.2f}" for r in results]
    simulators = sorted({r["simulator"] for r in results})
    lines = [
        "# One-shot evaluation",
        "",
        f"Protocol: {results[0]['protocol']}; simulator: {'; '.join(simulators)}"
        f"{' (runs on different simulators differ by their physics too)' if len(simulators) > 1 else ''}"
        ". Success in %, mean ± std over "
        "seeds. The paper's column is ManiLong-Shot on RLBench (CoppeliaSim), a different simulator and robot. "
        "A privileged policy sees the simulator's ground truth (it measures the execution pipeline's ceiling) and "
        "is not ranked.",
        "",
        "| task | level | " + " | ".join(names) + " | paper (ManiLong-Shot) |",
        "|---|---|" + "---|" * len(names) + "---|",
    ]
    for task in tasks:
        level = next(r["tasks"][task]["level"] for r in results if task in r["tasks"])
        cells = [_cell(r["tasks"].get(task)) for r in results]
        paper = f"{PAPER[task]:.1f}" if task in PAPER else "-"
        lines.append(f"| {task} | {level} | " + " | ".join(cells) + f" | {paper} |")
    for key in ("sh_mean", "lh_mean"):
        vals = [r["summary"][key] for r in results]
        cells = ["-" if v is None else f"{100 * v:.1f}" for v in vals]
        lines.append(f"| **{key.replace('_', ' ')}** | | " + " | ".join(cells) + f" | {PAPER_MEANS[key]:.1f} |")
    for level in sorted({lv for r in results for lv in r["summary"]["levels"]} - {"SH"}):  # SH: the sh mean
        vals = [r["summary"]["levels"].get(level) for r in results]
        cells = ["-" if v is None else f"{100 * v:.1f}" for v in vals]
        lines.append(f"| {level} mean | | " + " | ".join(cells) + " | |")
    rank_label = "average rank" if len(shared) == len(tasks) else f"average rank ({len(shared)} shared tasks)"
    lines.append(f"| **{rank_label}** | | " + " | ".join(rank_cells) + " | |")
    lines += [
        "",
        "Interactions completed per episode (mean; a pick-and-place is 3) of those the task needs, and episodes "
        "ended by a planning failure:",
        "",
        "| task | needs | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for task in tasks:
        needs = next(r["tasks"][task]["num_interactions"] for r in results if task in r["tasks"])
        cells = []
        for r in results:
            row = r["tasks"].get(task)
            cells.append(
                "-" if not row else f"{row['interactions_mean']:.2f} ({row['planner_failures']}/{row['episodes']})"
            )
        lines.append(f"| {task} | {needs} | " + " | ".join(cells) + " |")
    lines += _variation_table(results, tasks, names)
    lines += [
        "",
        "Episodes per run: "
        + ", ".join(f"{n} {r['summary']['episodes']}" for n, r in zip(names, results, strict=True)),
    ]
    out.mkdir(parents=True, exist_ok=True)
    _plots(results, tasks, out)
    lines += ["", "![success per task](success.png)", "", "![success against interactions](interactions.png)", ""]
    text = "\n".join(lines)
    atomic_write_text(out / "report.md", text)
    return text
