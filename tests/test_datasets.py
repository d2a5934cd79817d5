import itertools
import json

import pytest

from manilong_ms.datasets import (
    ATTEMPT_STRIDE,
    MAX_ATTEMPTS,
    SPLIT_OFFSETS,
    VARIATIONS,
    Job,
    Plan,
    check_dataset,
    episode_seed,
    generate,
    suite_plan,
)
from manilong_ms.demos import load_demo
from manilong_ms.tasks import TASKS

TASK = "ManiLong-OpenDrawer-v1"


def test_split_seeds_are_disjoint_by_construction():
    seeds = {
        split: {episode_seed(split, k, a) for k in (0, 1, 999, ATTEMPT_STRIDE - 1) for a in range(MAX_ATTEMPTS)}
        for split in SPLIT_OFFSETS
    }
    for a, b in itertools.combinations(SPLIT_OFFSETS, 2):
        assert not seeds[a] & seeds[b], (a, b)
    assert episode_seed("train", 7) == 7
    with pytest.raises(ValueError, match="unknown split"):
        episode_seed("test", 0)
    with pytest.raises(ValueError, match="out of range"):
        episode_seed("train", ATTEMPT_STRIDE)


def test_suite_plans_follow_the_task_metadata():
    plan = suite_plan("slice")
    train = {j.task: j.num_episodes for j in plan.jobs if j.split == "train"}
    oneshot = {j.task: j.num_episodes for j in plan.jobs if j.split == "oneshot"}
    assert train == {"ManiLong-CloseJar-v1": 100, "ManiLong-MeatOffGrill-v1": 100, "ManiLong-OpenDrawer-v1": 100}
    assert set(oneshot.values()) == {1} and "ManiLong-StackBlocks-v1" in oneshot and len(oneshot) == 4
    assert set(plan.eval_episodes) == set(oneshot)
    sh = suite_plan("sh")
    sh_tasks = {t for t, cls in TASKS.items() if cls.level == "SH"}
    assert {j.task for j in sh.jobs if j.split == "train"} == sh_tasks == set(sh.eval_episodes)
    assert {j.task for j in sh.jobs if j.split == "oneshot"} == sh_tasks
    lh3 = suite_plan("lh-3")
    assert not [j for j in lh3.jobs if j.split == "train"] and "ManiLong-StackBlocks-v1" in lh3.eval_episodes
    assert not [j for j in lh3.jobs if j.split == VARIATIONS]
    every = {j.task: j.num_episodes for j in suite_plan("lh-3", all_variations=True).jobs if j.split == VARIATIONS}
    assert every == {t: TASKS[t].info().num_variations for t in lh3.eval_episodes}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("dataset")
    plan = Plan([Job(TASK, "train", 2), Job(TASK, "oneshot", 1), Job(TASK, VARIATIONS, 3)], eval_episodes={TASK: 5})
    manifest = generate(plan, out, workers=1)
    return out, plan, manifest


@pytest.mark.slow
def test_manifest_records_seeds_sizes_checksums_and_splits(dataset):
    out, _, manifest = dataset
    info = manifest["tasks"][TASK]
    assert [e["seed"] for e in info["splits"]["train"]["episodes"]] == [0, 1]
    assert [e["seed"] for e in info["splits"]["oneshot"]["episodes"]] == [SPLIT_OFFSETS["oneshot"]]
    assert info["splits"]["eval"]["seeds"] == [SPLIT_OFFSETS["eval"] + k for k in range(5)]
    ep = info["splits"]["train"]["episodes"][0]
    assert len(ep["files"]["h5"]["sha256"]) == 64 and ep["files"]["h5"]["bytes"] > 0
    assert manifest["package_version"] and manifest["num_episodes"] == 6
    assert check_dataset(out) == []


