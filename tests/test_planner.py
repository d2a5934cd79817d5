import gymnasium as gym
import numpy as np
import pytest
import sapien

import manilong_ms.tasks  # noqa: F401
from manilong_ms.agents.planner import Box, MotionPlanner
from manilong_ms.tasks.sampling import top_down_quat
from manilong_ms.tasks.solver import SolverExecutor, SolverFailed


@pytest.fixture(scope="module")
def env():
    e = gym.make("ManiLong-StackBlocks-v1", obs_mode="none", control_mode="pd_joint_pos")
    e.reset(seed=0)
    yield e
    e.close()


@pytest.fixture()
def planner(env):
    env.reset(seed=0)
    return MotionPlanner.for_env(env)


def _qpos(env):
    return env.unwrapped.agent.robot.get_qpos()[0].numpy()


def test_reachable_pose_is_planned_and_reached(env, planner):
    target = sapien.Pose([0.05, 0.15, 0.15], top_down_quat(0.3))
    ex = SolverExecutor(env, planner)
    result = ex.move(target)
    assert result.success and result.path.shape[1] == 7
    tcp = env.unwrapped.agent.tcp.pose
    assert np.linalg.norm(tcp.p[0].numpy() - target.p) < 0.01
    assert abs(abs(float(np.dot(tcp.q[0].numpy(), target.q))) - 1) < 1e-3


def test_unreachable_pose_is_a_failed_result(planner, env):
    result = planner.plan(_qpos(env), sapien.Pose([1.5, 0.0, 0.2], top_down_quat(0.0)))
    assert not result.success and "IK" in result.reason
    with pytest.raises(ValueError, match="4x4"):
        planner.plan(_qpos(env), np.eye(3))


def test_pose_inside_the_table_fails_with_collision_checking(planner, env):
    inside = sapien.Pose([0.0, 0.1, -0.05], top_down_quat(0.0))
    assert not planner.plan(_qpos(env), inside, collision=True).success


def test_collision_flag_switches_obstacles(planner, env):
    goal = sapien.Pose([0.0, 0.2, 0.1], top_down_quat(0.0))
    planner.set_obstacles([Box("wall", (0.1, 0.1, 0.1), sapien.Pose([0.0, 0.2, 0.1]))])
    blocked = planner.plan(_qpos(env), goal, collision=True)
    free = planner.plan(_qpos(env), goal, collision=False)
    assert not blocked.success
    assert free.success
    planner.set_obstacles([])
    assert planner.plan(_qpos(env), goal, collision=True).success


def test_executor_raises_solver_failed_with_label(env, planner):
    ex = SolverExecutor(env, planner)
    with pytest.raises(SolverFailed, match="far_away"):
        ex.move(sapien.Pose([2.0, 0.0, 0.2], top_down_quat(0.0)), label="far_away")


def test_a_straight_line_never_leaves_the_joint_limits(planner, env):
    """The line's IK steps follow the arm's joints wherever they go: a line that needs a joint past its limit
    must fail (here joint 1's upper limit is moved to 0.05 rad above where it is, and the line turns the arm
    0.1 m to its left, which turns joint 1 further)."""
    qpos = _qpos(env)
    tcp = env.unwrapped.agent.tcp.pose
    left = sapien.Pose(tcp.p[0].numpy() + [0.0, 0.1, 0.0], tcp.q[0].numpy())
    goal = planner.planner.transform_goal_to_wrt_base(np.hstack([left.p, left.q]))
    assert planner._plan_linear(qpos, goal).success
    limits = planner.planner.joint_limits
    saved = limits.copy()
    try:
        limits[0, 1] = qpos[0] + 0.05
        result = planner._plan_linear(qpos, goal)
    finally:
        limits[:] = saved
    assert not result.success and "joint limit" in result.reason


def test_a_path_that_winds_a_full_turn_joint_is_replanned_a_turn_back(planner, env):
    """mplib's RRT takes its goal's IK branch at random; a wrist wound past pi leaves no range for the straight
    turns after it (TurnTap), so the same pose a turn back is planned instead."""
    qpos = _qpos(env)
    wound = qpos[:7].copy()
    wound[6] = 2 * np.pi - 0.5  # the last joint: the same hand as at -0.5 rad
    path = np.linspace(qpos[:7], wound, 20)
    out = planner._unwound(path, qpos)
    assert out[-1][6] == pytest.approx(-0.5, abs=1e-3) and np.allclose(out[-1][:6], wound[:6], atol=1e-3)
    full = qpos.copy()
    full[:7] = out[-1]
    same = qpos.copy()
    same[:7] = wound
    a, b = planner._ee_pose(full), planner._ee_pose(same)  # x, y, z, qw, qx, qy, qz
    assert np.allclose(a[:3], b[:3], atol=1e-6) and abs(float(np.dot(a[3:], b[3:]))) == pytest.approx(1.0, abs=1e-6)
    assert planner._unwound(out, qpos) is out, "an unwound path is kept as it is"
