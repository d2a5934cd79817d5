import dataclasses
import json
import math

import pytest
import torch
import tyro

from manilong_ms.checkpoint import CheckpointError, load_checkpoint, load_model
from manilong_ms.cli import generate, validate
from manilong_ms.frames import frame_clouds, previous_collision
from manilong_ms.train.config import NETWORKS, OptimConfig, TrainConfig
from manilong_ms.train.data import TrainingDataError, build_training_data
from manilong_ms.train.objectives import OBJECTIVES, AugmentConfig, augmentation
from manilong_ms.train.trainer import StepSampler, TrainingError, lr_factor, objective_for, train

TASK = "ManiLong-OpenDrawer-v1"
POINTS = 384


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("sh")
    generate(TASK, num_demos=4, out=out, workers=1)
    return out


@pytest.fixture(scope="module")
def tables(dataset):
    return build_training_data(dataset, validation_every=2)  # demos 1 and 3 held out


def _cfg(dataset, out, network, **kw) -> TrainConfig:
    base = TrainConfig(
        data=dataset,
        out=out,
        network=network,
        steps=20,
        batch_size=2,
        points=POINTS,
        validation_every=2,
        val_every=10,
        val_pairs=4,
        ckpt_every=5,
        log_every=5,
        augment=AugmentConfig(enabled=False),
        optim=OptimConfig(warmup=2),
        wandb=dataclasses.replace(TrainConfig.wandb, mode="disabled"),
    )
    return dataclasses.replace(base, **kw)


@pytest.mark.slow
def test_tables_pair_frames_of_the_same_split_and_carry_valid_labels(tables):
    frames, pairs = tables.frames, tables.pairs
    assert tables.meta["tasks"] == [TASK] and tables.meta["validation_every"] == 2
    a, b = pairs["frame_a"], pairs["frame_b"]
    assert torch.equal(frames["validation"][a], frames["validation"][b])
    assert torch.equal(frames["step"][a], frames["step"][b]) and not torch.equal(frames["demo"][a], frames["demo"][b])
    assert len(tables.split(False)) > 0 and len(tables.split(True)) > 0
    assert bool((pairs["region_a"].sum(1) > 0).all())
    match = pairs["match"]
    assert bool((match < frames["xyz"].shape[1]).all()) and bool(((match >= 0) <= pairs["region_a"]).all())
    # the action pose of a frame is the TCP pose of the next one
    nxt = frames["step"] < frames["num_steps"] - 1
    idx = torch.nonzero(nxt).squeeze(1)
    torch.testing.assert_close(frames["action"][idx], frames["tcp"][idx + 1])
    assert set(frames["phase"].tolist()) == {0, 1, 2}


@pytest.mark.slow
def test_rebuilding_reuses_finished_shards(dataset, tables):
    shard = tables.root / "shards" / f"{TASK}.pt"
    before = shard.stat().st_mtime_ns
    (tables.root / "meta.json").unlink()  # as if the build had been interrupted after the shard
    again = build_training_data(dataset, validation_every=2)
    assert shard.stat().st_mtime_ns == before
    assert torch.equal(again.pairs["region_a"], tables.pairs["region_a"])


def test_a_folder_without_manifest_is_refused(tmp_path):
    with pytest.raises(TrainingDataError, match="manifest.json"):
        build_training_data(tmp_path)


@pytest.mark.slow
def test_augmentation_moves_points_and_poses_together(tables):
    index = torch.tensor([0, 3])
    rows = tables.frames[index]
    motion = augmentation(AugmentConfig(), 2, torch.Generator().manual_seed(0))
    still = frame_clouds(
        rows,
        previous_collision(tables.frames, index),
        torch.eye(4, dtype=torch.float64).repeat(2, 1, 1),
        POINTS,
        torch.device("cpu"),
    )
    moved = frame_clouds(rows, previous_collision(tables.frames, index), motion, POINTS, torch.device("cpu"))
    assert not torch.allclose(moved.points.coord, still.points.coord, atol=1e-3)
    # points in the gripper frame do not change when the scene and the gripper move together
    torch.testing.assert_close(moved.points.feat[:, 6:9], still.points.feat[:, 6:9], atol=1e-4, rtol=0)
    angle = torch.atan2(motion[:, 1, 0], motion[:, 0, 0]).abs()
    assert bool((angle <= math.radians(15) + 1e-9).all()) and bool((motion[:, :2, 3].abs() <= 0.125).all())


