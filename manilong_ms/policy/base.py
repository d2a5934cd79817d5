"""The policy interface every method and baseline implements: one demonstration in (``reset``), actions out (``act``).

A policy sees an ``Observation`` per decision (fused point cloud, joint positions, TCP pose, gripper opening) and
never the object segmentation, except the privileged ``oracle`` baseline (``Policy.privileged``), which measures
the execution pipeline's ceiling.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDict

from manilong_ms.decompose import Phase
from manilong_ms.demos import Demo
from manilong_ms.frames import demo_frames
from manilong_ms.geometry import HALF_TURN, axis_turn, pose_gap, poses_near
from manilong_ms.observation import Observation, Segmentation


@dataclass
class Action:
    """Target TCP pose (world frame), gripper command after the motion, and whether to plan around the scene."""

    pose: np.ndarray  # (4, 4)
    gripper_open: bool
    collision: bool
    demo_step: int | None = None
    """the demo decision frame the action was derived from (diagnostics)"""
    gripper_command: float | None = None
    """the gripper action to send (normalised, 1 fully open, -1 closed) where the demo's differs from fully open or
    closed: SetupChess's fingers open 4 cm to come down between pieces; None: fully open or closed"""
    equivalents: tuple[np.ndarray, ...] = ()
    """TCP poses (4, 4) that put the held object where ``pose`` does, or grip the object about to be grasped as
    ``pose`` does, turned about its axis of symmetry (``turned_about_object``), tried in order where ``pose`` cannot
    be reached"""


SYMMETRY_TURNS = tuple(np.radians([15, -15, 30, -30, 45, -45, 60, -60, 75, -75, 90, -90]))
"""the turns of an object symmetric about its axis (a cup, a bottle, a plate) that ``turned_about_object`` offers,
least first; within 90 degrees, so that ``HandTurn`` never takes a turned hand for a half-turned one (a tray's half
turn is not offered)"""


def turned_about_object(
    pose: np.ndarray, in_tcp: np.ndarray, symmetry: tuple[int, str] | None
) -> tuple[np.ndarray, ...]:
    """The TCP goals equivalent to ``pose`` (4x4) for an object at ``in_tcp`` (its pose in the frame of the TCP at
    ``pose``: held, or about to be gripped) that looks the same turned about its own axis (``symmetry``: (order,
    axis), order 0: by any angle, n: by multiples of 2 pi / n; None: not symmetric): ``pose`` with the object turned
    about that axis by each of ``SYMMETRY_TURNS`` that is such a turn (a block's quarter turns, none of a tray's
    half turns). A demo's place pose of a cup may be out of reach, or in a wall, in the live layout while the cup
    turned is not; a plate in an outer slot of the basket is gripped further round its rim, clear of the wall."""
    if symmetry is None:
        return ()
    order, axis = symmetry
    turns = [
        t for t in SYMMETRY_TURNS if order == 0 or abs(t * order / (2 * np.pi) - round(t * order / (2 * np.pi))) < 1e-6
    ]
    return tuple(pose @ in_tcp @ axis_turn(turn, axis) @ np.linalg.inv(in_tcp) for turn in turns)


Estimator = Literal["learned", "registration", "hybrid"]
ESTIMATORS: tuple[str, ...] = Estimator.__args__
"""pose estimators (``--matcher``): how a routed region is found in the live cloud: the learned matcher and
weighted Procrustes (the paper's), geometric registration (``manilong_ms.registration``), or registration started
where the learned matcher puts the region"""
DEFAULT_ESTIMATOR: Estimator = "registration"
"""ManiLong-Shot's estimator unless ``--matcher`` says otherwise: on the unseen long-horizon tasks it puts far more
decisions within tolerance than the learned matcher (results/README.md, the diagnosis)"""

RegionSource = Literal["network", "contact"]
REGION_SOURCES: tuple[str, ...] = RegionSource.__args__
"""where a demo frame's invariant region comes from (``--regions``): the segment of the frame's cloud where the
demo's motion leads (``registration.contact_region``), or the region network (the paper's)"""
DEFAULT_REGIONS: RegionSource = "contact"

