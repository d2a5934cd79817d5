import subprocess
import sys

import h5py
import numpy as np
import pytest

from manilong_ms.datasets import Job, Plan, generate
from manilong_ms.demos import load_demo
from manilong_ms.labels import LabelError, _to_frame, held_objects, label_pair

TASK = "ManiLong-StackBlocks-v1"
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("label_demos")
    generate(Plan([Job(TASK, "train", 2)]), out)
    files = sorted((out / TASK / "train").glob("episode_*.h5"))
    return files, [load_demo(f) for f in files]


def _frame(demo, label):
    return next(k for k, fr in enumerate(demo.decisions) if fr["label"] == label)


def _object_pose(h5, name, step):
    with h5py.File(h5) as f:
        return f["traj_0"]["env_states"]["actors"][f"{name}#0"][step][:7].astype(np.float64)


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_the_region_before_a_grasp_is_the_cube_actually_grasped(demos, k):
    _, (a, b) = demos
    frame = _frame(a, f"grasp_cube_{k}")
    lab = label_pair(a, b, frame)
    grasped = [e["object"] for e in a.events if e["type"] == "grasp"][k]
    assert lab.region_a == lab.region_b == grasped == f"target_cube_{k}"
    assert lab.displacement < 0.01 and len(lab.pairs) > 20


def test_the_region_of_the_first_placement_is_the_pad_reached(demos):
    _, (a, b) = demos
    lab = label_pair(a, b, _frame(a, "lower_pad_0"))
    assert lab.region_a == lab.region_b == "target_pad"
    assert "target_cube_0" not in lab.candidates, "the cube held by the gripper is not a candidate"


def test_correspondences_agree_with_the_objects_true_relative_pose(demos):
    files, (a, b) = demos
    frame = _frame(a, "grasp_cube_1")
    lab = label_pair(a, b, frame, radius=0.05)
    pose_a = _object_pose(files[0], lab.region_a, a.decisions[frame]["step"])
    pose_b = _object_pose(files[1], lab.region_b, b.decisions[frame]["step"])
    in_a = _to_frame(a.decisions[frame]["xyz"][lab.pairs[:, 0]], pose_a)
    in_b = _to_frame(b.decisions[frame]["xyz"][lab.pairs[:, 1]], pose_b)
    # a cube looks the same turned by 90 degrees about z, and two demos may grasp it across different faces
    gaps = []
    for quarter in range(4):
        c, s = np.cos(quarter * np.pi / 2), np.sin(quarter * np.pi / 2)
        turned = in_a.numpy() @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
        gaps.append(np.linalg.norm(turned - in_b.numpy(), axis=1))
    gap = min(gaps, key=np.median)
    assert np.median(gap) < 0.01 and gap.max() < 0.05, "matched points lie at the same place on the object"


def test_held_objects_follow_the_true_events(demos):
    _, (a, _) = demos
    first_grasp = next(e for e in a.events if e["type"] == "grasp")
    assert held_objects(a, first_grasp["step"] - 1) == set()
    assert held_objects(a, first_grasp["step"]) == {first_grasp["object"]}


def test_labelling_refuses_mismatched_frames(demos):
    _, (a, b) = demos
    with pytest.raises(LabelError, match="no next waypoint"):
        label_pair(a, b, len(a.decisions) - 1)


def test_labels_cli_writes_a_plot(demos, tmp_path):
    files, _ = demos
    png = tmp_path / "labels.png"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "manilong_ms",
            "labels",
            "--demo",
            str(files[0]),
            "--demo",
            str(files[1]),
            "--step",
            "1",
            "--plot",
            str(png),
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert '"region_a": "target_cube_0"' in res.stdout and png.stat().st_size > 10_000
