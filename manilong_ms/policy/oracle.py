"""The ``oracle`` baseline (privileged): ground-truth invariant region and correspondences from the simulator's
segmentation and object poses, then the same Procrustes and planner as ManiLong-Shot. It measures the ceiling of
the execution pipeline (perception removed), not a method; every report labels it as privileged.

Per decision the demo's frames are taken in order (no routing), and frame k's action A_k (the TCP pose of frame
k + 1) is carried into the live scene by the kind of motion the demo made (``base.carried_by``, the rule
ManiLong-Shot follows too):

- a gripper-only frame (A_k is the frame's own TCP pose) keeps the live TCP where it is;
- a motion without collision checking (the demo's short linear approach, lift, pull, lower, retreat) and a turn
  of the hand in place are relative to the gripper: A = TCP_live TCP_k^-1 A_k;
- a planned, collision-checked motion is relative to its invariant region: the segment of frame k nearest to
  where the interaction it leads to happens (the TCP of the next gripper-only frame, when only motions without
  collision checking lie between; otherwise A_k itself), leaving out what the gripper holds and the static table,
  ground and background. Its ground-truth correspondences pair each demo region point with the live point of the
  same object that the true object motion T = P_live P_k^-1 brings it nearest to (mutual nearest neighbours within
  ``RADIUS``; P_live turned about a symmetric object's axis to the equivalent nearest P_k, except for the task's
  ``layout_spins``); the weighted Procrustes of those pairs (``geometry.pose_from_correspondence``, as the
  matcher's) gives the live pose. When the live cloud shows too little of the object (fewer than ``MIN_PAIRS``
  pairs, or pairs along a strip: ``MIN_SPREAD``) the true motion T is used directly. While the
  gripper holds an object, the pose also corrects for where that object sits in the live grasp against the demo's
  (the true counterpart of the positioning network): the held object, not the TCP, is brought to its demo pose
  relative to the region, or, for a symmetric object, to the equivalent of that pose that puts the hand where the
  demo's stands against the region (``symmetric_place``): a cube the live hand took by its other pair of faces is
  put down with the fingers opening across BlockPyramid's row, as the demo's do, not along it into the cubes placed
  before.
"""

from __future__ import annotations

import numpy as np
import torch

from manilong_ms.demos import Demo, DemoError
from manilong_ms.geometry import (
    HALF_TURN,
    axis_turn,
    mutual_nearest,
    pose_array_matrix,
    pose_from_correspondence,
    pose_gap,
    transform_points,
    turn_angle,
)
from manilong_ms.labels import held_objects
from manilong_ms.observation import Observation, Segmentation
from manilong_ms.policy.base import (
    Action,
    HandTurn,
    Policy,
    carried_by,
    demo_table,
    interaction_pose,
    register_policy,
    relative_pose,
    turned_about_object,
)
from manilong_ms.tasks.registry import get_task

STATIC_CLASSES = ("background", "table", "ground", "robot")
RADIUS = 0.01
"""m: ground-truth correspondences are mutual nearest neighbours closer than this after the true object motion"""
MIN_PAIRS = 8
MIN_SPREAD = 0.01
"""m: the pairs' spread across their main direction (RMS, the second principal axis) below which their Procrustes
is ill-conditioned and the true motion is used: a strip of a tray's rim seen past the hand, 8 cm by 3 mm, put the
grasp 7 degrees and 2.5 cm off"""


def symmetric_equivalent(pose: np.ndarray, near: np.ndarray, symmetry: tuple[int, str] | None) -> np.ndarray:
    """``pose`` (4x4) of an object that looks the same turned about its own axis (``symmetry``: (order, axis), order
    0: by any angle, n: by multiples of 2 pi / n; None: not symmetric), turned to the equivalent pose whose rotation
    is nearest ``near``'s: a cup's spin is no part of its ground truth."""
    if symmetry is None:
        return pose
    order, axis = symmetry
    turn = turn_angle(pose[:3, :3].T @ near[:3, :3], axis)
    if order > 0:
        turn = 2 * np.pi / order * np.round(turn * order / (2 * np.pi))
    return pose @ axis_turn(turn, axis)


