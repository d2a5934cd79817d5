"""The evaluation protocol: which episodes a run holds, their layouts, their decision budget, and what each records.

Per task ``seeds`` x ``trials`` episodes; episode (s, t) uses the layout seed ``episode_seed("eval", s * trials +
t)``, disjoint from the demonstration's (``oneshot`` split) and from the training data; the demonstration's
variation is kept; at most ``budget`` decisions (25 SH, 50 LH). With ``all_variations`` every variation of a task
is evaluated with its own demonstration (``variations`` split, episode v shows variation v), each on the same
``seeds`` x ``trials`` layout seeds, and a seed's rate pools the variations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from manilong_ms.datasets import episode_seed
from manilong_ms.tasks.registry import get_task

DEFAULT_BUDGET = {"SH": 25, "LH": 50}
TIMING = ("reset", "observe", "policy", "planning", "execution")
"""parts of an episode's time: env + policy reset, point-cloud capture, the policy's act (perception), motion
planning, following the plans in simulation (and gripper actions)"""


@dataclass(frozen=True)
class Protocol:
    seeds: int = 5
    trials: int = 25
    budget: int = 0
    """decisions per episode (0: 25 for SH tasks, 50 for LH tasks)"""
    videos: int = 0
    """episodes per task (the first trials of seed 0, first variation) also written as mp4 to ``out/videos``; when
    those show no success (or no failure) and the task has one, its first is re-run with a video afterwards"""
    all_variations: bool = False
    """every variation of each task, one demonstration each (else the one demonstration's variation only)"""


def decision_budget(protocol: Protocol, task: str) -> int:
    """The most decisions an episode of ``task`` may take under ``protocol``."""
    return protocol.budget or DEFAULT_BUDGET[get_task(task).level[:2]]


def layout_seed(protocol: Protocol, seed: int, trial: int) -> int:
    """The env seed of episode (``seed``, ``trial``): its layout."""
    return episode_seed("eval", seed * protocol.trials + trial)


@dataclass
class EpisodeResult:
    task: str
    policy: str
    seed: int
    trial: int
    env_seed: int
    success: bool
    decisions: int
    interactions: int
    """physical interactions completed: 3 per object grasped and released again, 2 for one still held"""
    planner_failures: int
    variation: int | None = None
    """the task variation (the demonstration's)"""
    simulator: str = "physx_cpu"
    failure: str = ""
    seconds: float = 0.0
    timing: dict = field(default_factory=lambda: dict.fromkeys(TIMING, 0.0))
    """seconds spent in each part of the loop over the whole episode"""
    perception: dict = field(default_factory=dict)
    """of ``timing['reset']`` and ``timing['policy']``, the seconds of each part of the policy's perception"""
    actions: list[dict] = field(default_factory=list)
