"""Paper-style report over evaluation runs: a markdown table (success mean +- std over seeds per task, averages,
average rank), the paper's reported numbers beside ours where the task matches, the interactions completed, and
plots of both."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from manilong_ms.cache import atomic_write_text
from manilong_ms.eval.protocol import DEFAULT_BUDGET
from manilong_ms.eval.report_plots import plots
from manilong_ms.eval.run_folder import finished
from manilong_ms.eval.summary import run_label, summary_of
from manilong_ms.tasks.registry import PAPER_MODELS, get_task, paper_table, short_name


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


def protocol_episodes(run: Path, results: dict) -> list[dict]:
    """The rows of ``run/episodes.jsonl`` that ``results`` (the run's results.json) summarizes: a folder may also
    hold those of a larger or another variation's run; none without the file."""
    p = results["protocol"]

    def counted(r: dict) -> bool:
        task = results["tasks"].get(r["task"])
        variations = task and task.get("demos")  # results.json from before per-variation demos names none
        return (
            task is not None
            and (variations is None or str(r.get("variation")) in variations)
            and r["seed"] < p["seeds"]
            and r["trial"] < p["trials"]
        )

    return [r for r in finished(Path(run)).values() if counted(r)]


def _column(results: dict) -> str:
    """Runs with the same policy and configuration are one column."""
    return json.dumps([results["policy"], results.get("config", {})], sort_keys=True)


def merge_runs(results: list[dict]) -> list[dict]:
    """Runs of one policy and configuration (say, its SH and its LH tasks evaluated apart) as one column, its
    summary recomputed over all their tasks; the same task in two of them, or two protocols, is an error."""

    def protocol(r: dict) -> dict:
        return {k: r["protocol"].get(k, False) for k in ("seeds", "trials", "budget", "all_variations")}

    merged: dict[str, dict] = {}
    for r in results:
        key = _column(r)
        if key not in merged:
            merged[key] = dict(r, tasks=dict(r["tasks"]))
            continue
        into = merged[key]
        twice = sorted(set(into["tasks"]) & set(r["tasks"]))
        if twice:
            raise ReportError(f"{twice[0]} is in two runs of {run_label(r)}: give each task of a policy once")
        if protocol(into) != protocol(r):
            raise ReportError(f"two runs of {run_label(r)} differ in protocol: {protocol(into)} / {protocol(r)}")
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


def protocol_text(protocol: dict, levels: set[str]) -> str:
    """The protocol in words, with the decision budget of each of ``levels`` (SH, LH-1, ...) the tasks have."""
    every = protocol.get("all_variations", False)
    if protocol["budget"]:
        budget = str(protocol["budget"])
    else:
        budget = " / ".join(f"{n} ({h})" for h, n in DEFAULT_BUDGET.items() if h in {lv[:2] for lv in levels})
    demos = "one demonstration per task"
    if every:
        demos = "every variation with its own demonstration (on the same layouts)"
    seeds, trials = protocol["seeds"], protocol["trials"]
    return (
        f"{seeds} seed{'s' * (seeds != 1)} × {trials} layout{'s' * (trials != 1)} per task{' and variation' * every}, "
        f"at most {budget} decisions per episode, {demos}"
    )


def _level(results: list[dict], task: str) -> str:
    return next(r["tasks"][task]["level"] for r in results if task in r["tasks"])


def _success_table(results: list[dict], names: list[str], tasks: list[str], group: str) -> list[str]:
    """The success table of one horizon (``group`` 'SH' or 'LH'): a row per task with the paper's figures beside
    ours, the horizon's mean, its per-level means (LH) and the average ranks over its tasks."""
    paper, paper_models = paper_table(), list(PAPER_MODELS.values())
    figures = {t: paper.get(short_name(t), {}).get("figures", {}) for t in tasks}
    lines = [
        "| task | level | " + " | ".join(names) + " | " + " | ".join(f"paper {m}" for m in paper_models) + " |",
        "|---|---|" + "---|" * (len(names) + len(paper_models)),
    ]
    for task in tasks:
        cells = [_cell(r["tasks"].get(task)) for r in results]
        cells += [f"{figures[task][m]:.1f}" if m in figures[task] else "-" for m in paper_models]
        lines.append(f"| {task} | {_level(results, task)} | " + " | ".join(cells) + " |")

    def paper_mean(among: list[str]) -> list[str]:
        same = [figures[t] for t in among if figures[t]]
        return [f"{np.mean([f[m] for f in same]):.1f}" if same else "-" for m in paper_models]

    key = f"{group.lower()}_mean"
    cells = ["-" if r["summary"][key] is None else f"{100 * r['summary'][key]:.1f}" for r in results]
    lines.append(f"| **{key.replace('_', ' ')}** | | " + " | ".join(cells + paper_mean(tasks)) + " |")
    if group == "LH":
        for level in sorted({_level(results, t) for t in tasks}):
            vals = [r["summary"]["levels"].get(level) for r in results]
            cells = ["-" if v is None else f"{100 * v:.1f}" for v in vals]
            among = [t for t in tasks if _level(results, t) == level]
            lines.append(f"| {level} mean | | " + " | ".join(cells + paper_mean(among)) + " |")
    ranked = [r for r in results if not r.get("privileged")]
    shared = [t for t in tasks if all(t in r["tasks"] for r in ranked)]  # a rank needs every ranked run's result
    ours = iter(average_ranks(ranked, shared))
    cells = ["-" if r.get("privileged") or not shared else f"{next(ours):.2f}" for r in results]
    known = [t for t in tasks if all(m in figures[t] for m in paper_models)]
    theirs = [dict(tasks={t: dict(success_mean=figures[t][m]) for t in known}) for m in paper_models]
    cells += [f"{v:.2f}" for v in average_ranks(theirs, known)] if known else ["-"] * len(paper_models)
    label = "average rank" if len(shared) == len(tasks) else f"average rank ({len(shared)} shared tasks)"
    lines.append(f"| **{label}** | | " + " | ".join(cells) + " |")
    return lines


def _protocols(results: list[dict], names: list[str], levels: set[str]) -> str:
    """The protocol the columns share, or each column's where they differ (a column of 1 seed has no spread)."""
    texts = [protocol_text(r["protocol"], levels) for r in results]
    if len(set(texts)) == 1:
        return f"Protocol: {texts[0]}"
    each = "; ".join(f"**{n}** {t}" for n, t in zip(names, texts, strict=True))
    return f"Protocols, which differ by column (compare the columns with that in mind): {each}"


def _variation_table(results: list[dict], tasks: list[str], names: list[str]) -> list[str]:
    """Success per task variation (runs with ``--all-variations``); nothing when every run has one per task."""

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
    """Writes ``out/report.md`` and its plots (``report_plots.plots``) for the given run folders; returns the
    markdown. Runs of
    the same policy and configuration are one column (``merge_runs``). Privileged runs (the oracle) are labelled
    so and left out of the average rank."""
    loaded = [(run, load_results(run)) for run in runs]
    results = merge_runs([r for _, r in loaded])
    rows: dict[str, list[dict]] = {}
    for run, r in loaded:
        rows.setdefault(_column(r), []).extend(protocol_episodes(run, r))
    tasks = sorted({t for r in results for t in r["tasks"]})
    levels = {r["tasks"][t]["level"] for r in results for t in r["tasks"]}
    names = [run_label(r) for r in results]
    simulators = sorted({r["simulator"] for r in results})
    lines = [
        "# One-shot evaluation",
        "",
        f"{_protocols(results, names, levels)}; simulator: {'; '.join(simulators)}"
        f"{' (runs on different simulators differ by their physics too)' if len(simulators) > 1 else ''}"
        ". Success in %, mean ± std over "
        "seeds. The paper's columns are its figures on RLBench (CoppeliaSim, a Franka Panda), a different simulator "
        "and robot; its long-horizon baselines were fine-tuned with 5 demos, IMOP and ManiLong-Shot are one-shot; "
        "its means here are over the same tasks as ours. "
        "A privileged policy sees the simulator's ground truth (it measures the execution pipeline's ceiling) and "
        "is not ranked. The average rank is over a table's tasks: ours among our ranked columns, the paper's models "
        "among themselves from their per-task figures (the paper prints other ranks, computed otherwise: "
        "SH 1.9 / 3.9 / 3.1 / 2.9 / 2.7 and LH 1.0 / 2.6 / 3.7 / 3.3 / 3.3 for ManiLong-Shot / IMOP / RVT2 / 3DDA / "
        "ARP).",
    ]
    for group, title in (("SH", "Table 1: short-horizon tasks"), ("LH", "Table 2: long-horizon tasks")):
        mine = [t for t in tasks if _level(results, t)[:2] == group]
        if mine:
            lines += ["", f"## {title}", "", *_success_table(results, names, mine, group)]
    lines += [
        "",
        "Interactions completed per episode (mean over the episodes). A physical interaction is one stage of "
        "handling an object: pre-contact, grasp or post-contact, so a pick-and-place is 3 and an object still held "
        "at the end counts 2. **needs**: the interactions the task needs (more completed count as that many). "
        "In each cell, **(k/n)**: k of the run's n episodes of the task ended by a planning "
        "failure (the motion planner found no path to the policy's pose).",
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
    for name, caption in plots(results, tasks, [rows[_column(r)] for r in results], out):
        lines += ["", f"{caption}:", "", f"![{name.removesuffix('.png')}]({name})"]
    lines.append("")
    text = "\n".join(lines)
    atomic_write_text(out / "report.md", text)
    return text
