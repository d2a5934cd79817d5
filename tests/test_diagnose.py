"""The oracle-driven diagnosis of a learned policy's perception: pose errors, the summary, the shadowed episodes."""

import json

import numpy as np
import pytest
import torch

from manilong_ms.demos import load_demo
from manilong_ms.eval.diagnose import Shadowed, _plot, diagnose, render_diagnosis, summarize_decisions
from manilong_ms.eval.pose_errors import exchanged_references, pose_error, symmetric_pose_error, turned_about
from manilong_ms.eval.protocol import Protocol
from manilong_ms.eval.run_folder import RunFolderError
from manilong_ms.geometry import yaw_shift
from manilong_ms.policy import policy_factory
from manilong_ms.policy.manilong import ManiLongShotPolicy

TASK = "ManiLong-OpenDrawer-v1"


class GripperInputs(ManiLongShotPolicy):
    """ManiLong-Shot, keeping the gripper state it was given at each decision of its last episode."""

    def reset(self, demo):
        super().reset(demo)
        self.inputs = []

    def act(self, obs, segmentation=None):
        self.inputs.append(self.gripper_open)
        return super().act(obs)


def test_pose_errors_count_the_half_turn_of_an_open_gripper_as_the_same_pose():
    reference = yaw_shift(torch.tensor([0.3], dtype=torch.float64), torch.tensor([[0.1, 0.2]]).double())[0].numpy()
    moved = reference.copy()
    moved[:3, 3] += [0.03, 0.0, -0.04]
    assert pose_error(moved, reference, symmetric=False) == pytest.approx((5.0, 0.0), abs=1e-6)
    half_turn = reference @ np.diag([-1.0, -1.0, 1.0, 1.0])
    assert pose_error(half_turn, reference, symmetric=False)[1] == pytest.approx(180.0, abs=1e-4)
    assert pose_error(half_turn, reference, symmetric=True) == pytest.approx((0.0, 0.0), abs=1e-4)
    tilted = reference @ yaw_shift(torch.tensor([np.radians(20.0)]).double(), torch.zeros(1, 2).double())[0].numpy()
    assert pose_error(tilted, reference, symmetric=True)[1] == pytest.approx(20.0, abs=1e-4)


def test_a_pose_off_by_a_turn_of_a_symmetric_object_is_no_error():
    """A grasp of a square block a quarter turn (plus 5 degrees) round, or of a cup at any angle, is as good."""
    center = np.array([0.2, -0.1, 0.02])
    reference = yaw_shift(torch.tensor([0.3]).double(), torch.tensor([[0.2, -0.08]]).double())[0].numpy()
    reference[2, 3] = 0.05
    turned = turned_about(reference, center, np.radians(95.0))
    assert pose_error(turned, reference, symmetric=False)[0] > 2.0
    cm, deg = symmetric_pose_error(turned, reference, False, center, order=4)
    assert cm < 0.5 and deg == pytest.approx(5.0, abs=1e-3)
    assert symmetric_pose_error(turned, reference, False, center, order=0) == pytest.approx((0.0, 0.0), abs=1e-4)
    assert symmetric_pose_error(turned, reference, False, center, order=2)[1] > 80.0, "a half turn is not 95 degrees"


def test_a_grasp_of_an_interchangeable_object_not_yet_used_is_no_error():
    """StackBlocks: any target cube will do, so grasping another unused one is as good as the oracle's; not one
    already moved (stacked), nor a distractor, nor when the oracle's cube itself has moved (it is in the hand)."""
    from manilong_ms.tasks.registry import TASKS

    task = TASKS["ManiLong-StackBlocks-v1"]

    def at(x, y, yaw=0.0):
        return np.array([x, y, 0.025, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])

    start = dict(target_cube_0=at(0.1, 0.0), target_cube_1=at(-0.1, 0.2, 0.4), distractor_cube_0=at(0.0, -0.2))
    grasp = yaw_shift(torch.tensor([0.0]).double(), torch.tensor([[0.1, 0.0]]).double())[0].numpy()
    grasp[2, 3] = 0.03
    refs = dict((o, r) for r, o in exchanged_references(grasp, "target_cube_0", start, start, task))
    assert set(refs) == {"target_cube_0", "target_cube_1"}
    np.testing.assert_allclose(refs["target_cube_1"][:3, 3], [-0.1, 0.2, 0.03], atol=1e-9)
    assert pose_error(refs["target_cube_1"], grasp, False)[1] == pytest.approx(np.degrees(0.4), abs=1e-6)
    stacked = dict(start, target_cube_1=at(0.3, 0.0))
    assert [o for _, o in exchanged_references(grasp, "target_cube_0", stacked, start, task)] == ["target_cube_0"]
    held = dict(start, target_cube_0=at(0.1, 0.0) + [0, 0, 0.1, 0, 0, 0, 0])
    assert [o for _, o in exchanged_references(grasp, "target_cube_0", held, start, task)] == ["target_cube_0"]
    # StackCups: cups 1 and 3 both go into cup 2, in either order; cup 2 is the base
    assert TASKS["ManiLong-StackCups-v1"].interchangeable_with("cup_1", ["cup_1", "cup_2", "cup_3"]) == ["cup_3"]
    assert TASKS["ManiLong-StackCups-v1"].interchangeable_with("cup_2", ["cup_1", "cup_2", "cup_3"]) == []


