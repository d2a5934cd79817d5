import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

import manilong_ms.tasks  # noqa: F401
from manilong_ms.cli import generate
from manilong_ms.demos import DemoError, load_demo
from manilong_ms.replay import main as replay_main

TASK = "ManiLong-StackBlocks-v1"


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    generate(TASK, num_demos=1, out=out)
    return out / TASK / "train"


@pytest.mark.slow
def test_generated_demo_has_robot_state_and_compact_point_clouds(demo_dir):
    h5 = demo_dir / "episode_000000.h5"
    demo = load_demo(h5)
    T = len(demo.actions)
    assert demo.robot["qpos"].shape == (T + 1, 9) and demo.robot["tcp_pose"].shape == (T + 1, 7)
    assert demo.robot["gripper_command"].shape == (T,)
    np.testing.assert_allclose(demo.robot["gripper_command"], demo.actions[:, -1])
    assert len(demo.decisions) >= 4 * 7, "a decision frame before every waypoint"
    frame = demo.decisions[0]
    assert frame["xyz"].dtype == np.float16 and frame["rgb"].dtype == np.uint8 and frame["seg"].dtype == np.int16
    assert frame["xyz"].shape == (4096, 3)
    names = {demo.id_map[int(i)][0] for i in np.unique(frame["seg"])}
    assert {"target_cube_0", "target_pad"} <= names
    flags = {f["label"]: f["collision"] for f in demo.decisions}
    assert flags["grasp_cube_0"] is False and flags["above_cube_0"] is True, "the action's collision flag"
    assert h5.stat().st_size < 5e6, "point clouds must be stored compactly"
    meta = json.loads(h5.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == TASK and meta["episodes"][0]["success"]


@pytest.mark.slow
def test_generate_then_replay_round_trip(demo_dir):
    replay_main(["--traj-path", str(demo_dir / "episode_000000.h5"), "--save-traj"])
    replayed = list(demo_dir.glob("episode_000000.none.pd_joint_pos*.h5"))
    assert replayed, "the replay tool should save the replayed trajectory"
    with h5py.File(replayed[0]) as f:
        assert f["traj_0"]["success"][-1]


@pytest.mark.slow
def test_rerun_skips_finished_episodes(demo_dir):
    h5 = demo_dir / "episode_000000.h5"
    before = h5.stat().st_mtime_ns
    generate(TASK, num_demos=1, out=demo_dir.parent.parent)
    assert h5.stat().st_mtime_ns == before


def test_missing_and_corrupt_demo_files_give_clear_errors(tmp_path):
    with pytest.raises(DemoError, match="not found"):
        load_demo(tmp_path / "episode_000123.h5")
    bad = tmp_path / "episode_000001.h5"
    bad.write_bytes(b"not an hdf5 file")
    bad.with_suffix(".json").write_text(json.dumps({"episodes": [{}], "env_info": {}}))
    with pytest.raises(DemoError, match="corrupt"):
        load_demo(bad)


@pytest.mark.slow
def test_cli_lists_tasks_as_json():
    res = subprocess.run([sys.executable, "-m", "manilong_ms", "tasks", "--json"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    rows = {r["task_id"]: r for r in json.loads(res.stdout)}
    assert (
        rows["ManiLong-StackBlocks-v1"]["level"] == "LH-3" and rows["ManiLong-StackBlocks-v1"]["num_interactions"] == 12
    )
    assert rows["ManiLong-OpenDrawer-v1"]["num_variations"] == 3


@pytest.mark.slow
def test_rules_decompose_a_real_stackblocks_demo_into_four_cycles(demo_dir, tmp_path):
    png = tmp_path / "timeline.png"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "manilong_ms",
            "decompose",
            "--demo",
            str(demo_dir / "episode_000000.h5"),
            "--json",
            "--plot",
            str(png),
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    (record,) = json.loads(res.stdout)["demos"]
    assert record["num_phases"] == 12 and record["cycles"] == 4
    assert [e["type"] for e in record["true_events"]] == ["grasp", "release"] * 4
    assert record["scores"]["precision"] == 1.0 and record["scores"]["recall"] == 1.0
    assert png.stat().st_size > 10_000


def test_a_demo_file_with_missing_fields_gives_a_clear_error(tmp_path):
    bad = tmp_path / "episode_000002.h5"
    with h5py.File(bad, "w") as f:
        f.create_group("traj_0").create_dataset("actions", data=np.zeros((3, 8)))
    bad.with_suffix(".json").write_text(json.dumps({"episodes": [{"episode_seed": 0}], "env_info": {"env_id": "x"}}))
    with pytest.raises(DemoError, match="lacks the field 'manilong'"):
        load_demo(bad)