@pytest.mark.slow
def test_episode_k_of_the_variations_split_shows_variation_k(dataset):
    out, _, manifest = dataset
    episodes = manifest["tasks"][TASK]["splits"][VARIATIONS]["episodes"]
    assert [e["seed"] for e in episodes] == [SPLIT_OFFSETS[VARIATIONS] + k for k in range(3)]
    assert [load_demo(out / e["files"]["h5"]["path"]).reset_options for e in episodes] == [
        {"variation": k} for k in range(3)
    ]
    oneshot = manifest["tasks"][TASK]["splits"]["oneshot"]["episodes"][0]
    assert set(load_demo(out / oneshot["files"]["h5"]["path"]).reset_options) == {"variation"}


@pytest.mark.slow
def test_rerun_skips_episodes_and_keeps_the_manifest(dataset):
    out, plan, manifest = dataset
    h5 = out / manifest["tasks"][TASK]["splits"]["train"]["episodes"][0]["files"]["h5"]["path"]
    before = h5.stat().st_mtime_ns
    again = generate(plan, out, workers=1)
    assert h5.stat().st_mtime_ns == before
    assert again["tasks"] == manifest["tasks"] and again["created"] == manifest["created"]


@pytest.mark.slow
def test_a_plan_of_one_split_keeps_the_splits_it_does_not_name(dataset, tmp_path):
    import shutil

    out, _, manifest = dataset
    shutil.copytree(out, tmp_path / "copy")
    again = generate(Plan([Job(TASK, "oneshot", 1)]), tmp_path / "copy", workers=1)
    assert again["tasks"] == manifest["tasks"]
    assert (again["num_episodes"], again["total_bytes"]) == (manifest["num_episodes"], manifest["total_bytes"])


