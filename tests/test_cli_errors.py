"""Every bad argument is one line ``manilong: error: ...`` naming it, exit code 2, no traceback, and nothing written:
one table of cases across the subcommands, each run through the real entry point in a fresh folder."""

import json
import re
import shutil
import socket
from pathlib import Path

import h5py
import pytest
from vlm_endpoint import FakeEndpoint

from manilong_ms.checkpoint import CHECKPOINTS, DEFAULT_SIZE
from manilong_ms.cli import main

TASK = "ManiLong-OpenDrawer-v1"
DEMO = f"{TASK}/oneshot/episode_000000"


def _checkpoints(folder: Path, swap: bool = False, corrupt: bool = False) -> Path:
    """The committed tiny runs copied to ``folder``; ``swap``: region/ holds the matcher run; ``corrupt``: region's
    model.pt is garbage."""
    for name in ("region", "matcher", "router"):
        source = "matcher" if swap and name == "region" else name
        shutil.copytree(CHECKPOINTS / DEFAULT_SIZE / source, folder / name)
    if corrupt:
        (folder / "region" / "model.pt").write_bytes(b"not a checkpoint")
    return folder


def _data_with(folder: Path, data: Path, kind: str) -> Path:
    """A dataset folder whose one-shot demo is the real one, a corrupt one or one of another format version."""
    split = folder / TASK / "oneshot"
    split.mkdir(parents=True)
    shutil.copy(data / f"{DEMO}.json", split)
    if kind == "corrupt":
        (split / "episode_000000.h5").write_bytes(b"\x89HDF\r\n garbage")
    else:
        shutil.copy(data / f"{DEMO}.h5", split)
    if kind == "version":
        with h5py.File(split / "episode_000000.h5", "a") as f:
            f["traj_0/manilong"].attrs["format"] = 2
    return folder


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


EVAL = ["eval", "--policy", "replay", "--tasks", TASK, "--out", "run"]
CASES = {
    # name: (arguments, where DATA is the shared one-shot dataset, what the one line says)
    "negative seeds": ([*EVAL, "--data", "DATA", "--seeds", "-1"], "--seeds must be at least 1, got -1"),
    "zero trials": ([*EVAL, "--data", "DATA", "--trials", "0"], "--trials must be at least 1, got 0"),
    "negative demo count": (
        ["generate", "--task", TASK, "--num-demos", "-3", "--out", "demos"],
        "--num-demos must be at least 1, got -3",
    ),
    "a split for a suite": (
        ["generate", "--suite", "sh", "--split", "oneshot", "--out", "demos"],
        "--split oneshot: a suite records its own splits; give --task to record one split",
    ),
    "every variation of one task": (
        ["generate", "--task", TASK, "--all-variations", "--out", "demos"],
        "--all-variations goes with --suite; give --task ID --split variations for one task",
    ),
    "out is a file": ([*EVAL[:-1], "a_file", "--data", "DATA"], "--out: a_file is a file, not a folder"),
    "missing checkpoint": (
        ["eval", "--policy", "manilong", "--tasks", TASK, "--out", "run", "--data", "DATA", "--checkpoint", "nope"],
        "--checkpoint: nope does not exist",
    ),
    "corrupt checkpoint": (
        ["eval", "--policy", "manilong", "--tasks", TASK, "--out", "run", "--data", "DATA", "--checkpoint", "corrupt"],
        "corrupt checkpoint corrupt/region/model.pt",
    ),
    "checkpoint of another network": (
        ["eval", "--policy", "imop", "--tasks", TASK, "--out", "run", "--data", "DATA", "--checkpoint", "swapped"],
        "swapped/region/model.pt holds a matcher network, not the region network",
    ),
    "unknown task": (
        ["solve", "--task", "ManiLong-Nothing-v1"],
        "--task: unknown task id 'ManiLong-Nothing-v1'; known tasks: ManiLong-",
    ),
    "unknown eval task": (
        [*EVAL[:4], "ManiLong-Nothing-v1", "--out", "run", "--data", "DATA"],
        "--tasks: unknown task",
    ),
    "unknown policy": (
        ["eval", "--policy", "perfect", "--tasks", TASK, "--out", "run", "--data", "DATA"],
        "--policy: invalid choice 'perfect' (choose from manilong, imop, replay, oracle)",
    ),
    "unknown argument": ([*EVAL, "--data", "DATA", "--seedz", "3"], "unrecognized argument(s) --seedz"),
    "missing demo": ([*EVAL, "--data", "empty"], "1 one-shot demonstration(s) missing"),
    "corrupt demo": ([*EVAL, "--data", "corrupt_demo"], "corrupt demo file corrupt_demo/" + DEMO + ".h5"),
    "wrong-version demo": ([*EVAL, "--data", "version_demo"], "has format version 2; this manilong-ms reads version 1"),
    "cuda backend without cuda": (
        [*EVAL, "--data", "DATA", "--num-envs", "4", "--backend", "cuda"],
        "--backend cuda: no CUDA device on this machine",
    ),
    "negative workers": ([*EVAL, "--data", "DATA", "--workers", "-1"], "--workers must be at least 0, got -1"),
    "another run's folder": ([*EVAL[:-1], "claimed", "--data", "DATA"], "holds the episodes of another run"),
    "unfinished generation": (["dataset", "check", "unfinished"], "its generation is unfinished (1 episodes"),
    "not a dataset": (["dataset", "check", "empty"], "empty has no manifest.json: not a dataset"),
    "NaN in a config override": (
        ["train", "region", "--data", "DATA", "--out", "train_run", "--optim.lr", "nan"],
        "--optim.lr must be a finite number, got nan",
    ),
    "train on a folder without a manifest": (
        ["train", "router", "--data", "empty", "--out", "train_run"],
        "--data: empty has no manifest.json",
    ),
    "train on cuda without cuda": (
        ["train", "region", "--data", "DATA", "--out", "train_run", "--device", "cuda"],
        "--device cuda: no CUDA device",
    ),
    "labels step out of range": (
        ["labels", "--demo", f"DATA/{DEMO}.h5", "--demo", f"DATA/{DEMO}.h5", "--step", "999"],
        "--step: the demos have",
    ),
    "report of a folder without results": (["report", "empty"], "empty has no results.json"),
    "VLM endpoint refused": (
        ["decompose", "--demo", f"DATA/{DEMO}.h5", "--method", "vlm", "--plot", "timeline.png"],
        "/chat/completions: request failed (connection refused)",
    ),
    "VLM answer not JSON": (
        ["decompose", "--demo", f"DATA/{DEMO}.h5", "--method", "vlm", "--plot", "timeline.png"],
        "not valid JSON",
    ),
    "benchmark repeats": (["bench", "models", "--repeats", "0"], "--repeats must be at least 1, got 0"),
}


