"""The solver skills' geometry (the moves themselves run in every task's solver test)."""

import math

import numpy as np
import pytest
import sapien

from manilong_ms.tasks.skills import side_grasp_quat, turned_about


def test_turned_about_keeps_the_tcp_on_its_circle_and_turns_its_frame():
    centre, axis = np.array([0.1, 0.0, 0.18]), np.array([1.0, 0.0, 0.0])
    start = sapien.Pose(centre + [0.0, 0.0, 0.02], side_grasp_quat(axis, [0.0, 1.0, 0.0]))
    poses = [turned_about(start, centre, axis, math.pi / 2 * i / 3) for i in range(1, 4)]
    for pose in poses:
        assert np.linalg.norm(pose.p - centre) == pytest.approx(0.02, abs=1e-6)
    np.testing.assert_allclose(poses[-1].p, centre + [0.0, -0.02, 0.0], atol=1e-6)
    end = poses[-1].to_transformation_matrix()[:3, :3]
    np.testing.assert_allclose(end[:, 2], axis, atol=1e-6)  # the approach axis is the turning axis: unchanged
    np.testing.assert_allclose(end[:, 1], [0.0, 0.0, 1.0], atol=1e-6)  # the closing axis turned by 90 degrees


def test_side_grasp_quat_approaches_and_closes_along_the_given_axes():
    approach, closing = np.array([0.0, 1.0, 0.0]), np.array([0.3, 0.0, 1.0])  # closing not orthogonal: projected
    frame = sapien.Pose(q=side_grasp_quat(approach, closing)).to_transformation_matrix()[:3, :3]
    np.testing.assert_allclose(frame[:, 2], approach, atol=1e-6)
    np.testing.assert_allclose(frame[:, 1], closing / np.linalg.norm(closing), atol=1e-6)
    assert np.linalg.det(frame) == pytest.approx(1.0)