@pytest.mark.slow
def test_check_catches_a_truncated_file_and_a_checksum_mismatch(dataset, tmp_path):
    import shutil

    out, _, manifest = dataset
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    eps = manifest["tasks"][TASK]["splits"]["train"]["episodes"]
    truncated = bad / eps[0]["files"]["h5"]["path"]
    truncated.write_bytes(truncated.read_bytes()[:1000])
    flipped = bad / eps[1]["files"]["h5"]["path"]
    data = bytearray(flipped.read_bytes())
    data[len(data) // 2] ^= 0xFF
    flipped.write_bytes(bytes(data))
    problems = check_dataset(bad, replay_states=False)
    assert any("truncated" in p and truncated.name in p for p in problems)
    assert any("checksum" in p and flipped.name in p for p in problems)


@pytest.mark.slow
def test_check_catches_a_missing_episode_and_an_overlapping_split(dataset, tmp_path):
    import shutil

    out, _, _ = dataset
    bad = tmp_path / "bad2"
    shutil.copytree(out, bad)
    manifest = json.loads((bad / "manifest.json").read_text())
    splits = manifest["tasks"][TASK]["splits"]
    (bad / splits["oneshot"]["episodes"][0]["files"]["json"]["path"]).unlink()
    splits["eval"]["seeds"].append(splits["train"]["episodes"][0]["seed"])
    (bad / "manifest.json").write_text(json.dumps(manifest))
    problems = check_dataset(bad, replay_states=False)
    assert any("missing" in p for p in problems)
    assert any("both the train and the eval split" in p for p in problems)


@pytest.mark.slow
def test_check_detects_an_episode_whose_seed_does_not_reproduce_its_start(dataset, tmp_path):
    import shutil

    out, _, _ = dataset
    bad = tmp_path / "bad3"
    shutil.copytree(out, bad)
    manifest = json.loads((bad / "manifest.json").read_text())
    eps = manifest["tasks"][TASK]["splits"]["train"]["episodes"]
    eps[0]["seed"], eps[1]["seed"] = eps[1]["seed"], eps[0]["seed"]
    (bad / "manifest.json").write_text(json.dumps(manifest))
    problems = check_dataset(bad, replay_states=True)
    assert any("does not give the recorded initial state" in p for p in problems)


def test_check_rebuilds_a_task_that_draws_its_shapes_when_its_scene_is_built(tmp_path):
    """EmptyContainer draws its two objects' shapes from the seed when the scene is built: the recorded start of a
    one-shot episode is what a rebuilt env gives for its seed (a plain reset keeps the shapes drawn before)."""
    import h5py

    from manilong_ms.datasets import _check_initial_states
    from manilong_ms.demos import make_demo_env

    task, seed = "ManiLong-EmptyContainer-v1", episode_seed("oneshot", 0)
    env = make_demo_env(task)
    try:
        env.unwrapped.reset(seed=seed, options=dict(reconfigure=True))
        state = env.unwrapped.get_state_dict()
    finally:
        env.close()
    path = f"{task}/oneshot/episode_000000.h5"
    (tmp_path / path).parent.mkdir(parents=True)
    with h5py.File(tmp_path / path, "w") as f:
        for group, objects in state.items():
            for name, value in objects.items():
                f.create_dataset(f"traj_0/env_states/{group}/{name}", data=value.cpu().numpy())
    info = dict(splits=dict(oneshot=dict(episodes=[dict(seed=seed, index=0, files=dict(h5=dict(path=path)))])))
    assert _check_initial_states(tmp_path, task, info) == []
    info["splits"]["oneshot"]["episodes"][0]["seed"] = seed + 1
    assert _check_initial_states(tmp_path, task, info), "another seed's start is caught"


@pytest.mark.slow
def test_rules_decompose_real_open_drawer_demos_into_one_cycle(dataset):
    from manilong_ms.decompose import boundary_scores, decompose_rules
    from manilong_ms.demos import load_demo

    out, _, manifest = dataset
    for ep in manifest["tasks"][TASK]["splits"]["train"]["episodes"]:
        d = load_demo(out / ep["files"]["h5"]["path"])
        result = decompose_rules(d.robot["gripper_command"], d.robot["gripper_opening"][:, 0], d.robot["qvel"][:, :7])
        assert [p.stage for p in result.phases] == ["pre-contact", "grasping", "post-contact"]
        assert [e["type"] for e in d.events] == ["grasp", "release"]
        assert all(e["object"].startswith("drawer_") for e in d.events), "the handle belongs to a drawer link"
        scores = boundary_scores(result.events, d.events, tolerance=2)
        assert scores["precision"] == 1.0 and scores["recall"] == 1.0


@pytest.mark.slow
def test_torchrun_ranks_record_their_shares_into_one_manifest(dataset, tmp_path):
    """Two gloo ranks on CPU record the train split afresh, one episode each: the same seeds and actions as one
    process, one manifest that still lists the other splits, and a dataset that checks."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import numpy as np

    out, _, manifest = dataset
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / TASK / "train")
    bin_dir = Path(sys.executable).parent
    command = ["generate", "--task", TASK, "--split", "train", "--num-demos", "2", "--out", str(copy)]
    proc = subprocess.run(
        [str(bin_dir / "torchrun"), "--standalone", "--nproc-per-node", "2", str(bin_dir / "manilong"), *command],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "generate (rank 0/2)" in proc.stderr and "generate (rank 1/2)" in proc.stderr
    assert proc.stdout.count('"episodes"') == 1, "rank 0 alone prints the manifest's summary"
    again = json.loads((copy / "manifest.json").read_text())
    train = [(e["seed"], e["steps"]) for e in again["tasks"][TASK]["splits"]["train"]["episodes"]]
    assert train == [(e["seed"], e["steps"]) for e in manifest["tasks"][TASK]["splits"]["train"]["episodes"]]
    assert again["tasks"][TASK]["splits"]["oneshot"] == manifest["tasks"][TASK]["splits"]["oneshot"]
    for k in range(2):
        path = f"{TASK}/train/episode_{k:06d}.h5"
        assert np.array_equal(load_demo(copy / path).actions, load_demo(out / path).actions), k
    assert check_dataset(copy) == []
