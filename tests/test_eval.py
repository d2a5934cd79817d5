import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.cli import generate
from manilong_ms.datasets import env_and_planner
from manilong_ms.demos import DemoError, load_demo, make_demo_env
from manilong_ms.eval.evaluate import EvalRun, evaluate_policy
from manilong_ms.eval.protocol import EpisodeResult, Protocol
from manilong_ms.eval.report import ReportError, average_ranks, render
from manilong_ms.eval.rollout import run_episode
from manilong_ms.eval.run_folder import RunFolderError, one_shot_demos
from manilong_ms.eval.summary import summarize
from manilong_ms.observation import Observation
from manilong_ms.policy.base import IN_RESET, PERCEPTION, Action, Policy
from manilong_ms.policy.oracle import OraclePolicy
from manilong_ms.policy.replay import ReplayPolicy
from manilong_ms.tasks.execution import lockstep
from manilong_ms.usage import UsageError

TASK = "ManiLong-OpenDrawer-v1"


@pytest.fixture(scope="module")
def demo_path(oneshot_data):
    return oneshot_data(TASK) / TASK / "oneshot" / "episode_000000.h5"


class GarbagePolicy(Policy):
    """Asks for poses far out of reach, then NaN."""

    name = "garbage"

    def reset(self, demo):
        self.calls = 0

    def act(self, obs, segmentation=None):
        self.calls += 1
        pose = np.eye(4)
        pose[:3, 3] = [5.0, 5.0, 5.0] if self.calls == 1 else np.nan
        return Action(pose, gripper_open=True, collision=True)


class SpyPolicy(ReplayPolicy):
    name = "spy"

    def reset(self, demo):
        super().reset(demo)
        self.seen = []

    def act(self, obs, segmentation=None):
        self.seen.append(obs)
        return super().act(obs)


@pytest.mark.slow
def test_garbage_poses_fail_the_episode_without_crashing_the_run(demo_path):
    env, planner = env_and_planner(TASK, video=False)
    demo = load_demo(demo_path)
    protocol = Protocol(seeds=1, trials=2, budget=3)
    bad = run_episode(env, planner, GarbagePolicy(), demo, TASK, 0, 0, protocol)
    assert not bad.success and bad.planner_failures == 1 and bad.failure.startswith("planner:")
    broken = ReplayPolicy()
    broken.reset = lambda demo: 1 / 0
    crashed = run_episode(env, planner, broken, demo, TASK, 0, 0, protocol)
    assert crashed.failure.startswith("ZeroDivisionError") and crashed.decisions == 0 and not crashed.success
    # the same env goes on to the next episode
    good = run_episode(env, planner, ReplayPolicy(), demo, TASK, 0, 1, protocol)
    assert good.decisions == 3 and good.failure == ""


class SweepPolicy(Policy):
    """Knocks everything off the table (moves every object out of the workspace), then stays where it is."""

    name = "sweep"

    def __init__(self, base):
        self.base = base

    def reset(self, demo):
        self.calls = 0

    def act(self, obs, segmentation=None):
        self.calls += 1
        away = Pose.create_from_pq(torch.tensor([[0.0, -2.0, 0.5]]))
        for name, actor in self.base.scene.actors.items():
            if name not in ("table", "ground"):
                actor.set_pose(away)
        for articulation in self.base.scene.articulations.values():
            if articulation is not self.base.agent.robot:
                articulation.set_root_pose(away)
        return Action(obs.tcp_pose, gripper_open=True, collision=True)


@pytest.mark.slow
def test_an_empty_workspace_ends_the_episode_with_its_reason(demo_path):
    env, planner = env_and_planner(TASK, video=False)
    sweep = SweepPolicy(env.unwrapped)
    result = run_episode(env, planner, sweep, load_demo(demo_path), TASK, 0, 0, Protocol(seeds=1, trials=1, budget=3))
    obs, seg = env.unwrapped.observe()
    assert obs.xyz.shape == (0, 3) and obs.rgb.shape == (0, 3) and seg.ids.shape == (0,)
    assert sweep.calls == 1 and result.decisions == 1 and not result.success
    assert result.failure == "observe: decision 2: no point of the scene in the workspace (all left it)"