PERCEPTION = ("region", "demo-routing", "routing", "matching", "procrustes", "registration")
"""the parts of a learned policy's perception that ``Policy.perception`` times"""
IN_RESET = ("region", "demo-routing")
"""the parts that run once per demonstration, in ``reset``: region prediction on every demo frame and the router's
encoding of the demo's steps; the others run in every ``act``"""


@dataclass(frozen=True)
class PolicyOptions:
    """What ``manilong eval`` and ``diagnose`` configure a policy with; each policy takes the options that apply to
    it (``Policy.factory``)."""

    checkpoint: Path | None = None
    """a folder holding region/, matcher/ and router/ runs (None: the committed tiny models)"""
    positioning: bool = True
    decompose: str = "rules"
    estimator: str = DEFAULT_ESTIMATOR
    relative_moves: bool = True
    regions: str = DEFAULT_REGIONS


POLICY_CLASSES: dict[str, type[Policy]] = {}
"""every policy by name, in registration order (``register_policy``)"""


def register_policy(cls: type[Policy]) -> type[Policy]:
    """Class decorator: makes the policy known by its ``name`` to the CLI, evaluation and reports."""
    if cls.name in POLICY_CLASSES:
        raise ValueError(f"a policy named {cls.name!r} is already registered ({POLICY_CLASSES[cls.name].__name__})")
    POLICY_CLASSES[cls.name] = cls
    return cls


class Policy(ABC):
    name: str = "policy"
    privileged: bool = False
    """True only for the oracle baseline: the evaluation gives it the segmentation and object poses beside the
    observation; every other policy gets ``segmentation=None``"""
    perception: Mapping[str, float] = MappingProxyType({})
    """seconds spent in each part of ``PERCEPTION`` since ``reset`` (those of ``IN_RESET`` run in ``reset``);
    empty for policies without learned perception"""

    @abstractmethod
    def reset(self, demo: Demo) -> None:
        """Takes the one demonstration of the task to imitate."""

    @classmethod
    def factory(cls, options: PolicyOptions) -> Callable[[], Policy]:
        """A picklable constructor of the policy with ``options`` (what evaluation workers call)."""
        return cls

    @abstractmethod
    def act(self, obs: Observation, segmentation: Segmentation | None = None) -> Action | None:
        """The next action, or None when the policy considers the task done; ``segmentation`` only for a
        privileged policy."""


def demo_table(demo: Demo, phases: list[Phase] | None = None) -> TensorDict:
    """The demo's decision frames as one table (the same rows the training tables hold)."""
    rows = demo_frames(demo, 0, 0, validation=False, phases=phases)
    return TensorDict({k: torch.from_numpy(v) for k, v in rows.items()}, batch_size=[len(rows["step"])])


Carry = Literal["hold", "gripper", "region"]
"""how a demo frame's action is carried into the live scene (``carried_by``)"""
CARRIES: tuple[str, ...] = Carry.__args__


def carried_by(table: TensorDict) -> list[Carry]:
    """Per demo frame, how its action A_k is carried into the live scene, read from the demo's own motion (its TCP
    poses and collision flags, no ground truth): ``hold`` where only the gripper moves (A_k is the frame's own TCP
    pose), ``gripper`` for a motion the demo made without collision checking (the short straight approach, lift,
    pull, lower, retreat) or a turn of the hand in place (the TCP stays where it is): relative to the gripper, and
    ``region`` for a planned, collision-checked motion: relative to the frame's invariant region. (Carried by the
    gripper, a turn in place at the rest position lands where the rest position is, not wherever an object moved.)"""
    actions, tcps = table["action"].double().numpy(), table["tcp"].double().numpy()
    carry: list[Carry] = []
    for action, tcp, collision in zip(actions, tcps, table["collision"].tolist(), strict=True):
        if poses_near(action, tcp):
            carry.append("hold")
        elif not collision or poses_near(action, tcp, degrees=180.0):
            carry.append("gripper")
        else:
            carry.append("region")
    return carry


