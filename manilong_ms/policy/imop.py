"""The ``imop`` baseline: the IMOP recipe (Zhang & Boularias, RSS 2024) with this package's networks.

What makes it IMOP rather than ManiLong-Shot: its frames are the C2F-ARM / PerAct keyframes
(``decompose.keyframes``: gripper changes and arm stops) instead of interaction phases, there is no positioning
network (every frame's region comes from the contact head), every frame's action is carried by its region
(no relative moves), and the demo's frames are taken in order, one per
decision, as IMOP's released code does (no state routing); after the last one the policy is done. Region
prediction, matching and the weighted Procrustes are ManiLong-Shot's (the same committed checkpoints).

Point clouds exist only at the demo's decision frames, so each keyframe is taken at the decision frame recorded
nearest to it; on the scripted demos every waypoint ends in a stop, so the keyframes land on the decision frames.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

from manilong_ms.decompose import keyframes
from manilong_ms.demos import Demo
from manilong_ms.frames import demo_signals
from manilong_ms.observation import Observation
from manilong_ms.policy.base import Policy, PolicyOptions, register_policy
from manilong_ms.policy.manilong import ManiLongShotPolicy


def keyframe_decisions(demo: Demo) -> list[int]:
    """Indices of the demo's decision frames nearest to its keyframes, with the first and the last frame."""
    command, _, qvel = demo_signals(demo)
    steps = np.asarray([f["step"] for f in demo.decisions])
    nearest = {int(np.abs(steps - t).argmin()) for t in keyframes(command, qvel)}
    return sorted(nearest | {0, len(steps) - 1})


@register_policy
class ImopPolicy(ManiLongShotPolicy):
    name = "imop"
    routes = False

    def __init__(self, region: Path | None = None, matcher: Path | None = None, device: str = "cpu"):
        # IMOP's region network and matcher, at every frame
        super().__init__(
            region,
            matcher,
            positioning=False,
            device=device,
            estimator="learned",
            relative_moves=False,
            regions="network",
        )
        self.name = "imop"

    @classmethod
    def factory(cls, options: PolicyOptions) -> Callable[[], Policy]:
        return partial(
            cls, **({n: Path(options.checkpoint) / n for n in ("region", "matcher")} if options.checkpoint else {})
        )

    def frames(self, demo: Demo) -> Demo:
        return replace(demo, decisions=[demo.decisions[i] for i in keyframe_decisions(demo)])

    def route(self, obs: Observation) -> int | None:
        return self.decision if self.decision < self.steps - 1 else None
