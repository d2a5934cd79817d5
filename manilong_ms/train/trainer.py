"""One trainer for the three networks (region prediction, region matching, state routing).

AdamW with linear warm-up and cosine decay, gradient clipping, bf16 autocast on CUDA, periodic validation on the
held-out demos, ``last.pt`` / ``best.pt`` written atomically, exact resume (batches and augmentation are drawn from
generators seeded by (seed, step), so a resumed run sees what an uninterrupted one would), a non-finite loss stops
the run before anything is written. Logs go to ``metrics.csv`` in the run folder and to wandb (offline unless
asked). Under ``torchrun`` with several processes: DDP, every rank takes its share of each global batch.
"""

from __future__ import annotations

import csv
import json
import math
import secrets
import time
from pathlib import Path

import torch
import torch.distributed as dist
from tensordict import TensorDict
from torchrl.data import ReplayBuffer, TensorStorage
from torchrl.data.replay_buffers.samplers import Sampler
from tqdm import tqdm

from manilong_ms.cache import atomic_write_text
from manilong_ms.checkpoint import load_checkpoint, save_checkpoint
from manilong_ms.ranks import Ranks
from manilong_ms.tracking import wandb_run
from manilong_ms.train.config import OptimConfig, TrainConfig
from manilong_ms.train.data import TrainingData, build_training_data
from manilong_ms.train.objectives import OBJECTIVES, Objective


class TrainingError(RuntimeError):
    """Training cannot go on; the message says why (e.g. a non-finite loss) and what was kept."""


def objective_for(cfg: TrainConfig) -> Objective:
    objective_cls = OBJECTIVES[cfg.network]
    return objective_cls(getattr(cfg, cfg.network), cfg.augment, cfg.points)


