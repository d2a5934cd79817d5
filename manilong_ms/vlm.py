"""VLM-based decomposition through any OpenAI-compatible chat-completions endpoint, with the paper's prompt.

The answer must be a JSON list of phases; it is validated (JSON, stage order, contiguity, coverage, bounds)
and an invalid or failed answer is retried up to ``retries`` times. Then either ``VLMError`` is raised or,
with ``fallback=True``, the rule-based decomposition is returned with a note saying so.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np
import requests

from manilong_ms.decompose import Decomposition, PhaseError, RuleConfig, decompose_rules, events_from_phases
from manilong_ms.decompose import validate_phases as _validate

PROMPT = """Task Objective:
Please review a time-ordered sequence of data and identify the key phases or sub-tasks within it. The task should \
be segmented into the following repeating phases: `pre-contact`, `grasping`, `post-contact`. Continue identifying \
and segmenting the phases in this sequence (pre-contact -> grasping -> post-contact -> pre-contact -> grasping -> \
post-contact...) until the entire task is completed.

Input Format Explanation:
You will receive a sequence of data with multiple time steps. Each time step will contain the following fields \
(which can be omitted or replaced as per the actual task):
[{"t": 0, "obs": "observation at timestep 0", "action": "action taken at timestep 0", "event": "optional event log", \
"sensor": {"gripper_state": ..., "joint_velocity": ..., ...}}, ...]

Output Format Requirements:
Please return the identified phases in JSON format. Each phase should contain the following fields:
[{"stage": "name of the stage (e.g., pre-contact, grasping, post-contact)", "start": start_timestep, \
"end": end_timestep, "reason": "brief reason for identifying this segment"}, ...]

Please ensure:
- All phases are continuous and non-overlapping.
- Each phase boundary is determined based on input data (e.g., changes in gripper state, joint velocity, action \
intent, or state transitions).
- The sequence of phases must repeat in the following order until the entire task is completed: `pre-contact -> \
grasping -> post-contact -> pre-contact -> grasping -> post-contact ...`

Task Instructions:
[Task Type A]: Physical Interaction Phase Identification
Segment physical interaction phases based on signals like object contact, grasping, placing, etc.

Example Output (for reference):
[{"stage": "pre-contact", "start": 0, "end": 14, "reason": "The end-effector moves toward the target object while \
the gripper remains fully open. The phase ends when the joint velocity converges to zero before grasping."},
 {"stage": "grasping", "start": 15, "end": 17, "reason": "The gripper begins to close."},
 {"stage": "post-contact", "start": 18, "end": 40, "reason": "The object has been grasped and is being moved toward \
the target location."}]

Timesteps t are frame indices; the first phase must start at t=0 and the last must end at t={last}. Answer with \
the JSON list only.

