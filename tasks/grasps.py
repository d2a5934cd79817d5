"""The level side grasps the tasks share: TCP poses at a point moving along a horizontal approach, the fingers
closing vertically (``level_grasps``: a handle bar, a tray's edge, a flat stack) or horizontally across the
approach (``level_grasps_across``: a vertical bar, an upright cup or bottle), each with its half-turn flip about
the approach."""

from __future__ import annotations

import numpy as np
import sapien

from manilong_ms.tasks.skills import side_grasp_quat


def level_grasps(xyz, approach: np.ndarray) -> list[sapien.Pose]:
    """The level TCP poses at ``xyz`` moving along ``approach`` with the fingers closing vertically (one above and
    one below: a handle bar or the tray's edge), and the same turned half a turn about the approach."""
    return [sapien.Pose(list(xyz), side_grasp_quat(approach, [0.0, 0.0, up])) for up in (1.0, -1.0)]


def level_grasps_across(xyz, approach: np.ndarray) -> list[sapien.Pose]:
    """The level TCP poses at ``xyz`` moving along the horizontal ``approach`` with the fingers closing
    horizontally across it (round a vertical bar, an upright cup or bottle), and the same turned half a turn about
    the approach."""
    across = np.cross([0.0, 0.0, 1.0], approach)
    return [sapien.Pose(list(xyz), side_grasp_quat(approach, s * across)) for s in (1.0, -1.0)]