class StepSampler(Sampler):
    """Deterministic batches: step s of a run takes the s-th batch of epoch permutations drawn from (seed, epoch),
    so the sequence depends only on the seed and the step; with DDP each rank takes a strided share."""

    def __init__(self, size: int, batch_size: int, seed: int, rank: int = 0, world: int = 1):
        super().__init__()
        self.size, self.batch_size, self.seed, self.rank, self.world = size, batch_size, seed, rank, world
        self.step = 0

    def indices(self, step: int) -> torch.Tensor:
        per_epoch = max(self.size // self.batch_size, 1)
        epoch, k = divmod(step, per_epoch)
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        perm = torch.randperm(self.size, generator=g)
        batch = perm[(torch.arange(self.batch_size) + k * self.batch_size) % self.size]
        return batch[self.rank :: self.world]

    def sample(self, storage, batch_size: int):
        index = self.indices(self.step)
        self.step += 1
        return index, {}

    def _empty(self) -> None:
        self.step = 0

    def state_dict(self) -> dict:
        return dict(step=self.step)

    def load_state_dict(self, state_dict: dict) -> None:
        self.step = int(state_dict["step"])

    def dumps(self, path) -> None:  # the state is the step, saved in the checkpoint
        pass

    def loads(self, path) -> None:
        pass

    def add(self, index) -> None:
        pass

    def extend(self, index) -> None:
        pass

    def update_priority(self, index, priority, **kwargs) -> None:
        pass

    def mark_update(self, index, **kwargs) -> None:
        pass

    @property
    def default_priority(self) -> float:
        return 1.0

    @property
    def ran_out(self) -> bool:
        return False


def lr_factor(step: int, cfg: OptimConfig, total: int) -> float:
    """Linear warm-up to 1, then cosine to ``final_lr_ratio`` at ``total``."""
    if step < cfg.warmup:
        return (step + 1) / cfg.warmup
    progress = min((step - cfg.warmup) / max(total - cfg.warmup, 1), 1.0)
    return cfg.final_lr_ratio + (1 - cfg.final_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def evaluate(
    objective: Objective, model: torch.nn.Module, data: TrainingData, pairs: torch.Tensor, device, batch_size: int
) -> dict[str, float]:
    """Mean of every validation metric over ``pairs`` (no augmentation, fixed order)."""
    values: dict[str, list[float]] = {}
    model.eval()
    with torch.no_grad():
        for start in range(0, len(pairs), batch_size):
            batch = objective.batch(data, pairs[start : start + batch_size], None, device)
            for key, vals in objective.metrics(model, batch).items():
                values.setdefault(key, []).extend(vals)
    model.train()
    return {k: sum(v) / len(v) for k, v in sorted(values.items())} | dict(pairs=float(len(pairs)))


class MetricsLog:
    """Appends rows to ``metrics.csv`` and mirrors them to wandb."""

    def __init__(self, out: Path, cfg: TrainConfig, enabled: bool):
        self.path, self.enabled, self.run = out / "metrics.csv", enabled, None
        if not enabled:
            return
        if cfg.wandb.mode != "disabled":
            run_id_path = out / "wandb_id.txt"
            if not run_id_path.exists():
                atomic_write_text(run_id_path, secrets.token_hex(4))
            self.run = wandb_run(
                project=cfg.wandb.project,
                entity=cfg.wandb.entity,
                mode=cfg.wandb.mode,
                dir=str(out),
                id=run_id_path.read_text().strip(),
                resume="allow",
                name=f"{out.name}-{cfg.network}",
                config=json.loads(cfg.to_json()),
            )

    def log(self, step: int, split: str, values: dict[str, float]) -> None:
        if not self.enabled:
            return
        new = not self.path.exists()
        with open(self.path, "a", newline="") as f:
            writer = csv.writer(f)
            if new:
                writer.writerow(["step", "split", "metric", "value"])
            for k, v in values.items():
                writer.writerow([step, split, k, f"{v:.6g}"])
        if self.run is not None:
            self.run.log({f"{split}/{k}": v for k, v in values.items()}, step=step)

    def close(self) -> None:
        if self.run is not None:
            self.run.finish()


def _state(model, opt, step: int, best: float | None, sampler: StepSampler, cfg: TrainConfig, data: TrainingData):
    return dict(
        model=model.state_dict(),
        optimizer=opt.state_dict(),
        step=step,
        best=best,
        sampler=sampler.state_dict(),
        rng=torch.get_rng_state(),
        cuda_rng=torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        network=cfg.network,
        config=cfg.to_json(),
        data_manifest_sha256=data.meta["manifest_sha256"],
    )


def train(cfg: TrainConfig, data: TrainingData | None = None) -> dict:
    """Trains ``cfg.network``; returns the final validation metrics (also in ``out/metrics.json``)."""
    cfg = cfg.sized()
    ranks = Ranks.from_env()
    world, rank = ranks.world, ranks.rank
    device = _device(cfg.device)
    if world > 1:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            device = torch.device("cuda", ranks.local_rank)
            torch.cuda.set_device(device)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    main = rank == 0
    if main:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.json", cfg.to_json())
    if data is None:  # rank 0 builds the tables (once), the other ranks then open them
        if main:
            data = build_training_data(cfg.data, validation_every=cfg.validation_every)
        if world > 1:
            dist.barrier()
        data = data or build_training_data(cfg.data, validation_every=cfg.validation_every)
    objective = objective_for(cfg)
    torch.manual_seed(cfg.seed)
    model = objective.build().to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    train_pairs, val_pairs = data.split(False), data.split(True)
    if len(train_pairs) == 0 or len(val_pairs) == 0:
        raise TrainingError(f"{data.root}: {len(train_pairs)} training and {len(val_pairs)} validation pairs")
    sampler = StepSampler(len(train_pairs), cfg.batch_size, cfg.seed, rank, world)
    buffer = ReplayBuffer(
        storage=TensorStorage(TensorDict(pair=train_pairs, batch_size=[len(train_pairs)])),
        sampler=sampler,
        batch_size=cfg.batch_size,
    )
    start, best = 0, None
    if cfg.resume and (out / "last.pt").exists():
        state = load_checkpoint(out / "last.pt", required=("model", "optimizer", "step", "sampler", "rng"))
        if json.loads(state["config"])["network"] != cfg.network:
            raise TrainingError(f"{out}/last.pt is a {json.loads(state['config'])['network']} run, not {cfg.network}")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sampler.load_state_dict(state["sampler"])
        torch.set_rng_state(state["rng"])
        if state["cuda_rng"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        start, best = int(state["step"]), state["best"]
    train_model = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    log = MetricsLog(out, cfg, main)
    periodic = (
        val_pairs
        if cfg.val_pairs <= 0
        else val_pairs[torch.linspace(0, len(val_pairs) - 1, cfg.val_pairs).long().unique()]
    )
    sign = 1.0 if objective.higher_is_better else -1.0
    progress = tqdm(
        range(start, cfg.steps), initial=start, total=cfg.steps, desc=f"train {cfg.network}", disable=not main
    )
    window, tic = [], time.perf_counter()
    for step in progress:
        for group in opt.param_groups:
            group["lr"] = cfg.optim.lr * lr_factor(step, cfg.optim, cfg.steps)
        pairs = buffer.sample()["pair"]
        generator = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step + 1)
        batch = objective.batch(data, pairs, generator, device)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=cfg.amp and device.type == "cuda"):
            loss = objective.loss(train_model, batch)
        if not torch.isfinite(loss):
            raise TrainingError(
                f"{cfg.network}: loss is {loss.item()} at step {step}; stopped without writing a checkpoint "
                f"(the last good one is {out / 'last.pt'} if it exists)"
            )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.clip)
        opt.step()
        window.append(loss.item())
        done = step + 1
        if main and (done % cfg.log_every == 0 or done == cfg.steps):
            seconds = (time.perf_counter() - tic) / len(window)
            log.log(
                done,
                "train",
                dict(
                    loss=sum(window) / len(window),
                    lr=opt.param_groups[0]["lr"],
                    grad_norm=float(grad_norm),
                    seconds_per_step=seconds,
                ),
            )
            progress.set_postfix(loss=f"{sum(window) / len(window):.4f}")
            window, tic = [], time.perf_counter()
        if main and (done % cfg.val_every == 0 or done == cfg.steps):
            metrics = evaluate(objective, model, data, periodic, device, cfg.batch_size)
            log.log(done, "val", metrics)
            if best is None or sign * metrics[objective.primary] > sign * best:
                best = metrics[objective.primary]
                save_checkpoint(
                    out / "best.pt", _state(model, opt, done, best, sampler, cfg, data) | dict(metrics=metrics)
                )
        if main and (done % cfg.ckpt_every == 0 or done == cfg.steps):
            save_checkpoint(out / "last.pt", _state(model, opt, done, best, sampler, cfg, data))
    if world > 1:
        dist.barrier()
    result = {}
    if main:
        result = finish_run(cfg, objective, data, device)
    log.close()
    if world > 1:
        dist.destroy_process_group()
    return result


def finish_run(cfg: TrainConfig, objective: Objective, data: TrainingData, device) -> dict:
    """Full validation of the best checkpoint; writes ``model.pt`` (weights, config, metrics) and ``metrics.json``."""
    out = Path(cfg.out)
    best = load_checkpoint(out / "best.pt")
    model = objective.build().to(device)
    model.load_state_dict(best["model"])
    metrics = evaluate(objective, model, data, data.split(True), device, cfg.batch_size)
    record = dict(
        network=cfg.network,
        step=best["step"],
        validation=metrics,
        data_manifest_sha256=data.meta["manifest_sha256"],
        tasks=data.tasks,
    )
    save_checkpoint(
        out / "model.pt",
        dict(model=best["model"], network=cfg.network, config=best["config"], metrics=json.dumps(record)),
    )
    atomic_write_text(out / "metrics.json", json.dumps(record, indent=2))
    return record
