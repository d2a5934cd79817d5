"""Ground-truth labels for training (never for a policy at test time): invariant regions and correspondences.

For two demonstrations of the same task at the same decision frame, with action poses T_a, T_b (the TCP pose
the next waypoint reaches), the invariant region is the instance segment n of demo a that, paired with a
segment of the same class in demo b, has the smallest mean displacement in the action-pose frame:
argmin_n E_{p in c_a,n} [ min_{q in c_b,m} || T_a^-1 p - T_b^-1 q || ]. Objects held by the gripper at that
frame are left out (they trivially stay put in the gripper's frame). Correspondences inside the two regions
are mutual nearest neighbours in the action-pose frame within ``radius`` (IMOP: 0.05 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from manilong_ms.demos import Demo
from manilong_ms.geometry import mutual_nearest, pose_matrix


class LabelError(ValueError):
    """The two demonstrations cannot be labelled together; the message says why."""


@dataclass
class PairLabel:
    step: int
    label: str
    region_a: str
    region_b: str
    displacement: float
    candidates: dict[str, float]
    """mean displacement (m) of every candidate segment of demo a, by name"""
    mask_a: np.ndarray
    mask_b: np.ndarray
    pairs: np.ndarray
    """(K, 2) indices into demo a's and demo b's clouds of corresponding points"""


def _to_frame(xyz: np.ndarray, pose7: np.ndarray) -> torch.Tensor:
    """Points into the frame of a pose given as (x, y, z, qw, qx, qy, qz)."""
    T = pose_matrix(torch.from_numpy(np.asarray(pose7, dtype=np.float64)))
    return (torch.from_numpy(np.asarray(xyz, dtype=np.float64)) - T[:3, 3]) @ T[:3, :3]


def action_pose(demo: Demo, k: int) -> np.ndarray:
    """The TCP pose the waypoint after decision frame ``k`` reaches: the TCP at decision frame k + 1."""
    if not 0 <= k < len(demo.decisions) - 1:
        raise LabelError(f"decision frame {k} has no next waypoint (the demo has {len(demo.decisions)} frames)")
    return demo.robot["tcp_pose"][demo.decisions[k + 1]["step"]].astype(np.float64)


def held_objects(demo: Demo, step: int) -> set[str]:
    """Names of the objects the gripper holds at state row ``step`` (from the recorded true events)."""
    held: set[str] = set()
    for ev in sorted(demo.events, key=lambda e: e["step"]):
        if ev["step"] > step:
            break
        (held.add if ev["type"] == "grasp" else held.discard)(ev["object"])
    return held


def label_pair(a: Demo, b: Demo, k: int, radius: float = 0.05) -> PairLabel:
    """Invariant region and correspondences of decision frame ``k`` of demos ``a`` and ``b``."""
    if a.task_id != b.task_id:
        raise LabelError(f"demos of different tasks: {a.task_id} and {b.task_id}")
    if len(a.decisions) != len(b.decisions) or a.decisions[k]["label"] != b.decisions[k]["label"]:
        raise LabelError(
            f"decision frame {k} is {a.decisions[k]['label']!r} in one demo and "
            f"{b.decisions[k]['label']!r} in the other"
        )
    fa, fb = a.decisions[k], b.decisions[k]
    if "xyz" not in fa or "xyz" not in fb:
        raise LabelError("demos were generated without point clouds")
    pa, pb = _to_frame(fa["xyz"], action_pose(a, k)), _to_frame(fb["xyz"], action_pose(b, k))
    skip = held_objects(a, fa["step"]) | held_objects(b, fb["step"])
    best, candidates = None, {}
    for ia in np.unique(fa["seg"]):
        name_a, cls = a.id_map[int(ia)]
        if name_a in skip:
            continue
        ma = fa["seg"] == ia
        for ib in np.unique(fb["seg"]):
            name_b, cls_b = b.id_map[int(ib)]
            if cls_b != cls or name_b in skip:
                continue
            mb = fb["seg"] == ib
            disp = float(torch.cdist(pa[ma], pb[mb]).min(1).values.mean())
            candidates[name_a] = min(disp, candidates.get(name_a, np.inf))
            if best is None or disp < best[0]:
                best = (disp, name_a, name_b, ma, mb)
    if best is None:
        raise LabelError(f"no segment of frame {k} has a same-class partner in the other demo")
    disp, name_a, name_b, ma, mb = best
    ia, ib = np.nonzero(ma)[0], np.nonzero(mb)[0]
    nn = mutual_nearest(pa[ia], pb[ib], radius).numpy()
    pairs = np.stack([ia[nn[:, 0]], ib[nn[:, 1]]], 1)
    return PairLabel(k, fa["label"], name_a, name_b, disp, candidates, ma, mb, pairs)