@pytest.mark.slow
def test_the_policy_sees_observations_without_segmentation_and_seeds_reproduce(demo_path):
    env, planner = env_and_planner(TASK, video=False)
    demo = load_demo(demo_path)
    protocol = Protocol(seeds=1, trials=1, budget=2)
    spy = SpyPolicy()
    first = run_episode(env, planner, spy, demo, TASK, 0, 0, protocol)
    assert spy.seen and all(type(o) is Observation for o in spy.seen)
    assert not any("seg" in f.name or "id" in f.name for f in dataclasses.fields(Observation))
    xyz = spy.seen[0].xyz.copy()
    again = run_episode(env, planner, spy, demo, TASK, 0, 0, protocol)
    np.testing.assert_allclose(spy.seen[0].xyz, xyz, atol=2e-3)  # same seed, same layout
    assert first.env_seed == again.env_seed and first.success == again.success
    other = run_episode(env, planner, spy, demo, TASK, 1, 0, protocol)
    assert other.env_seed != first.env_seed


@pytest.mark.slow
def test_results_schema_and_resume(demo_path, tmp_path):
    protocol = Protocol(seeds=2, trials=1, budget=2, videos=1)
    demos = {TASK: {load_demo(demo_path).reset_options["variation"]: demo_path}}
    results = evaluate_policy(EvalRun("replay", ReplayPolicy, demos, tmp_path, protocol))
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert runs and list(runs[0].glob("*.wandb")), "the evaluation is logged to an offline wandb run"
    (video,) = (tmp_path / "videos").glob("*.mp4")  # the first trial of seed 0 only
    assert video.name.startswith(f"{TASK}_var{min(demos[TASK])}_seed0_trial0_") and video.stat().st_size > 1000
    assert list(runs[0].glob("files/media/videos/**/*.mp4"))
    row = results["tasks"][TASK]
    assert set(row) >= {"success_mean", "success_std", "per_seed", "interactions_mean", "planner_failures"}
    assert len(row["per_seed"]) == 2 and row["episodes"] == 2
    assert set(row["seconds_per_decision"]) == {"observe", "policy", "planning", "execution"}
    assert all(v >= 0 for v in row["seconds_per_decision"].values())
    episode = json.loads((tmp_path / "episodes.jsonl").read_text().splitlines()[0])
    assert sum(episode["timing"].values()) <= episode["seconds"] + 1e-6
    assert results["summary"]["sh_mean"] == row["success_mean"] and results["summary"]["lh_mean"] is None
    assert (
        results["protocol"] == dict(seeds=2, trials=1, budget=2, videos=1, all_variations=False)
        and "mani_skill" in results["versions"]
    )
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    again = evaluate_policy(EvalRun("replay", ReplayPolicy, demos, tmp_path, protocol, wandb_mode="disabled"))
    assert (tmp_path / "episodes.jsonl").read_text().splitlines() == lines, "finished episodes are not rerun"
    assert again["tasks"] == results["tasks"]
    assert json.loads((tmp_path / "results.json").read_text())["policy"] == "replay"
    with pytest.raises(RunFolderError, match="another run"):  # its episodes would be counted as the oracle's
        evaluate_policy(EvalRun("oracle", OraclePolicy, demos, tmp_path, protocol, wandb_mode="disabled"))
    with pytest.raises(RunFolderError, match='"budget": 2'):
        evaluate_policy(
            EvalRun("replay", ReplayPolicy, demos, tmp_path, Protocol(2, 1, budget=5), wandb_mode="disabled")
        )


