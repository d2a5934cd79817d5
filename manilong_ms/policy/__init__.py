"""Policies: one demonstration in, actions out (``Policy``); ManiLong-Shot and the baselines."""

from manilong_ms.policy.base import Action, Policy

__all__ = ["Action", "Policy"]