Data:
"""


class VLMError(RuntimeError):
    """The endpoint could not give a valid decomposition within the retries; the message says why."""


@dataclass(frozen=True)
class VLMConfig:
    """Where and how to ask. Defaults come from the environment so hosted APIs and local servers both work."""

    base_url: str = field(
        default_factory=lambda: os.environ.get(
            "MANILONG_VLM_BASE_URL", os.environ.get("OPENAI_BASE_URL", "https://api.openai.com/v1")
        )
    )
    model: str = field(default_factory=lambda: os.environ.get("MANILONG_VLM_MODEL", "gpt-4o"))
    api_key_env: str = "OPENAI_API_KEY"
    """name of the environment variable holding the API key (none is sent when it is unset)"""
    timeout: float = 60.0
    retries: int = 3
    max_steps: int = 300
    """at most this many time steps are sent (evenly spaced, plus every gripper change and its neighbours)"""
    fallback: bool = False
    """on failure, return the rule-based decomposition instead of raising"""


def demo_steps(gripper_command: np.ndarray, gripper_opening: np.ndarray, qvel: np.ndarray, max_steps: int) -> list:
    """The time-ordered steps sent to the VLM: gripper command, finger opening, joint-velocity norm."""
    n = len(gripper_opening)
    command = np.append(gripper_command, gripper_command[-1])
    speed = np.linalg.norm(qvel, axis=-1)
    changes = [t for t in range(1, n) if (command[t] < 0) != (command[t - 1] < 0)]
    keep = set(np.linspace(0, n - 1, min(n, max_steps)).round().astype(int).tolist())
    keep |= {min(max(t + d, 0), n - 1) for t in changes for d in range(-3, 6)}
    steps = []
    for t in sorted(keep):
        row = dict(
            t=t,
            action="close gripper" if command[t] < 0 else "open gripper",
            sensor=dict(gripper_state=round(float(gripper_opening[t]), 4), joint_velocity=round(float(speed[t]), 4)),
        )
        if t in changes:
            row["event"] = "gripper command changed to " + ("close" if command[t] < 0 else "open")
        steps.append(row)
    return steps


def parse_answer(content: str, n_frames: int) -> list:
    """JSON phases out of a chat answer (code fences and prose around the list are tolerated)."""
    start, end = content.find("["), content.rfind("]")
    if start < 0:
        raise PhaseError(f"the answer holds no JSON list: {content[:200]!r}")
    try:
        phases = json.loads(content[start : end + 1] if end > start else content[start:])
    except json.JSONDecodeError as err:
        raise PhaseError(f"the answer is not valid JSON ({err.msg} at position {err.pos})") from None
    return _validate(phases, n_frames)


def ask(cfg: VLMConfig, prompt: str) -> str:
    """One chat-completions request; returns the answer's text. Raises VLMError on transport problems."""
    headers = {"Content-Type": "application/json"}
    key = os.environ.get(cfg.api_key_env)
    if key:
        headers["Authorization"] = f"Bearer {key}"
    body = dict(model=cfg.model, temperature=0, messages=[dict(role="user", content=prompt)])
    url = cfg.base_url.rstrip("/") + "/chat/completions"
    try:
        resp = requests.post(url, json=body, headers=headers, timeout=cfg.timeout)
    except requests.Timeout:
        raise VLMError(f"{url}: no answer within {cfg.timeout} s") from None
    except requests.ConnectionError as err:  # its message nests the whole urllib3 retry chain
        reason = "connection refused" if "refused" in str(err).lower() else type(err).__name__
        raise VLMError(f"{url}: request failed ({reason})") from None
    except requests.RequestException as err:
        raise VLMError(f"{url}: request failed ({err})") from None
    if resp.status_code != 200:
        raise VLMError(f"{url}: HTTP {resp.status_code}: {resp.text[:200]}")
    try:
        return resp.json()["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError):
        raise VLMError(f"{url}: the response is not a chat completion: {resp.text[:200]}") from None


def decompose_vlm(
    gripper_command: np.ndarray,
    gripper_opening: np.ndarray,
    qvel: np.ndarray,
    cfg: VLMConfig = VLMConfig(),
    rules: RuleConfig | None = None,
) -> Decomposition:
    """Phases from the VLM, validated; retried, then VLMError or (``cfg.fallback``) the rules, noted."""
    n_frames = len(gripper_opening)
    steps = demo_steps(gripper_command, gripper_opening, qvel, cfg.max_steps)
    prompt = PROMPT.replace("{last}", str(n_frames - 1)) + json.dumps(steps)
    errors = []
    for attempt in range(1, cfg.retries + 1):
        try:
            phases = parse_answer(ask(cfg, prompt), n_frames)
        except (VLMError, PhaseError) as err:
            errors.append(f"attempt {attempt}: {err}")
            continue
        note = f"valid answer at attempt {attempt}" + (f" after: {'; '.join(errors)}" if errors else "")
        return Decomposition(phases, events_from_phases(phases), "vlm", note)
    if cfg.fallback:
        result = decompose_rules(gripper_command, gripper_opening, qvel, rules or RuleConfig())
        result.method, result.note = "rules (VLM fallback)", "VLM failed, fell back to the rules: " + "; ".join(errors)
        return result
    reasons = {e.split(": ", 1)[1] for e in errors}
    tried = f"no valid decomposition from {cfg.model} at {cfg.base_url} in {cfg.retries} attempts"
    raise VLMError(f"{tried}, each: {reasons.pop()}" if len(reasons) == 1 else f"{tried}: " + "; ".join(errors))