def test_the_evaluation_arguments_are_one_dataclass_stored_verbatim_in_run_json(tmp_path):
    import tyro

    from manilong_ms.eval.config import EvalConfig
    from manilong_ms.eval.run_folder import claim_folder

    args = ["--policy", "manilong", "--out", str(tmp_path / "run"), "--data", str(tmp_path), "--suite", "slice"]
    cfg = tyro.cli(EvalConfig, args=[*args, "--matcher", "registration", "--seeds", "2", "--no-positioning"])
    assert cfg.protocol() == Protocol(seeds=2, trials=25, budget=0, videos=1)
    assert cfg.policy_options().estimator == "registration" and cfg.policy_options().positioning is False
    identity = dict(policy=cfg.policy, config=cfg.policy_config(), budget=cfg.budget)
    claim_folder(cfg.out, identity, cfg.as_json())
    stored = json.loads((cfg.out / "run.json").read_text())["arguments"]
    paths = {k: Path(v) for k, v in stored.items() if k in ("out", "data")}
    assert EvalConfig(**stored | paths) == cfg, "run.json holds every argument as given"
    more = dataclasses.replace(cfg, seeds=5, workers=2)  # more seeds into the same run: resumed
    claim_folder(more.out, dict(identity), more.as_json())
    assert json.loads((cfg.out / "run.json").read_text())["arguments"]["seeds"] == 5
    learned = dataclasses.replace(cfg, matcher="learned")
    with pytest.raises(RunFolderError, match="another run"):
        claim_folder(cfg.out, dict(policy=cfg.policy, config=learned.policy_config(), budget=0), learned.as_json())


@pytest.mark.slow
def test_the_demo_evaluates_each_of_its_policies_and_says_what_to_expect(oneshot_data, tmp_path, capsys):
    """``make demo`` on one layout of a short-horizon task (its demonstration already recorded)."""
    import shutil

    from manilong_ms.cli import DEMO_POLICIES, demo

    out = tmp_path / "demo"
    shutil.copytree(oneshot_data(TASK), out)
    demo(out=out, task=TASK, trials=1)
    printed = capsys.readouterr().out
    for policy in DEMO_POLICIES:
        run = json.loads((out / "eval" / policy / "run.json").read_text())
        assert run["policy"] == policy and run["arguments"]["trials"] == 1 and run["arguments"]["tasks"] == [TASK]
        assert f"  {policy} " in printed and "expected" in printed
    assert (out / "eval" / "report.md").exists() and "report:" in printed


def test_every_demo_policy_has_a_stored_run_of_the_demo_task_and_the_learned_recipe_is_not_the_default():
    from manilong_ms.cli import DEMO_POLICIES, DEMO_TASK
    from manilong_ms.eval.expected import stored_run

    for policy in DEMO_POLICIES:
        found = stored_run(policy, DEMO_TASK)
        assert found is not None, f"make demo would have nothing to compare {policy} with"
    folder, _ = stored_run("manilong", DEMO_TASK)
    config = json.loads((folder / "results.json").read_text())["config"]
    assert (config["matcher"], config["regions"]) == ("registration", "contact"), folder


@pytest.fixture(scope="module")
def variation_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("variations")
    generate(TASK, split="variations", out=out)  # one demonstration per variation
    return out


@pytest.mark.slow
def test_all_variations_evaluates_each_with_its_own_demonstration_on_the_same_layouts(variation_data, tmp_path):
    demos = {TASK: one_shot_demos(variation_data, TASK, all_variations=True)}
    assert sorted(demos[TASK]) == [0, 1, 2] and demos[TASK][2].parent.name == "variations"
    protocol = Protocol(seeds=1, trials=2, budget=1, all_variations=True)
    results = evaluate_policy(
        EvalRun("replay", ReplayPolicy, demos, tmp_path, protocol, workers=0, wandb_mode="disabled")
    )
    rows = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert sorted((r["variation"], r["trial"]) for r in rows) == [(v, t) for v in range(3) for t in range(2)]
    layouts = {v: sorted(r["env_seed"] for r in rows if r["variation"] == v) for v in range(3)}
    assert layouts[0] == layouts[1] == layouts[2] and len(set(layouts[0])) == 2
    row = results["tasks"][TASK]
    assert row["episodes"] == 6 and set(row["per_variation"]) == {"0", "1", "2"}
    assert row["per_seed"] == [np.mean([r["success"] for r in rows])], "a seed's rate pools the variations"
    text = render([tmp_path], tmp_path / "report")
    assert f"| {TASK} | 2 (top) | {100 * row['per_variation']['2']:.1f} |" in text
    assert "| task | variation |" not in render([_fake_results("single", {TASK: [True]}, tmp_path)], tmp_path / "r")