def test_the_summary_separates_routing_from_matching(tmp_path):
    def row(step, routed, cm, deg, phase="pre-contact", carry="region"):
        return dict(
            step=step,
            routed_step=routed,
            phase=phase,
            translation_cm=cm,
            rotation_deg=deg,
            gripper_agrees=1,
            carry=carry,
        )

    decisions = [row(0, 0, 1.0, 5.0, carry="gripper"), row(1, 1, 3.0, 5.0), row(2, 5, 30.0, 90.0, "post-contact")]
    decisions.append(row(3, 3, 1.5, 30.0))
    decisions.append(dict(row(4, None, None, None), gripper_agrees=False))  # the policy was done early
    s = summarize_decisions(decisions)
    assert s["routing_accuracy"] == pytest.approx(3 / 5) and s["gripper_agreement"] == pytest.approx(4 / 5)
    assert s["all"]["decisions"] == 4 and s["all"]["translation_cm_median"] == pytest.approx(2.25)
    assert s["all"]["within_tolerance"] == pytest.approx(1 / 4), "2 cm and 10 deg both"
    assert s["routed_right"]["decisions"] == 3 and s["routed_right"]["translation_cm_median"] == pytest.approx(1.5)
    assert s["per_phase"]["post-contact"]["rotation_deg_median"] == pytest.approx(90.0)
    assert s["per_phase"]["grasping"] == {"decisions": 0}
    assert s["by_carry"]["region"]["decisions"] == 3 and s["by_carry"]["region"]["within_tolerance"] == 0.0
    assert s["by_carry"]["gripper"]["within_tolerance"] == 1.0 and s["by_carry"]["hold"] == {"decisions": 0}
    _plot([dict(task="T", decisions_shadowed=decisions)], ["T"], tmp_path / "d.png")
    assert (tmp_path / "d.png").stat().st_size > 0
    text = render_diagnosis(dict(policy="manilong", true_regions=False, tasks={"T": s}))
    assert "| T | 4 | 0.60 | 2.2 / 17.5 | 0.25 | 0.25 | 3: 0.00 | 1.5 / 5.0 | 1.5 / 5.0 | - | 30.0 / 90.0 |" in text


@pytest.mark.slow
def test_a_diagnosis_shadows_the_oracle_and_resumes(oneshot_data, tmp_path):
    demos = {TASK: oneshot_data(TASK) / TASK / "oneshot" / "episode_000000.h5"}
    out = tmp_path / "diag"
    made = []

    def make():
        made.append(GripperInputs())
        return made[-1]

    result = diagnose("manilong", make, demos, out, Protocol(seeds=1, trials=1), workers=0)  # here: made is seen
    (row,) = result["tasks"].values()
    episodes = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == 1 and row["episodes"] == 1
    assert row["oracle_success"] == 1.0, "the oracle drives: the learned policy's actions are never executed"
    for ep in episodes:
        assert ep["policy"] == "oracle+manilong" and len(ep["decisions_shadowed"]) == ep["decisions"]
        steps = [d["step"] for d in ep["decisions_shadowed"]]
        assert steps == sorted(steps) and len(set(steps)) == len(steps), "the oracle takes the demo's steps in order"
    assert row["all"]["decisions"] == sum(ep["decisions"] for ep in episodes)
    executed = [a["gripper_open"] for a in episodes[-1]["actions"]]
    assert made[0].inputs == [True, *executed[:-1]], "the policy's gripper input is what was executed, not its own"
    assert 0.0 <= row["routing_accuracy"] <= 1.0 and row["by_carry"]["region"]["translation_cm_median"] > 0.0
    assert (out / "diagnosis.png").stat().st_size > 0
    assert (
        f"| {TASK} | {row['all']['decisions']} | {row['routing_accuracy']:.2f} |" in (out / "diagnosis.md").read_text()
    )
    diagnose("manilong", make, demos, out, Protocol(seeds=1, trials=1), workers=0)
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 1, "a rerun skips finished episodes"
    pooled = diagnose("manilong", policy_factory("manilong"), demos, tmp_path / "pool", Protocol(1, 1), workers=1)
    assert pooled["tasks"] == result["tasks"], "a pool of workers gives the same diagnosis"
    with pytest.raises(RunFolderError, match="another run"):
        diagnose("manilong", make, demos, out, Protocol(seeds=1, trials=1), true_regions=True)

    demo = load_demo(demos[TASK])
    true = Shadowed(GripperInputs(), true_regions=True)
    true.reset(demo)
    predicted = made[0].regions
    assert true.shadow.regions.shape == predicted.shape and not torch.equal(true.shadow.regions, predicted)
    for k, mask in enumerate(true.shadow.regions):
        seg = demo.decisions[k]["seg"][: len(mask)][mask.numpy()]
        names = {demo.id_map[int(i)][0] for i in np.unique(seg)}
        assert len(seg) > 0 and names == {true.oracle.region(k, set(demo.decisions[k]["poses"]))}
    with pytest.raises(TypeError, match="ReplayPolicy"):
        diagnose("replay", policy_factory("replay"), demos, tmp_path / "other", Protocol(seeds=1, trials=1))