def interaction_pose(table: TensorDict, carry: list[Carry], k: int) -> np.ndarray:
    """Where the interaction that frame ``k``'s motion leads to happens, read from the demo: the TCP pose of the
    next gripper-only frame if only motions without collision checking lie between (the planned approach, then the
    straight descent to the grasp), else frame ``k``'s action pose."""
    for j in range(k + 1, len(table) - 1):
        if carry[j] == "hold":
            return table["tcp"][j].double().numpy()
        if bool(table["collision"][j]):
            break
    return table["action"][k].double().numpy()


def relative_pose(
    carry: Carry, live_tcp: np.ndarray, demo_tcp: np.ndarray, action: np.ndarray, offset: np.ndarray | None = None
) -> np.ndarray:
    """The live pose of a ``hold`` or ``gripper`` frame's action: the live TCP, or the demo's motion from its TCP
    (``demo_tcp``) to ``action`` made from the live TCP: ``live_tcp demo_tcp^-1 action``; from a live hand that
    stands at ``offset`` from the demo's form (``HandTurn``: half a turn about the approach axis, or turned about a
    gripped object's axis), the motion is made in the demo's form and the offset kept
    (``live_tcp O^-1 demo_tcp^-1 action O``), or a door swung by a half-turned hand would go the mirrored way, and a
    plate gripped further round its rim would be lifted askew."""
    if carry == "hold":
        return live_tcp
    if carry == "gripper":
        motion = np.linalg.inv(demo_tcp) @ action
        return live_tcp @ (motion if offset is None else np.linalg.inv(offset) @ motion @ offset)
    raise ValueError(f"a {carry!r} frame's action is carried by its region, not by the gripper")


HAND_TURN_METRES_PER_DEGREE = 0.002
"""``HandTurn`` takes the goal nearest the reached TCP in metres plus this per degree of rotation"""


class HandTurn:
    """How the live hand stands against the demo's: the live TCP is the demo-form TCP times ``offset`` (4x4, in the
    TCP's frame). The rollout offers an open gripper's goal and its half turn about the approach axis, nearer the
    hand's orientation first (the live hand can grip a handle turned against the demo's), then the action's
    ``equivalents`` (``rollout.action_motion``); the offset follows the one the planner reached: half a turn, or a
    turn about a symmetric object's axis (a plate gripped further round its rim). A policy calls ``observe`` with
    the live TCP before it acts and ``executed`` with the action carried out; ``live`` puts a pose of the demo's
    form into the live hand's, and ``relative_pose`` makes a demo's gripper-relative motion in the demo's form
    (``offset``). ``reset`` forgets the offset where a new grasp is planned from the demo's form."""

    def __init__(self) -> None:
        self.offset = np.eye(4)
        self._asked: Action | None = None

    def observe(self, live_tcp: np.ndarray) -> None:
        if self._asked is not None:
            pose = self._asked.pose
            reached = [np.eye(4), HALF_TURN] + [np.linalg.inv(pose) @ e for e in self._asked.equivalents]

            def gap(offset: np.ndarray) -> float:
                metres, degrees = pose_gap(pose @ offset, live_tcp)
                return metres + HAND_TURN_METRES_PER_DEGREE * degrees

            self.offset = self.offset @ min(reached, key=gap)
        self._asked = None

    def executed(self, action: Action) -> None:
        self._asked = action

    def live(self, pose: np.ndarray) -> np.ndarray:
        return pose @ self.offset

    def reset(self) -> None:
        self.offset = np.eye(4)


def observation_row(obs: Observation, gripper_open: bool, points: int) -> TensorDict:
    """A live observation as a one-row table with the columns ``frame_clouds`` reads."""
    xyz = torch.from_numpy(np.asarray(obs.xyz[:points], dtype=np.float32))
    tcp = torch.from_numpy(np.asarray(obs.tcp_pose, dtype=np.float32))
    return TensorDict(
        dict(
            xyz=xyz[None],
            rgb=torch.from_numpy(np.asarray(obs.rgb[:points], dtype=np.uint8))[None],
            tcp=tcp[None],
            action=tcp[None],
            gripper_open=torch.tensor([float(gripper_open)]),
            qpos=torch.from_numpy(np.asarray(obs.qpos, dtype=np.float32))[None],
        ),
        batch_size=[1],
    )
