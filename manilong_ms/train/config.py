"""Training configuration, read by tyro (``manilong train ... --optim.lr 3e-4``) and saved as JSON in the run."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from manilong_ms.models.matching import MatchingConfig
from manilong_ms.models.region import RegionConfig
from manilong_ms.models.routing import RoutingConfig
from manilong_ms.train.objectives import AugmentConfig
from manilong_ms.usage import AtLeast, Exists, Output

NETWORKS = ("region", "matcher", "router")


@dataclass(frozen=True)
class OptimConfig:
    lr: Annotated[float, AtLeast(0.0)] = 1e-3
    """peak learning rate (AdamW)"""
    weight_decay: Annotated[float, AtLeast(0.0)] = 0.01
    """AdamW weight decay"""
    warmup: Annotated[int, AtLeast(0)] = 50
    """steps of linear warm-up"""
    final_lr_ratio: Annotated[float, AtLeast(0.0)] = 0.01
    """the cosine decays to lr * final_lr_ratio at the last step"""
    clip: Annotated[float, AtLeast(0.0)] = 10.0
    """gradient-norm clipping"""


@dataclass(frozen=True)
class WandbConfig:
    mode: Literal["offline", "online", "disabled"] = "offline"
    """offline runs go to OUT/wandb (``wandb sync`` uploads them later)"""
    project: str = "manilong-ms"
    """wandb project"""
    entity: str | None = None
    """wandb entity (team); default: your own"""


@dataclass(frozen=True)
class TrainConfig:
    data: Annotated[Path, Exists("dir")]
    """dataset folder made by ``manilong generate`` (its SH train split is used)"""
    out: Annotated[Path, Output()]
    """run folder"""
    network: tyro.conf.Suppress[Literal["region", "matcher", "router"]] = "region"
    """set by the command (``manilong train region|matcher|router``)"""
    config: Literal["tiny", "paper"] = "tiny"
    """backbone size of the network (sets the network config's ``backbone``)"""
    steps: Annotated[int, AtLeast(1)] = 600
    """optimizer steps"""
    batch_size: Annotated[int, AtLeast(1)] = 2
    """pairs per step (across all ranks under torchrun)"""
    points: Annotated[int, AtLeast(16)] = 2048
    """points per cloud (the first ones of the stored farthest-point order)"""
    seed: int = 0
    """seed of the initial weights and of the batch order"""
    validation_every: Annotated[int, AtLeast(2)] = 10
    """demo index % validation_every == validation_every - 1 is held out for validation"""
    val_every: Annotated[int, AtLeast(1)] = 200
    """steps between periodic validations"""
    val_pairs: Annotated[int, AtLeast(0)] = 32
    """held-out pairs evaluated at every periodic validation (0: all); the final validation uses all"""
    ckpt_every: Annotated[int, AtLeast(1)] = 25
    """steps between writes of OUT/last.pt"""
    log_every: Annotated[int, AtLeast(1)] = 10
    """steps between rows of metrics.csv and wandb"""
    device: str = "auto"
    """auto (cuda when present), cpu, cuda or cuda:N"""
    amp: bool = True
    """bf16 autocast on CUDA"""
    threads: Annotated[int, AtLeast(0)] = 0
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
