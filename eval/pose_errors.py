"""Pose errors of a policy's action against the oracle's: plain, and with the task's symmetric and interchangeable
objects taken into account."""

from __future__ import annotations

import numpy as np

from manilong_ms.geometry import HALF_TURN, pose_array_matrix, turn_angle, yaw_about

TOLERANCE = (2.0, 10.0)
"""cm, degrees: a pose this close to the oracle's counts as usable in the summary"""


def turned_about(pose: np.ndarray, center: np.ndarray, yaw: float) -> np.ndarray:
    """``pose`` turned by ``yaw`` about the vertical through ``center``."""
    return yaw_about(yaw, center, center) @ pose


def symmetric_pose_error(
    pose: np.ndarray, reference: np.ndarray, symmetric: bool, center: np.ndarray, order: int
) -> tuple[float, float]:
    """``pose_error`` with the region's object symmetric about the vertical through ``center`` (``order`` 0: any
    turn, else every 2 pi / order): the least error over ``pose`` turned by those turns, as a pose relative to a
    turned copy of the object is as good (in cm + deg / 5, so 2 cm weigh as much as 10 degrees)."""
    if order == 0:
        best = turn_angle(reference[:3, :3] @ pose[:3, :3].T, "z")
        turns = [best, best + np.pi]
    else:
        turns = [2 * np.pi * i / order for i in range(order)]
    errors = [pose_error(turned_about(pose, center, t), reference, symmetric) for t in turns]
    return min(errors, key=lambda e: e[0] + e[1] / 5)


UNMOVED_WITHIN = 0.01
"""m: an object this near to where it was at the episode's first decision has not been used yet"""


def exchanged_references(
    reference: np.ndarray, obj: str, poses: dict[str, np.ndarray], start: dict[str, np.ndarray], task
) -> list[tuple[np.ndarray, str]]:
    """The oracle's pose ``reference`` relative to ``obj``, and the same pose relative to each object the task
    declares interchangeable with it (``interchangeable``), as (pose, object) pairs; only while ``obj`` and the
    other have not moved since ``start`` (their positions at the first decision): a cube already stacked, or the
    one in the hand, is not another choice."""
    out = [(reference, obj)]
    if np.linalg.norm(poses[obj][:3] - start[obj][:3]) > UNMOVED_WITHIN:
        return out
    own = pose_array_matrix(poses[obj])
    for other in task.interchangeable_with(obj, poses):
        if np.linalg.norm(poses[other][:3] - start[other][:3]) <= UNMOVED_WITHIN:
            moved = pose_array_matrix(poses[other]) @ np.linalg.inv(own)
            out.append((moved @ reference, other))
    return out


def pose_error(pose: np.ndarray, reference: np.ndarray, symmetric: bool) -> tuple[float, float]:
    """(cm, degrees) between two (4, 4) TCP poses; ``symmetric``: ``pose``'s half turn about its approach axis
    is the same pose (an open gripper)."""
    cm = 100.0 * float(np.linalg.norm(pose[:3, 3] - reference[:3, 3]))
    candidates = [pose, pose @ HALF_TURN] if symmetric else [pose]
    cos = [(np.trace(c[:3, :3].T @ reference[:3, :3]) - 1) / 2 for c in candidates]
    return cm, float(np.degrees(np.arccos(np.clip(max(cos), -1.0, 1.0))))
