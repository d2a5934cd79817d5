import pytest

from manilong_ms.eval.model_bench import ModelsBench


@pytest.mark.slow
def test_models_bench_reports_every_network_and_kernels_against_their_references():
    report = ModelsBench(sizes=["tiny"], points=600, repeats=1).run()
    rows = {r["network"]: r for r in report["networks"] if r["device"] == "cpu"}
    assert sorted(rows) == ["backbone", "matching", "region", "routing"]
    for r in rows.values():
        assert r["parameters"] > 0 and 0 < r["forward_seconds"] and 0 < r["forward_backward_seconds"]
    # the region and matching networks hold a backbone of their own, so they are larger than it
    assert rows["region"]["parameters"] > rows["backbone"]["parameters"]
    kernels = {k["kernel"]: k for k in report["kernels"] if k["device"] == "cpu"}
    conv = kernels["sparse_conv"]
    assert conv["max_abs_difference"] < 1e-4  # the dense reference computes the same convolution
    assert conv["ratio_to_reference"] == pytest.approx(conv["seconds"] / conv["reference_seconds"])
    assert kernels["patch_attention"]["reference_seconds"] > 0


def test_models_bench_rejects_an_unknown_size():
    with pytest.raises(ValueError, match="unknown backbone size"):
        ModelsBench(sizes=["huge"]).run()