@pytest.mark.slow
def test_a_missing_variation_demonstration_is_named(variation_data, tmp_path):
    import shutil

    shutil.copytree(variation_data, tmp_path / "data")
    split = tmp_path / "data" / TASK / "variations"
    (split / "episode_000001.h5").unlink()
    with pytest.raises(DemoError, match=r"1 one-shot demonstration\(s\) missing, e.g. .*episode_000001.h5"):
        one_shot_demos(tmp_path / "data", TASK, all_variations=True)
    for ext in ("h5", "json"):  # variation 0's demonstration where variation 1's belongs
        shutil.copy(split / f"episode_000000.{ext}", split / f"episode_000001.{ext}")
    with pytest.raises(DemoError, match="episode_000001.h5 shows variation 0, not 1"):
        one_shot_demos(tmp_path / "data", TASK, all_variations=True)
    with pytest.raises(UsageError, match="has 3 variations, not 5"):
        generate(TASK, split="variations", num_demos=5, out=tmp_path / "more")


def _fake_results(policy: str, rates: dict[str, list[bool]], tmp_path):
    rows = [
        dataclasses.asdict(EpisodeResult(task, policy, s, 0, s, ok, 5, 3 * ok, 0, variation=0, seconds=1.0))
        for task, oks in rates.items()
        for s, ok in enumerate(oks)
    ]
    demos = {task: {0: tmp_path / "demo.h5"} for task in rates}
    out = tmp_path / policy
    out.mkdir(parents=True)
    (out / "results.json").write_text(json.dumps(summarize(policy, rows, demos, Protocol(seeds=2, trials=1), {})))
    return out


def test_runs_of_one_policy_evaluated_apart_are_one_column(tmp_path):
    sh, lh = "ManiLong-OpenDrawer-v1", "ManiLong-StackBlocks-v1"
    runs = [
        _fake_results("manilong", {sh: [True, False]}, tmp_path / "sh"),
        _fake_results("manilong", {lh: [False, False]}, tmp_path / "lh"),
        _fake_results("replay", {sh: [False, False], lh: [False, False]}, tmp_path / "both"),
    ]
    text = render(runs, tmp_path / "report")
    assert "| task | level | manilong | replay | paper ManiLong-Shot | paper IMOP |" in text
    assert "| **sh mean** | | 50.0 | 0.0 | 100.0 | 100.0 | 74.0 | 89.6 | 92.8 |" in text
    assert "| **lh mean** | | 0.0 | 0.0 | 8.0 | 1.3 | 0.0 | 0.0 | 0.0 |" in text
    assert "| **average rank** | | 1.00 | 2.00 | 1.50 | 1.50 | 5.00 | 4.00 | 3.00 |" in text, "SH: OpenDrawer's"
    assert "| **average rank** | | 1.50 | 1.50 | 1.00 | 2.00 | 4.00 | 4.00 | 4.00 |" in text, "LH: StackBlocks' tie"
    assert "| SH mean |" not in text, "SH has one row"
    ablation = _fake_results("manilong", {sh: [False, False]}, tmp_path / "ablation")
    stored = json.loads((ablation / "results.json").read_text())
    (ablation / "results.json").write_text(json.dumps(dict(stored, config=dict(positioning=False))))
    text = render([*runs, ablation], tmp_path / "report")
    assert "| task | level | manilong | replay | manilong-no-positioning |" in text, "an ablation is its own column"
    assert "| **average rank** | | 1.00 | 2.50 | 2.50 |" in text, "ranked where all have a result"
    assert "| **average rank (0 shared tasks)** | | - | - | - | 1.00 |" in text, "no LH result of the ablation"
    with pytest.raises(ReportError, match="ManiLong-OpenDrawer-v1 is in two runs of manilong"):
        render([runs[0], _fake_results("manilong", {sh: [True, True]}, tmp_path / "again")], tmp_path / "r")
    longer = json.loads((runs[1] / "results.json").read_text())
    (runs[1] / "results.json").write_text(json.dumps(dict(longer, protocol=dict(longer["protocol"], trials=9))))
    with pytest.raises(ReportError, match="differ in protocol"):
        render(runs[:2], tmp_path / "r")


