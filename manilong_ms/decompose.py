"""Interaction-aware decomposition of one demonstration into pre-contact -> grasping -> post-contact phases.

Frames are the demonstration's state rows 0..T (T control steps). A phase is ``{stage, start, end, reason}``
with inclusive frame bounds; phases are contiguous, in the repeating stage order, and cover every frame.
Post-contact phases also carry ``release``: the frame at which the gripper opened again, which is the phase's
end except for the last one, which runs to the end of the demo (the retreat after the final release is part
of the last interaction, so a StackBlocks demo is exactly 4 x 3 = 12 phases).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STAGES = ("pre-contact", "grasping", "post-contact")


class PhaseError(ValueError):
    """A decomposition is malformed (order, contiguity, coverage, bounds); the message says how."""


@dataclass
class Phase:
    stage: str
    start: int
    end: int
    reason: str = ""
    release: int | None = None

    def as_dict(self) -> dict:
        out = dict(stage=self.stage, start=self.start, end=self.end, reason=self.reason)
        if self.release is not None:
            out["release"] = self.release
        return out


@dataclass(frozen=True)
class RuleConfig:
    """Thresholds of the rule-based decomposer."""

    velocity_threshold: float = 0.05
    """rad/s: the arm is at rest when the norm of its joint velocities is below this"""
    finger_motion_threshold: float = 5e-4
    """m per step: the fingers are moving when the opening changes by more than this"""
    smooth_window: int = 3
    """frames of the running median applied to both signals against sensor noise (1: off)"""
    closed_below: float = 0.0
    """gripper command below this means "close" (the xArm7 gripper action is 1 open, -1 closed)"""


@dataclass
class Decomposition:
    phases: list[Phase]
    events: list[dict] = field(default_factory=list)
    """the detected interaction boundaries: ``{step, type: grasp|release}``"""
    method: str = "rules"
    note: str = ""

    def as_dict(self) -> dict:
        return dict(method=self.method, note=self.note, phases=[p.as_dict() for p in self.phases], events=self.events)


def _median(x: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(x) < window:
        return x
    pad = window // 2
    padded = np.pad(x, (pad, window - 1 - pad), mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, window), axis=-1)


def decompose_rules(
    gripper_command: np.ndarray, gripper_opening: np.ndarray, qvel: np.ndarray, cfg: RuleConfig = RuleConfig()
) -> Decomposition:
    """Rule-based phases from the gripper command (T,), the finger opening (T+1,) and the arm joint
    velocities (T+1, n): pre-contact ends when the arm comes to rest before the gripper closes; grasping lasts
    until the fingers stop closing (contact); post-contact until the fingers start opening again."""
    command = np.asarray(gripper_command, dtype=np.float64).reshape(-1)
    opening = _median(np.asarray(gripper_opening, dtype=np.float64).reshape(-1), cfg.smooth_window)
    speed = _median(np.linalg.norm(np.asarray(qvel, dtype=np.float64), axis=-1), cfg.smooth_window)
    n_frames = len(command) + 1
    if len(opening) != n_frames or len(speed) != n_frames:
        raise PhaseError(f"signals disagree: {len(command)} commands, {len(opening)} openings, {len(speed)} velocities")
    closed = command < cfg.closed_below
    closes = [t for t in range(len(closed)) if closed[t] and (t == 0 or not closed[t - 1])]
    d_open = np.diff(opening)
    phases: list[Phase] = []
    events: list[dict] = []
    cursor = 0
    for t_close in closes:
        if t_close < cursor:
            continue
        rest = t_close
        while rest > cursor and speed[rest - 1] < cfg.velocity_threshold:
            rest -= 1
        rest = max(rest, cursor + 1) if cursor else rest
        t_open = next((t for t in range(t_close, len(closed)) if not closed[t]), None)
        limit = t_open if t_open is not None else n_frames - 1
        contact = next((r for r in range(t_close + 1, limit) if -d_open[r] < cfg.finger_motion_threshold), limit)
        contact = max(contact, rest + 1)
        if cursor < rest:
            phases.append(Phase("pre-contact", cursor, rest - 1, "gripper open, arm moving to the object"))
        elif phases:  # a re-grasp without moving: the previous phase absorbs nothing, keep the order valid
            phases.append(Phase("pre-contact", cursor, cursor, "gripper reopened and closes again at once"))
            rest = cursor + 1
        phases.append(Phase("grasping", rest, contact - 1, "arm at rest, gripper closing"))
        events.append(dict(step=contact, type="grasp"))
        if t_open is None:
            phases.append(Phase("post-contact", contact, n_frames - 1, "holding until the demo ends"))
            cursor = n_frames
            break
        release = next((r for r in range(t_open, n_frames - 1) if d_open[r] > cfg.finger_motion_threshold), t_open)
        release = max(release, contact + 1)
        events.append(dict(step=release, type="release"))
        phases.append(Phase("post-contact", contact, release - 1, "holding, until the gripper opens", release))
        cursor = release
    if not phases:
        phases.append(Phase("pre-contact", 0, n_frames - 1, "the gripper never closes"))
    elif cursor < n_frames:
        last = phases[-1]
        phases[-1] = Phase(last.stage, last.start, n_frames - 1, last.reason + "; then retreating", last.release)
    validate_phases([p.as_dict() for p in phases], n_frames)
    return Decomposition(phases, events, "rules")


def validate_phases(phases: list[dict], n_frames: int) -> list[Phase]:
    """Checks a decomposition (from the rules or from a VLM) and returns it as Phases; raises PhaseError."""
    if not isinstance(phases, list) or not phases:
        raise PhaseError("expected a non-empty JSON list of phases")
    out = []
    for i, p in enumerate(phases):
        if not isinstance(p, dict) or not {"stage", "start", "end"} <= set(p):
            raise PhaseError(f"phase {i} must be an object with stage, start, end (got {p!r})")
        if p["stage"] not in STAGES:
            raise PhaseError(f"phase {i}: unknown stage {p['stage']!r} (expected one of {STAGES})")
        try:
            start, end = int(p["start"]), int(p["end"])
        except (TypeError, ValueError):
            raise PhaseError(f"phase {i}: start/end must be integers (got {p['start']!r}, {p['end']!r})") from None
        if p["stage"] != STAGES[i % 3]:
            raise PhaseError(f"phase {i} is {p['stage']!r} but the order requires {STAGES[i % 3]!r}")
        if start > end:
            raise PhaseError(f"phase {i}: start {start} after end {end}")
        expected = out[-1].end + 1 if out else 0
        if start != expected:
            raise PhaseError(f"phase {i} starts at {start}, expected {expected} (phases must be contiguous)")
        out.append(Phase(p["stage"], start, end, str(p.get("reason", "")), p.get("release")))
    if out[-1].end != n_frames - 1:
        raise PhaseError(f"phases end at frame {out[-1].end}, the demo at {n_frames - 1} (must cover it all)")
    return out


def events_from_phases(phases: list[Phase]) -> list[dict]:
    """The interaction boundaries a decomposition implies: grasp at each post-contact start, release at each
    post-contact ``release`` (or end, when the phase is followed by another one)."""
    events = []
    for i, p in enumerate(phases):
        if p.stage != "post-contact":
            continue
        events.append(dict(step=p.start, type="grasp"))
        release = p.release if p.release is not None else (p.end + 1 if i + 1 < len(phases) else None)
        if release is not None:
            events.append(dict(step=release, type="release"))
    return events


def boundary_scores(predicted: list[dict], true: list[dict], tolerance: int = 2) -> dict:
    """Precision and recall of predicted interaction events against the true ones: a prediction matches an
    unmatched true event of the same type within ``tolerance`` frames (one to one, nearest first)."""
    unmatched = list(true)
    hits = 0
    for ev in sorted(predicted, key=lambda e: e["step"]):
        cands = [t for t in unmatched if t["type"] == ev["type"] and abs(t["step"] - ev["step"]) <= tolerance]
        if cands:
            unmatched.remove(min(cands, key=lambda t: abs(t["step"] - ev["step"])))
            hits += 1
    return dict(
        precision=hits / len(predicted) if predicted else 1.0,
        recall=hits / len(true) if true else 1.0,
        matched=hits,
        predicted=len(predicted),
        true=len(true),
        tolerance=tolerance,
    )


def macro_steps(phase: Phase, every: int = 5) -> list[int]:
    """The paper's macro-steps of one phase: one frame every ``every`` frames from its first, plus its last
    frame, kept even when closer than ``every`` frames to the previous macro-step."""
    frames = list(range(phase.start, phase.end + 1, every))
    if frames[-1] != phase.end:
        frames.append(phase.end)
    return frames


def keyframes(gripper_command: np.ndarray, qvel: np.ndarray, stopping_delta: float = 0.1) -> list[int]:
    """The C2F-ARM / PerAct keyframe heuristic (``keypoint_discovery`` of their released code), the frames IMOP
    imitates instead of interaction phases: every frame where the gripper state changes, where the arm stops (all
    joint velocities within ``stopping_delta`` rad/s, the gripper steady for the frames around it, at most every
    fifth frame), and the last frame. Inputs as ``decompose_rules``'s: commands (T,), velocities (T+1, n)."""
    command = np.asarray(gripper_command, dtype=np.float64).reshape(-1)
    qvel = np.asarray(qvel, dtype=np.float64)
    n_frames = len(command) + 1
    if len(qvel) != n_frames:
        raise PhaseError(f"signals disagree: {len(command)} commands, {len(qvel)} velocities")
    is_open = np.concatenate([[True], command >= 0])  # frame t's state follows command t - 1; frame 0 is open
    found, buffer = [], 0
    for t in range(n_frames):
        steady = 2 <= t < n_frames - 2 and is_open[t] == is_open[t + 1] == is_open[t - 1] == is_open[t - 2]
        stopped = buffer <= 0 and steady and t != n_frames - 2 and bool(np.allclose(qvel[t], 0, atol=stopping_delta))
        buffer = 4 if stopped else buffer - 1
        if t and (is_open[t] != is_open[t - 1] or t == n_frames - 1 or stopped):
            found.append(t)
    if len(found) > 1 and found[-1] - 1 == found[-2]:
        found.pop(-2)
    return found
