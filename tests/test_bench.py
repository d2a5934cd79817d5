import pytest
import torch

from manilong_ms.eval.bench import GpuBench, SimBench


@pytest.mark.slow
def test_sim_bench_reports_ratios_to_pickcube_measured_in_the_same_run():
    report = SimBench(tasks=["ManiLong-StackBlocks-v1"], steps=5, captures=1, rounds=1).run()
    ref = report["reference"]
    assert ref["task"] == "PickCube-v1" and ref["steps_per_second"] > 0 and ref["seconds_per_capture"] > 0
    (row,) = report["tasks"]
    # one round: the one reference measured beside the task is the run's reference
    assert row["steps_ratio_to_reference"] == pytest.approx(row["steps_per_second"] / ref["steps_per_second"])
    assert row["capture_ratio_to_reference"] == pytest.approx(row["seconds_per_capture"] / ref["seconds_per_capture"])


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the behaviour without CUDA")
def test_gpu_check_skips_cleanly_without_cuda(capsys):
    report = GpuBench(num_envs=4, steps=2).run()
    assert "skipped" in report and "CUDA" in capsys.readouterr().out


@pytest.mark.slow
def test_generate_bench_reports_demos_per_minute_with_and_without_point_clouds():
    from manilong_ms.eval.bench import GenerateBench

    (row,) = GenerateBench(tasks=["ManiLong-OpenDrawer-v1"], demos=1).run()["tasks"]
    assert row["demos_per_minute_with_point_clouds"] > 0 and row["demos_per_minute_without_point_clouds"] > 0