def test_a_run_without_a_success_or_failure_on_video_reruns_the_first_one(tmp_path):
    from manilong_ms.eval.evaluate import _missing_videos

    outcomes = {(0, 0): False, (0, 1): False, (1, 0): True, (1, 1): True}
    rows = [EpisodeResult(TASK, "replay", s, t, 0, ok, 1, 0, 0, variation=2) for (s, t), ok in outcomes.items()]
    (tmp_path / "episodes.jsonl").write_text("".join(json.dumps(dataclasses.asdict(r)) + "\n" for r in rows))
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / f"{TASK}_var2_seed0_trial0_failure.mp4").write_bytes(b"")
    demos = {TASK: {2: tmp_path / "demo.h5"}}
    protocol = Protocol(seeds=2, trials=2, videos=1)
    (job,) = _missing_videos(tmp_path, demos, protocol)
    assert job == (TASK, str(tmp_path / "demo.h5"), 1, 0, protocol, str(tmp_path / "videos")), "the first success"
    (tmp_path / "videos" / f"{TASK}_var2_seed1_trial0_success.mp4").write_bytes(b"")
    assert _missing_videos(tmp_path, demos, protocol) == []
    assert _missing_videos(tmp_path, demos, Protocol(seeds=2, trials=2, videos=0)) == []


def test_average_rank_shares_ties():
    runs = [dict(tasks={"t": dict(success_mean=0.5)}), dict(tasks={"t": dict(success_mean=0.5)})]
    assert average_ranks(runs, ["t"]) == [1.5, 1.5]


@pytest.mark.slow
def test_manilong_policy_with_the_default_checkpoints_gives_proper_poses(demo_path):
    from manilong_ms.policy.manilong import MIN_REGION_POINTS, ManiLongShotPolicy

    env, planner = env_and_planner(TASK, video=False)
    demo = load_demo(demo_path)
    policy = ManiLongShotPolicy()
    policy.reset(demo)
    assert policy.regions.shape[0] == len(demo.decisions) - 1
    assert bool((policy.regions.sum(1) >= MIN_REGION_POINTS).all())
    env.reset(seed=123, options=demo.reset_options)
    obs, _ = env.unwrapped.observe()
    action = policy.act(obs)
    assert action is not None and 0 <= action.demo_step < len(demo.decisions) - 1
    R = action.pose[:3, :3]
    assert np.all(np.isfinite(action.pose)) and np.allclose(R @ R.T, np.eye(3), atol=1e-4)
    assert np.linalg.det(R) > 0 and np.abs(action.pose[:3, 3]).max() < 2.0
    with pytest.raises(TypeError, match="Observation"):
        policy.act((obs, None))
    result = run_episode(env, planner, policy, demo, TASK, 0, 0, Protocol(seeds=1, trials=1, budget=3))
    assert result.decisions >= 1 and "Error" not in result.failure, result.failure


@pytest.mark.slow
def test_manilong_policy_takes_its_phases_from_the_vlm_when_asked(demo_path):
    from test_vlm import FakeEndpoint

    from manilong_ms.decompose import STAGES, decompose_rules
    from manilong_ms.frames import demo_signals
    from manilong_ms.policy.manilong import ManiLongShotPolicy
    from manilong_ms.vlm import VLMConfig

    demo = load_demo(demo_path)
    rules = decompose_rules(*demo_signals(demo)).phases
    first_frame = demo.decisions[1]["step"]
    assert rules[0].stage == "pre-contact" and rules[0].start < first_frame <= rules[0].end
    # a VLM that ends the approach after one step: frame 1 falls into its grasping phase
    answer = [dict(stage=p.stage, start=p.start, end=p.end, reason="r") for p in rules]
    answer[0]["end"], answer[1]["start"] = 1, 2
    endpoint = FakeEndpoint(answer)
    try:
        vlm = ManiLongShotPolicy(decompose="vlm", vlm=VLMConfig(base_url=endpoint.url, model="m", timeout=10))
        vlm.reset(demo)
    finally:
        endpoint.close()
    ruled = ManiLongShotPolicy()
    ruled.reset(demo)
    assert vlm.name == "manilong-vlm" and len(endpoint.requests) == 1
    assert int(ruled.demo["phase"][1]) == STAGES.index("pre-contact")
    assert int(vlm.demo["phase"][1]) == STAGES.index("grasping")