def _files(*roots: Path) -> set[str]:
    return {str(p) for root in roots for p in root.rglob("*")}


@pytest.fixture(scope="module")
def data(oneshot_data):
    return oneshot_data(TASK)


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_argument_is_one_line_exit_2_and_nothing_written(case, data, tmp_path, monkeypatch, capsys):
    args, message = CASES[case]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "empty").mkdir()
    _checkpoints(tmp_path / "corrupt", corrupt=True)
    _checkpoints(tmp_path / "swapped", swap=True)
    _data_with(tmp_path / "corrupt_demo", data, "corrupt")
    _data_with(tmp_path / "version_demo", data, "version")
    _data_with(tmp_path / "unfinished", data, "real")
    (tmp_path / "claimed").mkdir()
    (tmp_path / "claimed" / "run.json").write_text(json.dumps(dict(policy="oracle", config={}, budget=0)))
    endpoint = None
    if case == "VLM answer not JSON":
        endpoint = FakeEndpoint([])
        endpoint.queue = ["malformed"] * 3
        monkeypatch.setenv("MANILONG_VLM_BASE_URL", endpoint.url)
    else:
        monkeypatch.setenv("MANILONG_VLM_BASE_URL", f"http://127.0.0.1:{_closed_port()}/v1")
    before = _files(tmp_path, data)
    capsys.readouterr()
    try:
        with pytest.raises(SystemExit) as exit_info:
            main([str(data) + a[4:] if a.startswith("DATA") else a for a in args])
    finally:
        if endpoint:
            endpoint.close()
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("manilong: error: "), err
    assert message in lines[0]
    assert _files(tmp_path, data) == before, "a refused command wrote nothing"


def test_debug_shows_the_traceback(capsys):
    from manilong_ms.usage import UsageError

    with pytest.raises(UsageError, match="--seeds must be at least 1"):
        main(["eval", "--policy", "replay", "--tasks", TASK, "--out", "x", "--data", ".", "--seeds", "0", "--debug"])


def _option_help(text: str) -> dict[str, str]:
    """Each option of a tyro help screen and the words explaining it (its default and 'required' left out)."""
    blocks: dict[str, str] = {}
    current = None
    for raw in text.splitlines():
        line = raw.strip().strip("│|").strip()
        if not line or re.match(r"[╭╰+]|-{3}", line):  # a box's border or a rule, in unicode or ascii
            current = None
            continue
        if re.match(r"-{1,2}[a-zA-Z]", line):
            head, *rest = re.split(r"\s{2,}", line, maxsplit=1)
            current = head.split()[0].split(",")[0]
            blocks[current] = " ".join(rest)
        elif current:
            blocks[current] += " " + line
    return {k: re.sub(r"\((default: .*|required)\)", "", v).strip() for k, v in blocks.items() if k != "-h"}


HELP_SCREENS = [[name] for name in ("tasks", "solve", "generate", "dataset", "decompose", "labels", "demo")] + [
    ["train", "region"],
    ["validate"],
    ["eval"],
    ["diagnose"],
    ["report"],
    *[["bench", b] for b in ("sim", "gpu", "generate", "models", "eval")],
]


@pytest.mark.parametrize("command", HELP_SCREENS, ids=" ".join)
def test_every_option_has_help_in_its_own_words(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "110")  # one column of options
    with pytest.raises(SystemExit):
        main([*command, "--help"])
    options = _option_help(capsys.readouterr().out)
    assert options, "the help screen lists options"
    bare = sorted(flag for flag, words in options.items() if len(words.split()) < 2)
    assert not bare, f"manilong {' '.join(command)}: options without help: {bare}"


def test_the_cli_suites_are_the_registrys():
    from typing import get_args

    from manilong_ms.cli import Suite
    from manilong_ms.tasks.registry import SUITES

    assert get_args(Suite) == SUITES