def test_step_sampler_depends_only_on_seed_and_step_and_shards_ranks():
    s = StepSampler(50, 8, seed=3)
    assert torch.equal(s.indices(17), StepSampler(50, 8, seed=3).indices(17))
    assert not torch.equal(s.indices(17), StepSampler(50, 8, seed=4).indices(17))
    shards = [StepSampler(50, 8, seed=3, rank=r, world=2).indices(17) for r in range(2)]
    assert sorted(torch.cat(shards).tolist()) == sorted(s.indices(17).tolist())
    epoch = torch.cat([s.indices(k) for k in range(6)])  # 6 batches of 8 from 50: no repeats inside an epoch
    assert len(set(epoch.tolist())) == 48


def test_learning_rate_warms_up_then_decays_to_the_final_ratio():
    cfg = OptimConfig(warmup=10, final_lr_ratio=0.01)
    assert lr_factor(0, cfg, 100) == pytest.approx(0.1) and lr_factor(9, cfg, 100) == pytest.approx(1.0)
    assert lr_factor(100, cfg, 100) == pytest.approx(0.01)
    assert lr_factor(40, cfg, 100) > lr_factor(70, cfg, 100)


def _fixed_batch_loss(cfg: TrainConfig, tables, state: dict | None) -> float:
    objective = objective_for(cfg.sized())
    torch.manual_seed(cfg.seed)
    model = objective.build()
    if state is not None:
        model.load_state_dict(state)
    batch = objective.batch(tables, tables.split(False)[:2], None, torch.device("cpu"))
    with torch.no_grad():
        return objective.loss(model, batch).item()


@pytest.mark.slow
@pytest.mark.parametrize("network", NETWORKS)
def test_twenty_steps_lower_the_loss_of_each_network(dataset, tables, tmp_path, network):
    cfg = _cfg(dataset, tmp_path / network, network)
    record = train(cfg, tables)
    assert record["network"] == network and record["validation"]["pairs"] == len(tables.split(True))
    trained = load_checkpoint(tmp_path / network / "last.pt")["model"]
    before, after = _fixed_batch_loss(cfg, tables, None), _fixed_batch_loss(cfg, tables, trained)
    assert after < 0.95 * before, f"{network}: loss {before:.4f} -> {after:.4f}"
    # the run folder: config, CSV log, the exported model with its validation metrics
    assert json.loads((tmp_path / network / "config.json").read_text())["network"] == network
    assert "train,loss" in (tmp_path / network / "metrics.csv").read_text()
    name, model, _ = load_model(tmp_path / network)
    assert name == network and not model.training


@pytest.mark.slow
def test_kill_and_resume_gives_the_parameters_of_an_uninterrupted_run(dataset, tables, tmp_path, monkeypatch):
    cfg = _cfg(dataset, tmp_path / "straight", "region", steps=10)
    train(cfg, tables)
    objective_cls = OBJECTIVES["region"]
    real_loss = objective_cls.loss
    calls = {"n": 0}

    def dying_loss(self, model, batch):
        calls["n"] += 1
        if calls["n"] == 8:  # killed after the checkpoint of step 5, before step 8 finished
            raise KeyboardInterrupt
        return real_loss(self, model, batch)

    monkeypatch.setattr(objective_cls, "loss", dying_loss)
    interrupted = dataclasses.replace(cfg, out=tmp_path / "killed")
    with pytest.raises(KeyboardInterrupt):
        train(interrupted, tables)
    assert load_checkpoint(tmp_path / "killed" / "last.pt")["step"] == 5
    monkeypatch.setattr(objective_cls, "loss", real_loss)
    train(interrupted, tables)
    a = load_checkpoint(tmp_path / "straight" / "last.pt")
    b = load_checkpoint(tmp_path / "killed" / "last.pt")
    assert a["step"] == b["step"] == 10
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert a["optimizer"]["state"][0]["step"] == b["optimizer"]["state"][0]["step"]


