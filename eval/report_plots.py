"""The report's plots: success per task and policy, and success against the interactions a task needs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from manilong_ms.eval.summary import run_label
from manilong_ms.tasks.registry import short_name
from manilong_ms.visualize import plt


def _success_bars(ax, x: np.ndarray, values: list[float | None], width: float, color: str, errors: list[float]) -> None:
    """Success bars (%) with their value above them. A 0 is an empty outline stub, so it reads as a measured 0 and
    not as a missing bar; a missing value (the run has no such task) is a "-" and no bar."""
    stub = 2.0
    for xi, value, err in zip(x, values, errors, strict=True):
        if value is None:
            ax.text(xi, 1, "-", ha="center", va="bottom", fontsize=7)
            continue
        if value == 0:
            ax.bar(xi, stub, width, fill=False, edgecolor=color, linewidth=1.2)
        else:
            ax.bar(xi, value, width, color=color, yerr=err or None, capsize=3)
        ax.text(xi, max(value, stub) + err + 1, f"{value:.1f}".removesuffix(".0"), ha="center", va="bottom", fontsize=7)


def _legend(ax, names: list[str]) -> None:
    """One colour per column, beside the axes, never over the bars."""
    handles = [Patch(color=f"C{i}", label=n) for i, n in enumerate(names)]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))


def _success_figure(results: list[dict], tasks: list[str]):
    """Per-task bars of each column's success (mean over seeds, the std as whiskers), each labelled."""

    fig, ax = plt.subplots(figsize=(max(4.5, 1.6 * len(tasks)), 3.4))
    width = 0.8 / len(results)
    for i, r in enumerate(results):
        rows = [r["tasks"].get(t) for t in tasks]
        means = [None if not row or row["success_mean"] is None else 100 * row["success_mean"] for row in rows]
        stds = [100 * row["success_std"] if row and row["success_std"] else 0.0 for row in rows]
        _success_bars(ax, np.arange(len(tasks)) + i * width, means, width, f"C{i}", stds)
    ax.set_xticks(np.arange(len(tasks)) + width * (len(results) - 1) / 2)
    ax.set_xticklabels([short_name(t) for t in tasks], rotation=20, ha="right", rotation_mode="anchor")
    ax.tick_params(labelsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 112)  # room for the labels above 100
    ax.set_yticks(range(0, 101, 20))
    _legend(ax, [run_label(r) for r in results])
    fig.tight_layout()
    return fig


def _interactions_figure(results: list[dict], tasks: list[str], episodes: list[list[dict]]):
    """Where the tasks need at least two numbers of interactions, success against that number, one line per
    column (mean over the tasks of each number); else a histogram of the interactions each episode completed
    (``episodes``: each column's rows), or None when no column has rows. Returns the figure and its caption."""
    needs = sorted({r["tasks"][t]["num_interactions"] for r in results for t in r["tasks"]})
    if len(needs) >= 2:
        fig, ax = plt.subplots(figsize=(5.5, 3.4))
        for i, r in enumerate(results):
            by_count: dict[int, list[float]] = {}
            for t in tasks:
                row = r["tasks"].get(t)
                if row and row["success_mean"] is not None:
                    by_count.setdefault(row["num_interactions"], []).append(100 * row["success_mean"])
            counts = sorted(by_count)
            ax.plot(counts, [np.mean(by_count[c]) for c in counts], "o-", color=f"C{i}")
        ax.set_xticks(needs)
        ax.set_xlabel("interactions the task needs")
        ax.set_ylabel("success (%)")
        ax.set_ylim(-5, 105)
        _legend(ax, [run_label(r) for r in results])
        fig.tight_layout()
        caption = (
            "Success against the number of interactions a task needs (%, mean over the tasks that need as many), "
            "one line per policy"
        )
        return fig, caption
    drawn = [(i, r, rows) for i, (r, rows) in enumerate(zip(results, episodes, strict=True)) if rows]
    if not drawn:
        return None
    (need,) = needs
    bins = np.arange(need + 1)
    fig, ax = plt.subplots(figsize=(max(4.5, 1.5 + 0.22 * len(bins) * len(drawn)), 3.4))
    width = 0.8 / len(drawn)
    hists = [np.bincount([min(e["interactions"], need) for e in rows], minlength=need + 1) for _, _, rows in drawn]
    top = max(int(h.max()) for h in hists)
    for k, ((i, _, _), hist) in enumerate(zip(drawn, hists, strict=True)):
        bars = ax.bar(bins + k * width, hist, width, color=f"C{i}")
        ax.bar_label(bars, labels=[str(n) if n else "" for n in hist], fontsize=7)
    ax.set_xticks(bins + width * (len(drawn) - 1) / 2)
    ax.set_xticklabels([str(b) for b in bins])
    ax.tick_params(labelsize=8)
    ax.set_xlabel(f"interactions completed (of the {need} the task needs)")
    ax.set_ylabel("episodes")
    ax.set_ylim(0, 1.15 * top)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    _legend(ax, [run_label(r) for _, r, _ in drawn])
    fig.tight_layout()
    caption = (
        f"Episodes by the interactions they completed, of the {need} every task here needs (each run's "
        "episodes.jsonl), one bar per policy"
    )
    return fig, caption


def plots(results: list[dict], tasks: list[str], episodes: list[list[dict]], out: Path) -> list[tuple[str, str]]:
    """Writes ``success.png`` and, where it can be drawn, ``interactions.png`` (``_interactions_figure``) to
    ``out``; returns the (file name, caption) of each written."""
    fig = _success_figure(results, tasks)
    fig.savefig(out / "success.png", dpi=120)
    plt.close(fig)
    written = [("success.png", "Success per task (%, mean over seeds, the std as whiskers); an empty outline is 0")]
    drawn = _interactions_figure(results, tasks, episodes)
    if drawn is None:
        (out / "interactions.png").unlink(missing_ok=True)  # an earlier report's plot would read as this run's
        return written
    fig, caption = drawn
    fig.savefig(out / "interactions.png", dpi=120)
    plt.close(fig)
    return [*written, ("interactions.png", caption)]
