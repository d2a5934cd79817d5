"""Policies: one demonstration in, actions out (``Policy``); ManiLong-Shot and the baselines."""

from __future__ import annotations

from collections.abc import Callable

from manilong_ms.policy.base import (
    DEFAULT_ESTIMATOR,
    DEFAULT_REGIONS,
    ESTIMATORS,
    POLICY_CLASSES,
    REGION_SOURCES,
    Action,
    Estimator,
    Policy,
    PolicyOptions,
    RegionSource,
    register_policy,
)

# isort: split
# the policies register themselves (``register_policy``) as their modules are imported, in this order
from manilong_ms.policy import manilong, imop, replay, oracle  # noqa: F401, I001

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
    "DEFAULT_ESTIMATOR",
    "DEFAULT_REGIONS",
    "ESTIMATORS",
    "REGION_SOURCES",
    "POLICIES",
    "PRIVILEGED",
    "Action",
    "Estimator",
    "Policy",
    "PolicyOptions",
    "RegionSource",
    "policy_factory",
    "register_policy",
]