@pytest.mark.slow
def test_bench_eval_splits_the_time_per_decision_for_each_policy(demo_path, tmp_path):
    from manilong_ms.eval.eval_bench import EvalBench

    data = demo_path.parent.parent.parent
    report = EvalBench(task=TASK, data=data, episodes=1, workers=0, budget=3, out=tmp_path / "bench.json").run()
    assert json.loads((tmp_path / "bench.json").read_text()) == json.loads(json.dumps(report)), "kept on disk"
    rows = {r["policy"]: r for r in report["rows"]}
    assert sorted(rows) == ["imop", "manilong", "oracle", "replay"]
    for r in rows.values():
        assert r["episodes"] == 1 and r["episodes_per_minute"] > 0
        assert set(r["seconds_per_decision"]) == {"observe", "policy", "planning", "execution"}
    assert rows["manilong"]["seconds_per_decision"]["policy"] > rows["replay"]["seconds_per_decision"]["policy"]
    assert all(r["device"] == "cpu" for r in rows.values()) and report["cuda"].startswith("skipped: no CUDA")
    assert report["tasks"] == [TASK] and "projection" not in report, "one task projects nothing"
    mine, imop = rows["manilong"]["perception_per_decision"], rows["imop"]["perception_per_decision"]
    assert set(mine) == set(imop) == set(PERCEPTION) and rows["replay"]["perception_per_decision"] == {}
    assert mine["routing"] > imop["routing"], "IMOP takes the demo steps in order: no router"
    in_act = sum(v for k, v in mine.items() if k not in IN_RESET)
    assert 0 < in_act <= rows["manilong"]["seconds_per_decision"]["policy"] + 1e-6


def test_the_full_protocol_projection_adds_every_tasks_episodes_at_its_measured_rate():
    from manilong_ms.eval.eval_bench import projection

    def row(task, seconds, per_minute, device="cpu", num_envs=0):
        setup = dict(policy="oracle", matcher=None, device=device, num_envs=num_envs)
        setup["seconds_per_decision"] = dict(policy=0.1, observe=seconds or 1.0)
        return dict(setup, task=task, seconds_per_episode=seconds, episodes_per_minute=per_minute)

    rows = [row("a", 10.0, 3.0), row("b", 30.0, 1.0)] + [row(t, None, n, "cuda", 64) for t, n in (("a", 60), ("b", 30))]
    cpu, cuda = projection(rows, Protocol(seeds=5, trials=25), workers=2)
    assert (cpu["episodes"], cpu["workers"]) == (250, 2)
    assert cpu["hours"] == pytest.approx(125 * (10 + 30) / 2 / 3600), "the episodes' own time, two at once"
    assert cpu["serial_hours"] == pytest.approx(2 * cpu["hours"])
    assert cpu["seconds_per_decision"] == pytest.approx(dict(policy=0.1, observe=20.0)), "each part's mean"
    assert cuda["hours"] == pytest.approx((125 / 60 + 125 / 30) / 60) and cuda["num_envs"] == 64


