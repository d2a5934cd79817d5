"""Where a learned policy's perception loses: the privileged oracle drives each episode and the learned policy
acts beside it on the same observations (its actions are never executed), so every decision of a successful
trajectory shows what the learned policy would have done there.

Per decision: the demo frame the learned policy imitates (ManiLong-Shot routes to it; IMOP takes its keyframes in
order), by its control step in the demo, against the oracle's, and its pose against the oracle's (translation in
cm, rotation in degrees; while the gripper is open a pose and its half turn about the approach axis count as one,
as the executor offers both).
After each decision the learned policy is told what was executed (``ManiLongShotPolicy.follow``), so its gripper
and collision inputs are the real ones. Per task: the routing accuracy, the pose errors (median, and the share
within ``TOLERANCE``), both over all decisions, over the correctly routed ones (matching alone) and per phase.
Writes ``out/episodes.jsonl`` (the oracle's episodes, each with its decisions; a rerun skips finished episodes),
``out/diagnosis.json``, ``out/diagnosis.md`` (a table) and ``out/diagnosis.png`` (the translation errors per task).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from functools import partial
from pathlib import Path

import numpy as np
import torch

from manilong_ms.cache import atomic_write_text
from manilong_ms.decompose import STAGES
from manilong_ms.demos import Demo, load_demo
from manilong_ms.eval.pose_errors import TOLERANCE, exchanged_references, pose_error, symmetric_pose_error
from manilong_ms.eval.protocol import Protocol
from manilong_ms.eval.run_folder import check_policy, claim_folder, finished
from manilong_ms.eval.workers import Worker, episode_job, episode_runner
from manilong_ms.observation import Observation, Segmentation
from manilong_ms.policy.base import CARRIES, Action, Policy
from manilong_ms.policy.manilong import ManiLongShotPolicy
from manilong_ms.policy.oracle import OraclePolicy
from manilong_ms.tasks.registry import TASKS, short_name
from manilong_ms.visualize import plt


class Shadowed(Policy):
    """The oracle's actions, with ``shadow``'s action on the same observation recorded beside each;
    ``true_regions``: the shadow matches the oracle's ground-truth region of each demo frame instead of its
    predicted one (what is left is routing and matching)."""

    privileged = True

    def __init__(self, shadow: ManiLongShotPolicy, true_regions: bool = False):
        if not isinstance(shadow, ManiLongShotPolicy):
            raise TypeError(f"diagnose compares a learned policy's perception, not {type(shadow).__name__}")
        self.oracle, self.shadow, self.true_regions = OraclePolicy(), shadow, true_regions
        self.name = f"oracle+{shadow.name}"

    @property
    def perception(self):
        return self.shadow.perception

    def reset(self, demo: Demo) -> None:
        self.oracle.reset(demo)
        self.shadow.reset(demo)
        self.demo_steps = [int(f["step"]) for f in demo.decisions]
        self.shadow_steps = [int(f["step"]) for f in self.shadow.frames(demo).decisions]
        """the control step of each decision frame of the demo, and of each frame the shadow imitates"""
        if self.true_regions:
            self.shadow.regions = self.region_masks(demo)
        self.task = TASKS[demo.task_id]
        self.decisions: list[dict] = []

    def region_masks(self, demo: Demo) -> torch.Tensor:
        """The oracle's region of each of the shadow's demo frames (``OraclePolicy.region``: the segment nearest
        to where the frame's interaction happens), as masks over the points the shadow's regions cover."""
        masks = torch.zeros_like(self.shadow.regions)
        for j in range(len(masks)):
            i = self.demo_steps.index(self.shadow_steps[j])
            frame = demo.decisions[i]
            name = self.oracle.region(i, set(frame["poses"]))
            ids = [seg_id for seg_id, (n, _) in demo.id_map.items() if n == name]
            masks[j] = torch.from_numpy(np.isin(frame["seg"][: masks.shape[1]], ids))
        return masks

    def act(self, obs: Observation, segmentation: Segmentation | None = None) -> Action | None:
        seg = segmentation
        k = self.oracle.decision
        if k == 0:
            self.start = {name: pose.copy() for name, pose in seg.poses.items()}
        action = self.oracle.act(obs, seg)
        if action is None:
            return None
        gripper_open = self.shadow.gripper_open  # what was executed last (see ``follow``); act sets its own
        mine = self.shadow.act(obs)
        row = dict(step=self.demo_steps[k], phase=STAGES[int(self.oracle.table["phase"][k])])
        if mine is None:  # done before the oracle: nothing to compare but the step
            row.update(routed_step=None, translation_cm=None, rotation_deg=None, gripper_agrees=False)
        else:
            cm, deg = pose_error(mine.pose, action.pose, gripper_open)
            carry = self.shadow.carry[mine.demo_step]
            row.update(
                carry=carry,
                routed_step=self.shadow_steps[mine.demo_step],
                translation_cm=round(cm, 3),
                rotation_deg=round(deg, 3),
                gripper_agrees=mine.gripper_open == action.gripper_open,
            )
            obj = self.oracle.references[-1].split(":")[0]  # the object the oracle carried the pose by, if any
            if obj in seg.poses:
                errors = []
                for reference, o in exchanged_references(action.pose, obj, seg.poses, self.start, self.task):
                    order = self.task.symmetry_of(o)
                    errors.append(
                        pose_error(mine.pose, reference, gripper_open)
                        if order is None
                        else symmetric_pose_error(mine.pose, reference, gripper_open, seg.poses[o][:3], order)
                    )
                cm, deg = min(errors, key=lambda e: e[0] + e[1] / 5)
            row.update(symmetric_translation_cm=round(cm, 3), symmetric_rotation_deg=round(deg, 3))
            registration = getattr(self.shadow, "last_registration", None)
            if carry == "region" and registration is not None and self.shadow.estimator != "learned":
                row.update(fitness=round(registration.fitness, 4), inlier_rmse_mm=round(1000 * registration.rmse, 3))
        self.decisions.append(row)
        self.shadow.follow(action)
        return action


def _shadowed(make_policy: Callable[[], ManiLongShotPolicy], true_regions: bool) -> Shadowed:
    return Shadowed(make_policy(), true_regions)


def _diagnose_job(worker: Worker, task: str, demo_path: str, seed: int, trial: int, protocol: Protocol) -> dict:
    """One shadowed episode (``workers.episode_job`` with the worker's ``Shadowed`` policy): its record, with the
    shadow's decisions."""
    row = episode_job(worker, task, demo_path, seed, trial, protocol, None)
    return dict(row, decisions_shadowed=worker.policy.decisions)


def _errors(rows: list[dict]) -> dict:
    rows = [r for r in rows if r["translation_cm"] is not None]
    if not rows:
        return dict(decisions=0)
    cm = np.array([r["translation_cm"] for r in rows])
    deg = np.array([r["rotation_deg"] for r in rows])
    # rows from before the symmetric error was kept count their plain error
    sym_cm = np.array([r.get("symmetric_translation_cm", r["translation_cm"]) for r in rows])
    sym_deg = np.array([r.get("symmetric_rotation_deg", r["rotation_deg"]) for r in rows])
    out = dict(
        decisions=len(rows),
        translation_cm_median=float(np.median(cm)),
        rotation_deg_median=float(np.median(deg)),
        within_tolerance=float(np.mean((cm <= TOLERANCE[0]) & (deg <= TOLERANCE[1]))),
        symmetric_translation_cm_median=float(np.median(sym_cm)),
        symmetric_rotation_deg_median=float(np.median(sym_deg)),
        symmetric_within_tolerance=float(np.mean((sym_cm <= TOLERANCE[0]) & (sym_deg <= TOLERANCE[1]))),
    )
    fitness = [r["fitness"] for r in rows if "fitness" in r]
    if fitness:
        out.update(fitness_median=float(np.median(fitness)))
    return out


def summarize_decisions(decisions: list[dict]) -> dict:
    """Routing accuracy and pose errors of one task's decisions (see the module docstring)."""
    routed = [d for d in decisions if d["routed_step"] == d["step"]]
    return dict(
        routing_accuracy=len(routed) / len(decisions) if decisions else 0.0,
        gripper_agreement=float(np.mean([d["gripper_agrees"] for d in decisions])) if decisions else 0.0,
        all=_errors(decisions),
        routed_right=_errors(routed),
        per_phase={p: _errors([d for d in decisions if d["phase"] == p]) for p in STAGES},
        # rows from before relative moves were carried by their region
        by_carry={c: _errors([d for d in decisions if d.get("carry", "region") == c]) for c in CARRIES},
    )


def diagnose(
    policy_name: str,
    make_policy: Callable[[], ManiLongShotPolicy],
    demos: dict[str, Path],
    out: Path,
    protocol: Protocol,
    config: dict | None = None,
    true_regions: bool = False,
    workers: int = 1,
) -> dict:
    """Runs every missing shadowed episode of ``demos`` (task -> its one demonstration) in a pool of ``workers``
    single-env processes (0: in this process), then writes and returns the diagnosis (``true_regions``: see
    ``Shadowed``)."""
    make_shadowed = partial(_shadowed, make_policy, true_regions)
    here = check_policy(make_shadowed, list(demos.values()))  # refused here, not in a worker
    claim_folder(out, dict(policy=policy_name, config=config or {}, budget=protocol.budget, true_regions=true_regions))
    done = finished(out)
    variations = {task: load_demo(path).reset_options["variation"] for task, path in demos.items()}
    jobs = [
        (task, str(path), s, t, protocol)
        for task, path in demos.items()
        for s in range(protocol.seeds)
        for t in range(protocol.trials)
        if (task, variations[task], s, t) not in done
    ]
    with open(out / "episodes.jsonl", "a") as log, episode_runner(make_shadowed, workers, here) as run:
        for row in run(_diagnose_job, jobs, f"diagnose {policy_name}"):
            log.write(json.dumps(row) + "\n")
            log.flush()
    rows = [r for r in finished(out).values() if r["task"] in demos]
    tasks = {}
    for task in demos:
        mine = [r for r in rows if r["task"] == task]
        tasks[task] = dict(
            episodes=len(mine),
            oracle_success=float(np.mean([r["success"] for r in mine])) if mine else 0.0,
            **summarize_decisions([d for r in mine for d in r["decisions_shadowed"]]),
        )
    diagnosis = dict(
        policy=policy_name,
        config=config or {},
        protocol=asdict(protocol),
        true_regions=true_regions,
        tolerance=TOLERANCE,
        tasks=tasks,
    )
    atomic_write_text(out / "diagnosis.json", json.dumps(diagnosis, indent=2))
    atomic_write_text(out / "diagnosis.md", render_diagnosis(diagnosis))
    _plot(rows, list(demos), out / "diagnosis.png")
    return diagnosis


def render_diagnosis(diagnosis: dict) -> str:
    """The diagnosis as a markdown table: a row per task, the medians as cm / deg."""

    def pose(e: dict) -> str:
        return f"{e['translation_cm_median']:.1f} / {e['rotation_deg_median']:.1f}" if e["decisions"] else "-"

    def by_region(row: dict) -> str:
        e = row.get("by_carry", {}).get("region", row["all"])  # diagnoses from before carried all by region
        return f"{e['decisions']}: {e['symmetric_within_tolerance']:.2f}" if e["decisions"] else "0"

    cm, deg = TOLERANCE
    regions = "the oracle's ground-truth regions" if diagnosis["true_regions"] else "its predicted regions"
    lines = [
        f"# Where {diagnosis['policy']} loses (oracle-driven, {regions})",
        "",
        f"Pose errors against the oracle's: median cm / deg; within: the share within {cm:g} cm and {deg:g} deg; "
        "symmetric: a turn of the region's object that leaves it looking the same (the task's ``symmetries``), or "
        "the same pose relative to an unused object the task does not tell apart from it (``interchangeable``), "
        "counts as no error.",
        "",
        "by region: the decisions whose action was carried by its region (the others repeat the demo's motion from "
        "the live gripper, ``policy.base.carried_by``), their count and share within, symmetric.",
        "",
        f"| task | decisions | routing | pose | within | within, symmetric | by region | routed right: pose | "
        f"{' | '.join(STAGES)} |",
        "|---|---|---|---|---|---|---|---|" + "---|" * len(STAGES),
    ]
    for task, row in diagnosis["tasks"].items():
        e = row["all"]
        if not e["decisions"]:
            continue
        phases = " | ".join(pose(row["per_phase"][p]) for p in STAGES)
        lines.append(
            f"| {task} | {e['decisions']} | {row['routing_accuracy']:.2f} | {pose(e)} | {e['within_tolerance']:.2f} | "
            f"{e['symmetric_within_tolerance']:.2f} | {by_region(row)} | {pose(row['routed_right'])} | {phases} |"
        )
    return "\n".join(lines) + "\n"


def _plot(rows: list[dict], tasks: list[str], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for task in tasks:
        shadowed = [d for r in rows if r["task"] == task for d in r["decisions_shadowed"]]
        cm = [d["translation_cm"] for d in shadowed if d["translation_cm"] is not None]  # None: the policy was done
        if cm:
            ax.hist(np.clip(cm, 0, 50), bins=50, range=(0, 50), histtype="step", label=short_name(task))
    ax.axvline(TOLERANCE[0], color="k", ls="--", lw=0.8)
    ax.set_xlabel("pose translation from the oracle's (cm, clipped at 50)")
    ax.set_ylabel("decisions")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
