"""What a policy is expected to score on a task: its stored full-protocol run under ``results/`` (what ``make demo``
prints beside what it got)."""

from __future__ import annotations

import json
from pathlib import Path

import manilong_ms
from manilong_ms.policy.base import DEFAULT_ESTIMATOR, DEFAULT_REGIONS

RESULTS = Path(manilong_ms.__file__).resolve().parents[1] / "results"
"""the stored evaluation runs of a source checkout (absent from an installed wheel)"""

WHY = dict(
    manilong="the demo's motion carried from the live gripper, or by registering the segment it leads to: most "
    "drawer layouts, three in four of StackCups' and of StackBlocks'",
    imop="the IMOP recipe with the same tiny networks",
    replay="the demonstration's poses open loop: a floor, they miss on a new layout",
    oracle="privileged ground-truth perception: the ceiling of planning and execution",
)


def stored_run(policy: str, task: str, results: Path = RESULTS) -> tuple[Path, dict] | None:
    """The stored run folder of ``policy`` (default configuration) holding ``task``, and its row."""
    for path in sorted(results.glob(f"*/{policy}/results.json")):
        run = json.loads(path.read_text())
        config = run.get("config", {})
        default = config.get("checkpoint", "default") == "default" and config.get("positioning", True)
        default = default and config.get("matcher", DEFAULT_ESTIMATOR) == DEFAULT_ESTIMATOR
        # the policies other than ManiLong-Shot record none of its options
        default = (
            default and config.get("relative_moves", True) and config.get("regions", DEFAULT_REGIONS) == DEFAULT_REGIONS
        )
        if default and config.get("decompose", "rules") == "rules" and task in run["tasks"]:
            return path.parent, run["tasks"][task]
    return None


def expectation(policy: str, task: str, results: Path = RESULTS) -> str:
    """One line: the stored success rate of ``policy`` on ``task`` (mean ± std over seeds, episodes, where) and
    why; says so when there is no stored run."""
    found = stored_run(policy, task, results)
    why = WHY.get(policy, "")
    if found is None:
        return f"no stored run of {policy} on {task} to compare with" + (f" ({why})" if why else "")
    folder, row = found
    where = folder.relative_to(results.parent) if folder.is_relative_to(results.parent) else folder
    return (
        f"{100 * row['success_mean']:.0f} % ({100 * row['success_mean']:.1f} ± {100 * row['success_std']:.1f} over "
        f"{row['episodes']} episodes in {where}; {why})"
    )