def test_the_committed_slice_results_render(tmp_path):
    """The README's table comes from results/slice-oneshot; the stored results.json files still render."""
    from pathlib import Path

    root = Path(__file__).parent.parent / "results"
    policies = ("manilong", "imop", "replay", "oracle")
    runs = [root / part / p for p in policies for part in ("slice-oneshot", "slice-oneshot-sh")]
    text = render(runs, tmp_path)
    learned = "manilong-learned-no-relative-moves-network-regions"  # the paper's recipe
    assert f"| task | level | {learned} | imop | replay | oracle (privileged) | paper ManiLong-Shot |" in text
    assert text.count("| ManiLong-") == 14, "7 tasks in the success table and 7 in the interactions table"
    assert f"Episodes per run: {learned} 875, imop 875, replay 875, oracle (privileged) 875" in text
    # the paper's means over the same three SH tasks: ManiLong-Shot, IMOP, RVT2, 3DDA, ARP
    assert "| **sh mean** | | 7.2 | 13.3 | 8.3 | 100.0 | 98.9 | 77.1 | 91.0 | 94.1 | 95.5 |" in text


def test_lockstep_holds_the_last_target_of_shorter_paths_and_the_pose_of_envs_without_one():
    hold = np.arange(3 * 7, dtype=float).reshape(3, 7)
    short, long = np.full((2, 7), 1.0), np.stack([np.full(7, 10.0 + k) for k in range(4)])
    targets = lockstep({0: short, 2: long}, hold)
    assert targets.shape == (4, 3, 7)
    np.testing.assert_array_equal(targets[:, 0], [short[0], short[1], short[1], short[1]])
    np.testing.assert_array_equal(targets[:, 1], np.repeat(hold[1][None], 4, 0))
    np.testing.assert_array_equal(targets[:, 2], long)
    assert lockstep({}, hold).shape == (0, 3, 7)


@pytest.mark.slow
def test_batched_lockstep_rollouts_match_the_worker_pool_and_contain_a_failing_episode(demo_path, tmp_path):
    from manilong_ms.eval.batches import ProcessBatch
    from manilong_ms.eval.rollout import run_batch
    from manilong_ms.policy import policy_factory
    from manilong_ms.tasks.execution import Motion, PlannerPool, PlanRequest

    demo = load_demo(demo_path)
    demos = {TASK: {demo.reset_options["variation"]: demo_path}}
    protocol = Protocol(seeds=1, trials=3, videos=1)
    oracle = policy_factory("oracle")
    single = dataclasses.replace(protocol, videos=0)
    evaluate_policy(EvalRun("oracle", oracle, demos, tmp_path / "single", single, workers=0, wandb_mode="disabled"))
    batched = evaluate_policy(  # 3 episodes in batches of 2: the second batch has a spare env
        EvalRun(
            "oracle",
            oracle,
            demos,
            tmp_path / "batched",
            protocol,
            workers=0,
            num_envs=2,
            backend="cpu",
            wandb_mode="disabled",
        )
    )

    def rows(run: str) -> list[tuple]:
        lines = (tmp_path / run / "episodes.jsonl").read_text().splitlines()
        keys = ("trial", "env_seed", "success", "decisions", "interactions")
        return sorted(tuple(r[k] for k in keys) for r in map(json.loads, lines))

    assert rows("batched") == rows("single") and batched["tasks"][TASK]["success_mean"] > 0
    assert "physx_cpu" in batched["simulator"]
    assert list((tmp_path / "batched" / "videos").glob(f"{TASK}_var*_success.mp4")), "its first success, re-rendered"

    batch = ProcessBatch(TASK, 2)
    planners = PlannerPool(batch.planner_arguments(), 0)
    short = Protocol(seeds=1, trials=2, budget=2)
    try:
        spy = SpyPolicy()
        bad, good = run_batch(batch, planners, [GarbagePolicy(), spy], demo, TASK, [(0, 0), (0, 1)], short)
        assert len(spy.seen) == 2 and all(type(o) is Observation for o in spy.seen), "no segmentation in a batch"
        qpos, tcp_q = batch.state()
        (crashed,) = planners.plan([PlanRequest(qpos[0], tcp_q[0], [], Motion((None,)))])
        assert not crashed.success and crashed.reason.startswith("AttributeError"), "a crash is that plan's failure"
    finally:
        planners.close()
        batch.close()
    assert bad.failure.startswith("planner:") and bad.planner_failures == 1 and not bad.success
    assert good.failure == "" and good.decisions == 2, "the other episode of the batch goes on"


