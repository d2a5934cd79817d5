"""Policies: one demonstration in, actions out (``Policy``); ManiLong-Shot and the baselines."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

from manilong_ms.policy.base import POLICY_CLASSES, Action, Policy, PolicyOptions, register_policy

Estimator = Literal["learned", "registration", "hybrid"]
ESTIMATORS: tuple[str, ...] = Estimator.__args__
"""pose estimators (``--matcher``): how a routed region is found in the live cloud: the learned matcher and
weighted Procrustes (the paper's), geometric registration (``manilong_ms.registration``), or registration started
where the learned matcher puts the region"""

# the policies register themselves (``register_policy``) as their modules are imported, in this order
from manilong_ms.policy import manilong, imop, replay, oracle  # noqa: E402, F401, I001

POLICIES: tuple[str, ...] = tuple(POLICY_CLASSES)
PRIVILEGED: tuple[str, ...] = tuple(name for name, cls in POLICY_CLASSES.items() if cls.privileged)
"""policies that see the simulator's ground truth: the execution pipeline's ceiling, never ranked with methods"""


def policy_factory(policy: str, options: PolicyOptions | None = None) -> Callable[[], Policy]:
    """A picklable constructor of ``policy`` configured with ``options`` (default: ``PolicyOptions()``), what
    evaluation workers call."""
    if policy not in POLICY_CLASSES:
        raise ValueError(f"unknown policy {policy!r}; policies are {', '.join(POLICIES)}")
    return POLICY_CLASSES[policy].factory(options or PolicyOptions())


__all__ = [
    "ESTIMATORS",
    "POLICIES",
    "PRIVILEGED",
    "Action",
    "Estimator",
    "Policy",
    "PolicyOptions",
    "policy_factory",
    "register_policy",
]
