"""Policies: one demonstration in, actions out (``Policy``); ManiLong-Shot and the baselines."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Literal

from manilong_ms.policy.base import Action, Policy

Estimator = Literal["learned", "registration", "hybrid"]
ESTIMATORS: tuple[str, ...] = Estimator.__args__
"""pose estimators (``--matcher``): how a routed region is found in the live cloud: the learned matcher and
weighted Procrustes (the paper's), geometric registration (``manilong_ms.registration``), or registration started
where the learned matcher puts the region"""

POLICIES = ("manilong", "imop", "replay", "oracle")
PRIVILEGED = ("oracle",)
"""policies that see the simulator's ground truth: the execution pipeline's ceiling, never ranked with methods"""


def policy_factory(
    policy: str,
    checkpoint: Path | None = None,
    positioning: bool = True,
    decompose: str = "rules",
    estimator: str = "learned",
) -> Callable[[], Policy]:
    """A picklable constructor of ``policy`` (what evaluation workers call); CHECKPOINT holds region/, matcher/
    and router/ runs (default: the committed tiny models); ``estimator``: ManiLong-Shot's pose estimator."""
    from manilong_ms.policy.imop import ImopPolicy
    from manilong_ms.policy.manilong import ManiLongShotPolicy
    from manilong_ms.policy.oracle import OraclePolicy
    from manilong_ms.policy.replay import ReplayPolicy

    if policy == "replay":
        return ReplayPolicy
    if policy == "oracle":
        return OraclePolicy
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; policies are {', '.join(POLICIES)}")
    networks = ("region", "matcher") if policy == "imop" else ("region", "matcher", "router")
    runs = {n: Path(checkpoint) / n for n in networks} if checkpoint else {}
    if policy == "imop":
        return partial(ImopPolicy, **runs)
    return partial(ManiLongShotPolicy, **runs, positioning=positioning, decompose=decompose, estimator=estimator)


__all__ = ["ESTIMATORS", "Estimator", "POLICIES", "PRIVILEGED", "Action", "Policy", "policy_factory"]