@pytest.mark.slow
def test_an_episode_does_not_depend_on_the_episodes_its_env_ran_before(tmp_path):
    """A plain reset keeps PhysX contact state: CloseJar's seed 0 / trial 1 moved by 3 mm after the grasp when
    trial 5 ran in between. Every single-env episode starts from a rebuilt scene."""
    task = "ManiLong-CloseJar-v1"
    generate(task, num_demos=1, split="oneshot", out=tmp_path)
    demo = load_demo(tmp_path / task / "oneshot" / "episode_000000.h5")
    protocol = Protocol(seeds=1, trials=10)
    fresh = make_demo_env(task)
    fresh.reset(seed=0)
    first = run_episode(fresh, MotionPlanner.for_env(fresh), OraclePolicy(), demo, task, 0, 1, protocol)
    env, planner = env_and_planner(task, video=False)  # it recorded the demonstration
    run_episode(env, planner, OraclePolicy(), demo, task, 0, 5, protocol)
    again = run_episode(env, planner, OraclePolicy(), demo, task, 0, 1, protocol)
    assert first.success and first.decisions == again.decisions
    assert np.array_equal([a["pose"] for a in first.actions], [a["pose"] for a in again.actions])


@pytest.mark.slow
def test_torchrun_ranks_share_the_episodes_resume_and_merge_into_the_single_process_results(demo_path, tmp_path):
    """Two gloo ranks on CPU: each runs its share, an episode a rank finished before is not rerun, rank 0 merges
    the logs into one episodes.jsonl and writes the results a single process gives for the same seeds."""
    import shutil
    import subprocess
    import sys

    from manilong_ms.eval.config import EvalConfig

    data = demo_path.parents[2]
    args = dict(policy="oracle", tasks=[TASK], data=data, seeds=1, trials=3, workers=0, videos=0)
    single = EvalConfig(out=tmp_path / "single", wandb_mode="disabled", **args)
    expected = evaluate_policy(single.eval_run({TASK: one_shot_demos(data, TASK)}))
    rows = [json.loads(line) for line in (tmp_path / "single" / "episodes.jsonl").read_text().splitlines()]
    (earlier,) = [r for r in rows if r["trial"] == 2]  # rank 0's share is trials 0 and 2, rank 1's trial 1
    out = tmp_path / "ranks"
    out.mkdir()
    shutil.copy(tmp_path / "single" / "run.json", out / "run.json")
    (out / "episodes.rank0.jsonl").write_text(json.dumps(earlier) + "\n")  # a run stopped after that episode

    bin_dir = Path(sys.executable).parent
    flags = [f"--{k}={v}" for k, v in args.items() if k != "tasks"] + ["--tasks", TASK]
    proc = subprocess.run(
        [str(bin_dir / "torchrun"), "--standalone", "--nproc-per-node", "2", str(bin_dir / "manilong"), "eval"]
        + flags
        + ["--out", str(out), "--wandb-mode", "disabled"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "rank 0 of 2: 1 of its 2 episodes to run" in proc.stderr
    assert "rank 1 of 2: 1 of its 1 episodes to run" in proc.stderr
    assert proc.stdout.count("success") == 1, "rank 0 alone prints the results"
    assert not list(out.glob("episodes.rank*.jsonl")), "the ranks' logs are merged"
    merged = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert sorted(r["trial"] for r in merged) == [0, 1, 2] and merged[0] == earlier, "trial 2 was not rerun"
    keys = ("trial", "env_seed", "success", "decisions", "interactions", "failure")
    assert sorted(tuple(r[k] for k in keys) for r in merged) == sorted(tuple(r[k] for k in keys) for r in rows)
    results = json.loads((out / "results.json").read_text())
    for field_ in ("success_mean", "per_seed", "episodes", "interactions_mean", "planner_failures"):
        assert results["tasks"][TASK][field_] == expected["tasks"][TASK][field_], field_
