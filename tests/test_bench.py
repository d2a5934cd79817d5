import pytest
import torch

from manilong_ms.eval.bench import GpuBench, SimBench, _make, _replay_steps_per_second, _solver_actions


@pytest.mark.slow
def test_sim_bench_reports_ratios_to_pickcube_measured_in_the_same_run():
    report = SimBench(tasks=["ManiLong-StackBlocks-v1"], steps=5, captures=1, rounds=1).run()
    ref = report["reference"]
    assert ref["task"] == "PickCube-v1" and ref["steps_per_second"] > 0 and ref["seconds_per_capture"] > 0
    (row,) = report["tasks"]
    # one round: the one reference measured beside the task is the run's reference
    assert row["steps_ratio_to_reference"] == pytest.approx(row["steps_per_second"] / ref["steps_per_second"])
    assert row["capture_ratio_to_reference"] == pytest.approx(row["seconds_per_capture"] / ref["seconds_per_capture"])


@pytest.mark.slow
def test_sim_bench_while_solving_times_a_replay_that_solves_the_task():
    """The solving figure replays the scripted solution's actions on the same layout: the replay must end solved
    (a replay that diverged would time an arm waving in the air), and the bench reports it per task."""
    env = _make("ManiLong-OpenDrawer-v1", "pd_joint_pos", obs_mode="state_dict")
    actions = _solver_actions(env, 0)
    assert _replay_steps_per_second(env, actions, 0) > 0
    assert bool(env.unwrapped.evaluate()["success"][0])
    env.close()
    report = SimBench(tasks=["ManiLong-OpenDrawer-v1"], steps=5, captures=1, rounds=1, while_solving=True).run()
    (row,) = report["tasks"]
    assert row["solving_steps"] == len(actions) and row["solving_ratio_to_reference"] > 0


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the behaviour without CUDA")
def test_gpu_check_skips_cleanly_without_cuda(capsys):
    report = GpuBench(num_envs=4, steps=2).run()
    assert "skipped" in report and "CUDA" in capsys.readouterr().out


@pytest.mark.slow
def test_generate_bench_reports_demos_per_minute_with_and_without_point_clouds():
    from manilong_ms.eval.bench import GenerateBench

    (row,) = GenerateBench(tasks=["ManiLong-OpenDrawer-v1"], demos=1).run()["tasks"]
    assert row["demos_per_minute_with_point_clouds"] > 0 and row["demos_per_minute_without_point_clouds"] > 0
