"""Checkpoints: written atomically, loaded with ``weights_only=True``, refused with a clear error when corrupt.

A run folder holds ``config.json``, ``last.pt`` (everything needed to resume: model, optimizer, scheduler, step,
RNG state), ``best.pt`` (the same at the best validation), ``model.pt`` (the best weights with the config and their
validation metrics: what a policy loads), ``metrics.csv`` and ``metrics.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

import manilong_ms
import manilong_ms.assets
from manilong_ms.cache import atomic_path
from manilong_ms.models.matching import MatchingConfig, RegionMatchingNet
from manilong_ms.models.region import RegionConfig, RegionPredictionNet
from manilong_ms.models.routing import RoutingConfig, StateRoutingNet

FORMAT = "manilong-ms checkpoint v1"
CHECKPOINTS = Path(manilong_ms.assets.__file__).resolve().parent / "checkpoints"
"""the package's committed checkpoints (``assets/checkpoints/<size>/<network>``)"""
DEFAULT_SIZE = "tiny"
NETWORKS: dict[str, tuple[type[nn.Module], type]] = dict(
    region=(RegionPredictionNet, RegionConfig),
    matcher=(RegionMatchingNet, MatchingConfig),
    router=(StateRoutingNet, RoutingConfig),
)
"""the networks a checkpoint can hold: class and config class by name"""


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, corrupt or of another kind; the message names the file."""


def save_checkpoint(path: Path, state: dict) -> None:
    """``state`` plus the format tag and package version, through a temporary file and a rename."""
    with atomic_path(path) as tmp:
        torch.save(dict(state, format=FORMAT, package_version=manilong_ms.__version__), tmp)


def load_checkpoint(path: Path, required: tuple[str, ...] = ("model", "network", "config")) -> dict:
    """The state saved by ``save_checkpoint``; CheckpointError when the file is missing, unreadable or lacks
    one of ``required``."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds (pickle, zip, EOF) for a damaged file
        raise CheckpointError(
            f"corrupt checkpoint {path}: {type(err).__name__} (damaged, or not a file torch.save wrote)"
        ) from err
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a manilong-ms checkpoint (format {FORMAT!r} expected)")
    missing = [k for k in required if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks {missing}")
    return state


def run_dir_model(run: Path) -> Path:
    """The weights file of a run folder (``model.pt``, else ``best.pt``)."""
    run = Path(run)
    for name in ("model.pt", "best.pt"):
        if (run / name).exists():
            return run / name
    raise CheckpointError(f"{run} holds no model.pt or best.pt")


def load_model(
    run: Path, device: str | torch.device = "cpu", network: str | None = None
) -> tuple[str, nn.Module, dict]:
    """(network name, model in eval mode, the run's training config as a dict) from a run folder; with
    ``network``, a run of another network is refused."""
    path = run_dir_model(run)
    state = load_checkpoint(path)
    found = state["network"]
    if found not in NETWORKS:
        raise CheckpointError(f"{path}: unknown network {found!r}")
    if network is not None and found != network:
        raise CheckpointError(f"{path} holds a {found} network, not the {network} network expected there")
    network = found
    config = json.loads(state["config"])
    net_cls, net_cfg_cls = NETWORKS[network]
    model = net_cls(net_cfg_cls(**config[network]))
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the {network} network of its config: {err}") from err
    return network, model.to(device).eval(), config


def default_run(network: str, size: str = DEFAULT_SIZE) -> Path:
    """The committed run folder of ``network`` (``region``, ``matcher``, ``router``)."""
    return CHECKPOINTS / size / network
