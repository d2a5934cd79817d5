"""The arguments of one evaluation run (``manilong eval``) as one dataclass, read by tyro and stored verbatim in the
run folder's ``run.json``."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Literal

from manilong_ms.eval.evaluate import Demos, EvalRun
from manilong_ms.eval.protocol import Protocol
from manilong_ms.policy import (
    DEFAULT_ESTIMATOR,
    DEFAULT_REGIONS,
    POLICIES,
    Estimator,
    PolicyOptions,
    RegionSource,
    policy_factory,
)
from manilong_ms.usage import AtLeast, Exists, Output, Task

Suite = Literal["sh", "lh", "lh-1", "lh-2", "lh-3", "slice", "all"]
"""``tasks.registry.SUITES`` (spelled out here: the CLI's help is built without importing the tasks)"""


@dataclass(frozen=True)
class EvalConfig:
    """One-shot evaluation: each task imitates its one demonstration DATA/<task>/oneshot/episode_000000.h5 on new
    layouts."""

    policy: Literal[POLICIES]
    """'manilong' (ManiLong-Shot), 'imop' (the IMOP recipe), 'replay' (the demo open loop) or 'oracle' (privileged:
    ground-truth perception, the execution pipeline's ceiling)"""
    out: Annotated[Path, Output()]
    """run folder"""
    data: Annotated[Path, Exists("dir")]
    """dataset folder holding the one-shot demonstrations"""
    tasks: Annotated[list[str] | None, Task()] = None
    """task ids to evaluate (and/or --suite)"""
    suite: Suite | None = None
    """the tasks a suite evaluates: 'slice' (the vertical slice's long-horizon tasks), 'sh', 'lh', 'lh-1', 'lh-2',
    'lh-3' (by level) or 'all'"""
    seeds: Annotated[int, AtLeast(1)] = 5
    """evaluation seeds; the success rate's mean and std are over them"""
    trials: Annotated[int, AtLeast(1)] = 25
    """new layouts per seed"""
    budget: Annotated[int, AtLeast(0)] = 0
    """decisions per episode (0: 25 for short-horizon, 50 for long-horizon tasks)"""
    workers: Annotated[int, AtLeast(0)] = 1
    """single-env worker processes (0: run the episodes in this process; with --num-envs: motion-planner
    processes, 0 for none)"""
    checkpoint: Annotated[Path | None, Exists("dir")] = None
    """a folder holding region/, matcher/ and router/ runs (default: the committed tiny models)"""
    positioning: bool = True
    """use the positioning network for post-contact regions (--no-positioning: the paper's ablation)"""
    decompose: Literal["rules", "vlm"] = "rules"
    """how the demo is split into phases: 'rules' or 'vlm' (the paper's VLM ablation)"""
    matcher: Estimator = DEFAULT_ESTIMATOR
    """ManiLong-Shot's pose estimator: 'learned' (the paper's matcher and weighted Procrustes), 'registration'
    (geometric registration of the region) or 'hybrid' (registration where the learned matcher puts the region)"""
    relative_moves: bool = True
    """carry gripper-only and uncollision-checked demo motions relative to the live gripper (--no-relative-moves:
    every action by its region, as the paper describes)"""
    regions: RegionSource = DEFAULT_REGIONS
    """where each demo frame's invariant region comes from: 'contact' (the segment of the frame's cloud where the
    demo's motion leads) or 'network' (the region network, the paper's)"""
    videos: Annotated[int, AtLeast(0)] = 1
    """episodes per task written as mp4 (the first trials of seed 0), plus a first success and failure"""
    all_variations: bool = False
    """every task variation with its own demonstration (DATA/<task>/variations/)"""
    num_envs: Annotated[int, AtLeast(0)] = 0
    """run batches of this many episodes in lockstep (0: the worker pool)"""
    backend: Literal["auto", "cuda", "cpu"] = "auto"
    """for --num-envs: 'cuda' (one physx_cuda env), 'cpu' (single-env processes), 'auto'"""
    wandb_mode: Literal["offline", "online", "disabled"] = "offline"
    """wandb logging (offline runs go to OUT/wandb)"""

    def protocol(self) -> Protocol:
        return Protocol(self.seeds, self.trials, self.budget, self.videos, self.all_variations)

    def policy_options(self) -> PolicyOptions:
        return PolicyOptions(
            self.checkpoint, self.positioning, self.decompose, self.matcher, self.relative_moves, self.regions
        )

    def policy_config(self) -> dict:
        """What configures the policy, as ``results.json`` records it and the report groups runs by."""
        return dict(
            policy=self.policy,
            checkpoint=str(self.checkpoint) if self.checkpoint else "default",
            positioning=self.positioning,
            decompose=self.decompose,
            matcher=self.matcher,
            relative_moves=self.relative_moves,
            regions=self.regions,
        )

    def as_json(self) -> dict:
        """Every argument, JSON-safe (paths as strings): ``run.json``'s ``arguments``."""
        return json.loads(json.dumps(asdict(self), default=str))

    def eval_run(self, demos: Demos) -> EvalRun:
        """The run these arguments ask for, imitating ``demos``."""
        return EvalRun(
            self.policy,
            policy_factory(self.policy, self.policy_options()),
            demos,
            self.out,
            self.protocol(),
            self.policy_config(),
            self.workers,
            self.num_envs,
            self.backend,
            self.wandb_mode,
            self.as_json(),
        )