def symmetric_place(
    place: np.ndarray, hand: np.ndarray, live: np.ndarray, grasp: np.ndarray, symmetry: tuple[int, str] | None
) -> np.ndarray:
    """Where a held object goes: ``place`` (4x4, the demo's place of the object, carried by the region), for an
    object with ``symmetry`` turned to the equivalent whose hand (the object held as now, ``grasp``: its pose in the
    TCP's frame) stands as ``hand`` (the demo's TCP there) or half turned about its approach axis (the fingers open
    along the same line), of those two the one nearer the object's ``live`` pose (the lesser turn of the hand)."""
    if symmetry is None:
        return place
    stands = (symmetric_equivalent(place, hand @ turn @ grasp, symmetry) for turn in (np.eye(4), HALF_TURN))
    return min(stands, key=lambda pose: pose_gap(pose, live)[1])


def _spread(points: np.ndarray) -> float:
    """The RMS spread (m) of ``points`` (K, 3) along their second principal axis."""
    return float(np.linalg.svd(points - points.mean(0), compute_uv=False)[1] / np.sqrt(len(points)))


@register_policy
class OraclePolicy(Policy):
    name = "oracle"
    privileged = True

    def reset(self, demo: Demo) -> None:
        missing = [k for k, f in enumerate(demo.decisions) if "poses" not in f or "seg" not in f]
        if missing:
            raise DemoError(
                f"the oracle needs the object poses and segmentation of every decision frame; {demo.task_id} seed "
                f"{demo.seed} lacks them at frames {missing[:5]} (recorded before they were kept: regenerate it)"
            )
        self.demo, self.table, self.decision = demo, demo_table(demo), 0
        self.symmetry = get_task(demo.task_id).symmetry
        self.region_symmetry = get_task(demo.task_id).region_symmetry
        self.grip_axis = get_task(demo.task_id).grip_axis
        self.carry = carried_by(self.table)
        self.hand_turn = HandTurn()
        self.references: list[str] = []
        """per decision: what the action was carried by (``hold``, ``gripper``, or ``<segment>:<pairs|pose>``)"""

    def act(self, obs: Observation, segmentation: Segmentation | None = None) -> Action | None:
        if segmentation is None:
            raise TypeError("the oracle is privileged: it acts on the observation and its segmentation")
        seg, k = segmentation, self.decision
        if k >= len(self.table) - 1:
            return None
        self.decision += 1
        self.hand_turn.observe(obs.tcp_pose)
        target = self.table["action"][k].double().numpy()
        collision = bool(self.table["collision"][k])
        equivalents: tuple[np.ndarray, ...] = ()
        if self.carry[k] == "region":
            pose, reference, equivalents = self._carry_by_region(k, target, obs, seg)
        else:
            tcp = self.table["tcp"][k].double().numpy()
            pose = relative_pose(self.carry[k], obs.tcp_pose, tcp, target, self.hand_turn.offset)
            reference = self.carry[k]
        self.references.append(reference)
        action = Action(
            pose=pose,
            gripper_open=bool(self.table["action_gripper_open"][k] > 0.5),
            collision=collision,
            demo_step=k,
            equivalents=equivalents,
            gripper_command=float(self.table["action_gripper_command"][k]),
        )
        self.hand_turn.executed(action)
        return action

    def region(self, k: int, live_names: set[str]) -> str:
        """The ground-truth invariant region of frame k: the name of its segment nearest to where the interaction it
        leads to happens (``base.interaction_pose``)."""
        target = interaction_pose(self.table, self.carry, k)
        frame = self.demo.decisions[k]
        held = held_objects(self.demo, frame["step"])
        best, best_distance = None, np.inf
        for seg_id in np.unique(frame["seg"]):
            name, cls = self.demo.id_map[int(seg_id)]
            if cls in STATIC_CLASSES or name in held or name not in live_names or name not in frame["poses"]:
                continue
            points = frame["xyz"][frame["seg"] == seg_id].astype(np.float64)
            distance = float(np.linalg.norm(points - target[:3, 3], axis=1).min())
            if distance < best_distance:
                best, best_distance = name, distance
        if best is None:
            raise RuntimeError(f"oracle: frame {k} of the demo shows no object that the live scene has")
        return best

    def _carry_by_region(
        self, k: int, target: np.ndarray, obs: Observation, seg: Segmentation
    ) -> tuple[np.ndarray, str, tuple[np.ndarray, ...]]:
        """The live pose, what carried it, and its equivalents for a symmetric object: the one held, or where the
        gripper is open the region's object it goes to (a new grasp, planned from the demo's form: the hand's offset
        starts afresh; a closed empty hand pushing a door keeps its half turn), and for a bar the open hand goes to
        grip (``grip_axes``) the grip turned about the bar."""
        frame = self.demo.decisions[k]
        held = held_objects(self.demo, frame["step"]) & set(seg.poses) & set(frame["poses"])
        opened = bool(self.table["gripper_open"][k] > 0.5)
        if opened:
            self.hand_turn.reset()
        pose, reference = self._region_pose(k, target, obs, seg)
        motion = pose @ np.linalg.inv(target)
        pose = self.hand_turn.live(pose)
        demo_tcp = self.hand_turn.live(self.table["tcp"][k].double().numpy())  # turned as the live hand is
        equivalents: tuple[np.ndarray, ...] = ()
        if opened:
            name = reference.split(":")[0]
            live_object = pose_array_matrix(seg.poses[name])
            equivalents = turned_about_object(pose, np.linalg.inv(pose) @ live_object, self.symmetry(name))
            axis = self.grip_axis(name)
            if axis is not None:  # the bar's line through where the hand grips it, in the object's orientation
                bar = live_object.copy()
                bar[:3, 3] = (motion @ interaction_pose(self.table, self.carry, k))[:3, 3]
                equivalents += turned_about_object(pose, np.linalg.inv(pose) @ bar, (0, axis))
        for name in held:
            demo_grasp = np.linalg.inv(demo_tcp) @ pose_array_matrix(frame["poses"][name])
            symmetry = self.symmetry(name)
            live = pose_array_matrix(seg.poses[name])
            live_grasp = np.linalg.inv(obs.tcp_pose) @ live
            target = symmetric_place(pose @ demo_grasp, pose, live, live_grasp, symmetry)
            pose = target @ np.linalg.inv(live_grasp)
            equivalents = turned_about_object(pose, live_grasp, symmetry)
        return pose, reference, equivalents

    def _region_pose(self, k: int, target: np.ndarray, obs: Observation, seg: Segmentation) -> tuple[np.ndarray, str]:
        frame = self.demo.decisions[k]
        name = self.region(k, set(seg.poses))
        demo_pose = pose_array_matrix(frame["poses"][name])
        live = symmetric_equivalent(pose_array_matrix(seg.poses[name]), demo_pose, self.region_symmetry(name))
        motion = live @ np.linalg.inv(demo_pose)
        demo_ids = [i for i, (n, _) in self.demo.id_map.items() if n == name]
        live_ids = [i for i, (n, _) in seg.id_map.items() if n == name]
        src = torch.from_numpy(frame["xyz"][np.isin(frame["seg"], demo_ids)].astype(np.float64))
        dst = torch.from_numpy(np.asarray(obs.xyz)[np.isin(seg.ids, live_ids)].astype(np.float64))
        pairs = mutual_nearest(transform_points(torch.from_numpy(motion), src), dst, RADIUS)
        if len(pairs) >= MIN_PAIRS and _spread(src[pairs[:, 0]].numpy()) >= MIN_SPREAD:
            corr = torch.zeros(1, len(src), len(dst), dtype=torch.float64)
            corr[0, pairs[:, 0], pairs[:, 1]] = 1.0
            reg = pose_from_correspondence(src[None], dst[None], corr, torch.from_numpy(target)[None], len(pairs))
            if bool(reg.ok[0]):
                return reg.transform[0].numpy(), f"{name}:pairs"
        return motion @ target, f"{name}:pose"