def test_corrupt_or_foreign_checkpoints_are_refused(tmp_path):
    bad = tmp_path / "last.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt checkpoint"):
        load_checkpoint(bad)
    torch.save(dict(model={}), tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a manilong-ms checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.slow
def test_a_truncated_last_checkpoint_stops_resume_with_a_clear_error(dataset, tables, tmp_path):
    cfg = _cfg(dataset, tmp_path / "run", "region", steps=5)
    train(cfg, tables)
    last = tmp_path / "run" / "last.pt"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="corrupt checkpoint .*last.pt"):
        train(dataclasses.replace(cfg, steps=10), tables)


@pytest.mark.slow
def test_a_non_finite_loss_stops_the_run_before_any_checkpoint(dataset, tables, tmp_path, monkeypatch):
    objective_cls = OBJECTIVES["region"]
    monkeypatch.setattr(objective_cls, "loss", lambda self, model, batch: torch.tensor(float("nan")))
    with pytest.raises(TrainingError, match="loss is nan at step 0"):
        train(_cfg(dataset, tmp_path / "nan", "region"), tables)
    assert not (tmp_path / "nan" / "last.pt").exists()


def test_the_cli_config_parses_overrides():
    cfg = tyro.cli(
        TrainConfig,
        args=["--data", "d", "--out", "o", "--optim.lr", "3e-4", "--config", "paper", "--matcher.reregister"],
    )
    assert cfg.optim.lr == 3e-4 and cfg.matcher.reregister
    sized = cfg.sized()
    assert sized.region.backbone == sized.matcher.backbone == sized.router.backbone == "paper"
    assert json.loads(cfg.to_json())["optim"]["lr"] == 3e-4


@pytest.mark.slow
def test_wandb_writes_an_offline_run_and_validate_reproduces_the_recorded_metrics(dataset, tables, tmp_path, capsys):
    cfg = _cfg(dataset, tmp_path / "run", "router", steps=4, wandb=TrainConfig.wandb)
    assert cfg.wandb.mode == "offline"
    train(cfg, tables)
    runs = list((tmp_path / "run" / "wandb").glob("offline-run-*"))
    assert runs and list(runs[0].glob("*.wandb"))
    capsys.readouterr()
    validate(tmp_path / "run", dataset, json_out=True)
    (row,) = json.loads(capsys.readouterr().out)
    assert row["network"] == "router" and row["matches_recorded"], row


@pytest.mark.slow
def test_torchrun_with_two_cpu_processes_trains_with_ddp(dataset, tables, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    torchrun = Path(sys.executable).parent / "torchrun"
    manilong = Path(sys.executable).parent / "manilong"
    out = tmp_path / "ddp"
    args = [
        "train",
        "region",
        "--data",
        str(dataset),
        "--out",
        str(out),
        "--steps",
        "3",
        "--batch-size",
        "2",
        "--points",
        "256",
        "--validation-every",
        "2",
        "--val-every",
        "3",
        "--val-pairs",
        "2",
        "--wandb.mode",
        "disabled",
        "--threads",
        "1",
    ]
    proc = subprocess.run(
        [str(torchrun), "--standalone", "--nproc-per-node", "2", str(manilong), *args],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert load_checkpoint(out / "last.pt")["step"] == 3
    rows = [r for r in (out / "metrics.csv").read_text().splitlines() if r.startswith("3,train,loss")]
    assert len(rows) == 1, "only rank 0 logs"
