"""Policies: one demonstration in, actions out (``Policy``); ManiLong-Shot and the baselines."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

from manilong_ms.policy.base import Action, Policy

POLICIES = ("manilong", "replay")


def policy_factory(
    policy: str, checkpoint: Path | None = None, positioning: bool = True, decompose: str = "rules"
) -> Callable[[], Policy]:
    """A picklable constructor of ``policy`` (what evaluation workers call); CHECKPOINT holds region/, matcher/
    and router/ runs (default: the committed tiny models)."""
    from manilong_ms.policy.manilong import ManiLongShotPolicy
    from manilong_ms.policy.replay import ReplayPolicy

    if policy == "replay":
        return ReplayPolicy
    if policy != "manilong":
        raise ValueError(f"unknown policy {policy!r}; policies are {', '.join(POLICIES)}")
    runs = {n: Path(checkpoint) / n for n in ("region", "matcher", "router")} if checkpoint else {}
    return partial(ManiLongShotPolicy, **runs, positioning=positioning, decompose=decompose)


__all__ = ["POLICIES", "Action", "Policy", "policy_factory"]
