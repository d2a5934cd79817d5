"""Training configuration, read by tyro (``manilong train ... --optim.lr 3e-4``) and saved as JSON in the run."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from manilong_ms.models.matching import MatchingConfig
from manilong_ms.models.region import RegionConfig
from manilong_ms.models.routing import RoutingConfig
from manilong_ms.train.objectives import AugmentConfig

NETWORKS = ("region", "matcher", "router")


@dataclass(frozen=True)
class OptimConfig:
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup: int = 50
    """steps of linear warm-up"""
    final_lr_ratio: float = 0.01
    """the cosine decays to lr * final_lr_ratio at the last step"""
    clip: float = 10.0
    """gradient-norm clipping"""


@dataclass(frozen=True)
class WandbConfig:
    mode: Literal["offline", "online", "disabled"] = "offline"
    project: str = "manilong-ms"
    entity: str | None = None


@dataclass(frozen=True)
class TrainConfig:
    data: Path
    """dataset folder made by ``manilong generate`` (its SH train split is used)"""
    out: Path
    """run folder"""
    network: tyro.conf.Suppress[Literal["region", "matcher", "router"]] = "region"
    """set by the command (``manilong train region|matcher|router``)"""
    config: Literal["tiny", "paper"] = "tiny"
    """backbone size of the network (sets the network config's ``backbone``)"""
    steps: int = 600
    batch_size: int = 2
    points: int = 2048
    """points per cloud (the first ones of the stored farthest-point order)"""
    seed: int = 0
    validation_every: int = 10
    """demo index % validation_every == validation_every - 1 is held out for validation"""
    val_every: int = 200
    val_pairs: int = 32
    """held-out pairs evaluated at every periodic validation (0: all); the final validation uses all"""
    ckpt_every: int = 25
    log_every: int = 10
    device: str = "auto"
    amp: bool = True
    """bf16 autocast on CUDA"""
    threads: int = 0
    """CPU threads for torch (0: torch's default)"""
    resume: bool = True
    """continue from ``out/last.pt`` when it exists"""
    optim: OptimConfig = OptimConfig()
    augment: AugmentConfig = AugmentConfig()
    wandb: WandbConfig = WandbConfig()
    region: RegionConfig = RegionConfig()
    matcher: MatchingConfig = MatchingConfig()
    router: RoutingConfig = RoutingConfig()

    def sized(self) -> TrainConfig:
        """This config with every network config's backbone set to ``config``."""
        return dataclasses.replace(
            self,
            region=dataclasses.replace(self.region, backbone=self.config),
            matcher=dataclasses.replace(self.matcher, backbone=self.config),
            router=dataclasses.replace(self.router, backbone=self.config),
        )

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, default=str)
