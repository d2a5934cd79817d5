"""The report (``manilong report``) over fabricated run folders: no simulation."""

import dataclasses
import json

import pytest

from manilong_ms.eval.protocol import EpisodeResult, Protocol
from manilong_ms.eval.report import ReportError, merge_runs, protocol_episodes, protocol_text, render
from manilong_ms.eval.report_plots import _interactions_figure, _success_figure
from manilong_ms.eval.summary import summarize

SH, LH = "ManiLong-OpenDrawer-v1", "ManiLong-StackBlocks-v1"  # 3 and 12 interactions


def _fake_run(folder, policy: str, rates: dict[str, list[bool]], interactions: dict[str, list[int]] | None = None):
    """A run folder of ``policy``: one episode per seed of each task (its success and interactions completed,
    3 per success unless given), its results.json and episodes.jsonl."""
    interactions = interactions or {}
    rows = [
        dataclasses.asdict(
            EpisodeResult(task, policy, s, 0, s, ok, 5, interactions.get(task, [3 * ok] * len(oks))[s], 0, variation=0)
        )
        for task, oks in rates.items()
        for s, ok in enumerate(oks)
    ]
    demos = {task: {0: folder / "demo.h5"} for task in rates}
    seeds = max(len(oks) for oks in rates.values())
    out = folder / policy
    out.mkdir(parents=True)
    (out / "results.json").write_text(json.dumps(summarize(policy, rows, demos, Protocol(seeds=seeds, trials=1), {})))
    (out / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return out


def _results(run) -> dict:
    return json.loads((run / "results.json").read_text())


def _merged(*runs) -> list[dict]:
    return merge_runs([_results(r) for r in runs])


def test_report_renders_a_table_with_ranks_and_the_papers_columns(tmp_path):
    tasks = [LH, SH]
    a = _fake_run(tmp_path, "manilong", {tasks[0]: [True, False], tasks[1]: [True, True]})
    b = _fake_run(tmp_path, "replay", {tasks[0]: [False, False], tasks[1]: [True, False]})
    c = _fake_run(tmp_path, "oracle", {tasks[0]: [True, True], tasks[1]: [True, True]})
    text = render([a, b, c], tmp_path / "report")
    assert "simulator: ManiSkill3 / SAPIEN physx_cpu." in text
    stored = json.loads((c / "results.json").read_text())
    (c / "results.json").write_text(json.dumps(dict(stored, simulator="ManiSkill3 / SAPIEN physx_cuda")))
    assert "physx_cpu; ManiSkill3 / SAPIEN physx_cuda (runs on different simulators" in render([a, c], tmp_path / "r2")
    papers = "paper ManiLong-Shot | paper IMOP | paper RVT2 | paper 3DDA | paper ARP"
    assert f"| task | level | manilong | replay | oracle (privileged) | {papers} |" in text
    # the paper's row of each task (paper_results.csv), every model
    row = "| ManiLong-StackBlocks-v1 | LH-3 | 50.0 ± 50.0 | 0.0 ± 0.0 | 100.0 ± 0.0 | 8.0 | 1.3 | 0.0 | 0.0 | 0.0 |"
    assert row in text
    row = "| ManiLong-OpenDrawer-v1 | SH | 100.0 ± 0.0 | 50.0 ± 50.0 | 100.0 ± 0.0 |"
    assert row + " 100.0 | 100.0 | 74.0 | 89.6 | 92.8 |" in text
    # the paper's means over the same tasks as ours (one SH task here)
    assert "| **sh mean** | | 100.0 | 50.0 | 100.0 | 100.0 | 100.0 | 74.0 | 89.6 | 92.8 |" in text
    sh_table, lh_table = text.split("## Table 1: short-horizon tasks")[1].split("## Table 2: long-horizon tasks")
    assert "OpenDrawer" in sh_table and "StackBlocks" not in sh_table and "StackBlocks" in lh_table
    # ours ranked among ours (the privileged oracle is not), the paper's models among themselves
    assert "| **average rank** | | 1.00 | 2.00 | - | 1.50 | 1.50 | 5.00 | 4.00 | 3.00 |" in sh_table
    assert "| **average rank** | | 1.00 | 2.00 | - | 1.00 | 2.00 | 4.00 | 4.00 | 4.00 |" in lh_table
    assert "| ManiLong-StackBlocks-v1 | 12 | 1.50 (0/2) | 0.00 (0/2) | 3.00 (0/2) |" in text
    for plot in ("success.png", "interactions.png"):
        assert (tmp_path / "report" / plot).stat().st_size > 1000
        assert f"]({plot})" in text
    with pytest.raises(ReportError, match="no results.json"):
        render([tmp_path / "nothing"], tmp_path / "r")


def test_report_states_the_protocol_and_the_interactions_table_in_words(tmp_path):
    text = render([_fake_run(tmp_path, "replay", {SH: [True, False]})], tmp_path / "report")
    assert (
        "Protocol: 2 seeds × 1 layout per task, at most 25 (SH) decisions per episode, one demonstration per task;"
        in text
    )
    assert "{'seeds'" not in text and "(LH)" not in text, "no dict, no budget of a level not run"
    wider = _fake_run(tmp_path, "oracle", {SH: [True, True, True]})
    text = render([tmp_path / "replay", wider], tmp_path / "mixed")
    assert "Protocols, which differ by column" in text and "Protocol:" not in text
    assert "**replay** 2 seeds × 1 layout per task" in text and "**oracle (privileged)** 3 seeds × 1 layout" in text
    assert "a pick-and-place is 3 and an object still held at the end counts 2" in text
    assert "**(k/n)**: k of the run's n episodes of the task ended by a planning failure" in text
    both = {"seeds": 5, "trials": 25, "budget": 0, "videos": 1, "all_variations": False}
    assert protocol_text(both, {"SH", "LH-3"}).startswith(
        "5 seeds × 25 layouts per task, at most 25 (SH) / 50 (LH) decisions per episode"
    )
    assert protocol_text(dict(both, budget=7), {"SH", "LH-3"}).startswith("5 seeds × 25 layouts per task, at most 7 ")
    every = protocol_text(dict(both, all_variations=True), {"LH-1"})
    assert every == (
        "5 seeds × 25 layouts per task and variation, at most 50 (LH) decisions per episode, every variation with its "
        "own demonstration (on the same layouts)"
    )


def test_report_has_mean_rows_only_for_the_levels_run(tmp_path):
    lh_only = render([_fake_run(tmp_path / "lh", "replay", {LH: [True, False]})], tmp_path / "r1")
    assert "| **sh mean**" not in lh_only
    assert "| **lh mean** | | 50.0 | 8.0 | 1.3 | 0.0 | 0.0 | 0.0 |" in lh_only
    assert "| LH-3 mean | | 50.0 | 8.0 | 1.3 | 0.0 | 0.0 | 0.0 |" in lh_only, "the paper's level mean beside ours"
    sh_only = render([_fake_run(tmp_path / "sh", "replay", {SH: [True, True]})], tmp_path / "r2")
    assert "| **sh mean** | | 100.0 | 100.0 | 100.0 | 74.0 | 89.6 | 92.8 |" in sh_only
    assert "lh mean" not in sh_only and "LH-" not in sh_only
    both = render([_fake_run(tmp_path / "both", "replay", {SH: [True, True], LH: [False, False]})], tmp_path / "r3")
    assert "| **sh mean** | | 100.0 | 100.0 |" in both and "| **lh mean** | | 0.0 | 8.0 |" in both


def test_one_interaction_count_plots_a_histogram_of_the_episodes(tmp_path):
    a = _fake_run(tmp_path, "manilong", {SH: [False, True, True, False]}, {SH: [0, 3, 5, 1]})  # 5: capped at 3
    b = _fake_run(tmp_path, "replay", {SH: [False, False, False, False]}, {SH: [2, 2, 0, 1]})
    fig, caption = _interactions_figure(
        _merged(a, b), [SH], [protocol_episodes(a, _results(a)), protocol_episodes(b, _results(b))]
    )
    (ax,) = fig.axes
    assert [p.get_height() for p in ax.patches] == [1, 1, 0, 2, 1, 1, 2, 0], "episodes per count 0..3, a column each"
    assert "of the 3 every task here needs" in caption and ax.get_xlabel().startswith("interactions completed")
    text = render([a, b], tmp_path / "report")
    assert f"{caption}:\n\n![interactions](interactions.png)" in text
    assert (tmp_path / "report" / "interactions.png").stat().st_size > 1000

    for run in (a, b):  # without per-episode records there is nothing to draw: no plot, no stale one, no reference
        (run / "episodes.jsonl").unlink()
    text = render([a, b], tmp_path / "report")
    assert "interactions.png" not in text and not (tmp_path / "report" / "interactions.png").exists()
    assert "](success.png)" in text


def test_two_interaction_counts_plot_success_against_the_count(tmp_path):
    a = _fake_run(tmp_path, "manilong", {SH: [True, False], LH: [False, False]})
    fig, caption = _interactions_figure(_merged(a), [LH, SH], [[]])
    (line,) = fig.axes[0].lines
    assert line.get_xdata().tolist() == [3, 12] and line.get_ydata().tolist() == [50.0, 0.0]
    assert caption.startswith("Success against the number of interactions a task needs")
    assert f"{caption}:\n\n![interactions](interactions.png)" in render([a], tmp_path / "report")


def test_success_bars_print_their_value_and_a_zero_is_an_outline(tmp_path):
    a = _fake_run(tmp_path, "manilong", {SH: [True, False], LH: [True, True]})
    b = _fake_run(tmp_path, "replay", {SH: [False, False]})
    (ax,) = _success_figure(_merged(a, b), [LH, SH]).axes
    assert [t.get_text() for t in ax.texts] == ["100", "50", "-", "0"], "replay has no LH result and 0 on SH"
    (outline,) = [p for p in ax.patches if not p.get_fill()]
    assert outline.get_height() > 0 and outline.get_x() + outline.get_width() / 2 == pytest.approx(1.4)
    assert ax.get_ylim()[1] > 100 + 5, "room for the label above a bar of 100"
