import gymnasium as gym
import numpy as np
import pytest
import sapien
from mplib.pymp.collision_detection import fcl

import manilong_ms.tasks  # noqa: F401
from manilong_ms.agents.planner import CARRIED_CLEARANCE, GOAL_MARGIN, IK_RESTARTS, Box, MotionPlanner
from manilong_ms.eval.rollout import action_motion
from manilong_ms.policy.base import Action
from manilong_ms.tasks.execution import Motion, plan_to_goals
from manilong_ms.tasks.sampling import top_down_quat
from manilong_ms.tasks.skills import Move, feasible
from manilong_ms.tasks.solver import SolverExecutor, SolverFailed, run_solver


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
    assert not result.success and "no solution within the joint limits" in result.reason, "out of reach, not blocked"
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
    assert "in the way: " in blocked.reason and "-wall" in blocked.reason, "the failure names what blocks the pose"
    assert free.success
    planner.set_obstacles([])
    assert planner.plan(_qpos(env), goal, collision=True).success


def test_ignoring_an_object_leaves_out_every_box_of_it_and_nothing_else(planner, env):
    goal = sapien.Pose([0.0, 0.2, 0.1], top_down_quat(0.0))
    planner.set_obstacles(
        [
            Box("tray_0", (0.1, 0.1, 0.02), sapien.Pose([0.0, 0.2, 0.1]), part_of="tray"),
            Box("tray_1", (0.1, 0.02, 0.1), goal, part_of="tray"),
        ]
    )
    assert planner.plan(_qpos(env), goal, ignore=("tray",)).success, "a held tray's boxes are its parts"
    assert not planner.plan(_qpos(env), goal, ignore=("tray_0",)).success, "one part left out, the other in the way"
    planner.set_obstacles([Box("door_0_plate", (0.1, 0.1, 0.1), goal)])
    assert not planner.plan(_qpos(env), goal, ignore=("door",)).success, "a held door link is still in the way"


def test_fallback_goals_are_tried_only_where_no_goal_can_be_reached(planner, env):
    blocked = sapien.Pose([0.0, 0.2, 0.1], top_down_quat(0.0))
    other = sapien.Pose([0.0, -0.2, 0.1], top_down_quat(0.0))
    planner.set_obstacles([Box("wall", (0.1, 0.1, 0.1), sapien.Pose([0.0, 0.2, 0.1]))])
    q = _qpos(env)

    def reached(result) -> np.ndarray:
        full = q.copy()
        full[: result.path.shape[1]] = result.path[-1]
        return planner._ee_pose(full)[:3]

    base = planner.planner.transform_goal_to_wrt_base
    result = plan_to_goals(planner, q, Motion((blocked,), fallbacks=(other,)), blocked.q)
    assert result.success
    np.testing.assert_allclose(reached(result), base(np.hstack([other.p, other.q]))[:3], atol=3e-3)
    planner.set_obstacles([])
    result = plan_to_goals(planner, q, Motion((blocked,), fallbacks=(other,)), blocked.q)
    np.testing.assert_allclose(reached(result), base(np.hstack([blocked.p, blocked.q]))[:3], atol=3e-3)
    failed = plan_to_goals(planner, q, Motion((sapien.Pose([1.5, 0.0, 0.2], top_down_quat(0.0)),)), blocked.q)
    assert not failed.success


def test_a_pose_whose_clear_ik_solutions_are_few_is_reached(planner, env):
    """Three boxes over the table leave the arm's redundancy few collision-free ways to the pose: none among the
    first ``IK_RESTARTS`` seeded restarts, some among ``REACH_RESTARTS``; the pose is reachable and planned."""
    goal = sapien.Pose([-0.071, 0.096, 0.142], [0.0, 0.98779, -0.155788, 0.0])
    planner.set_obstacles(
        [
            Box("b0", (0.097, 0.033, 0.1), sapien.Pose([-0.072, 0.169, 0.485])),
            Box("b1", (0.107, 0.107, 0.055), sapien.Pose([-0.089, 0.023, 0.464])),
            Box("b2", (0.104, 0.063, 0.08), sapien.Pose([-0.053, -0.288, 0.547])),
        ]
    )
    q = _qpos(env).astype(np.float64)
    goal_base = planner.planner.transform_goal_to_wrt_base(np.hstack([goal.p, goal.q]))
    assert next(planner._ik_solutions(goal_base, q, IK_RESTARTS), None) is None
    assert planner.reachable(goal, q)
    assert planner.plan(q, goal).success


def test_a_straight_line_blocked_in_one_arm_configuration_is_made_from_another(planner, env):
    """From this configuration the arm meets the table 73 % along the line; with ``self_motion`` the elbow first
    moves round with the TCP held, then the line is made. The TCP never leaves the segment."""
    q = _qpos(env).astype(np.float64)
    q[:7] = [-0.756, -1.891, -0.787, 2.485, 1.128, 1.05, -2.599]
    goal_base = np.array([-0.6087, 0.2267, 0.2064, 0.9517, -0.2341, -0.0882, 0.1781])
    goal_base[3:] /= np.linalg.norm(goal_base[3:])
    robot = env.unwrapped.agent.robot.pose
    target = sapien.Pose(robot.p[0].numpy(), robot.q[0].numpy()) * sapien.Pose(goal_base[:3], goal_base[3:])
    plain = planner.plan(q, target, linear=True)
    assert not plain.success and "collision" in plain.reason
    result = planner.plan(q, target, linear=True, self_motion=True)
    assert result.success and result.method == "self_motion+linear"
    start, full = planner._ee_pose(q)[:3], q.copy()
    axis = (goal_base[:3] - start) / np.linalg.norm(goal_base[:3] - start)
    for row in result.path:
        full[:7] = row
        offset = planner._ee_pose(full)[:3] - start
        assert np.linalg.norm(offset - np.dot(offset, axis) * axis) < 0.005, "the TCP stays on the line"
    np.testing.assert_allclose(planner._ee_pose(full)[:3], goal_base[:3], atol=3e-3)
    assert np.abs(result.path[len(result.path) // 2] - q[:7]).max() > 0.3, "the arm moved round"


def test_a_self_motion_holding_a_handle_is_not_blocked_by_the_handle(planner, env):
    """The fingers round a handle collide with it where the walk round starts and all along it (the hand stays
    put): those contacts do not stop the walk, any other does."""
    q = _qpos(env).astype(np.float64)
    q[:7] = [-0.756, -1.891, -0.787, 2.485, 1.128, 1.05, -2.599]
    goal_base = np.array([-0.6087, 0.2267, 0.2064, 0.9517, -0.2341, -0.0882, 0.1781])
    goal_base[3:] /= np.linalg.norm(goal_base[3:])
    planner._qpos = q
    tcp = planner._tcp_world(q)
    handle = Box("handle", (0.005, 0.05, 0.005), sapien.Pose(tcp))
    planner.set_obstacles(env.unwrapped.planning_obstacles() + [handle])
    assert any("handle" in pair for pair in planner._collisions(q)), "the fingers are round the handle"
    names = list(planner._boxes)
    planner._set_enabled(names, False)  # the line itself is not collision-checked, as a demo's uncollision-checked
    try:
        result = planner._line_after_self_motion(q, goal_base, names)
    finally:
        planner._set_enabled(names, True)
    assert result.success and result.method == "self_motion+linear", result.reason


def _tcp_world(env, planner, q: np.ndarray) -> sapien.Pose:
    robot = env.unwrapped.agent.robot.pose
    tcp = planner._ee_pose(q)
    return sapien.Pose(robot.p[0].numpy(), robot.q[0].numpy()) * sapien.Pose(tcp[:3], tcp[3:])


def test_a_held_object_is_carried_with_the_hand_and_kept_clear_of_the_scene(planner, env):
    """A cup held 10 cm down from the TCP and a wall whose top is below the hand but above the cup's base: the arm
    alone passes over the wall on a straight line, the carried cup does not, and a free move lifts it over."""
    q = _qpos(env).astype(np.float64)
    start = _tcp_world(env, planner, q)
    cup_half = np.array([0.03, 0.03, 0.05])
    cup = Box("cup", tuple(cup_half), sapien.Pose(start.p - [0.0, 0.0, 0.05]))
    wall = Box("wall", (0.15, 0.01, 0.11), sapien.Pose([start.p[0], start.p[1] + 0.125, 0.11]))
    planner.set_obstacles([cup, wall])
    goal = sapien.Pose(start.p + [0.0, 0.25, 0.0], start.q)
    assert planner.plan(q, goal, linear=True, ignore=("cup",)).success, "the arm alone clears the wall"
    blocked = planner.plan(q, goal, linear=True, carried=("cup",))
    assert not blocked.success and "collision" in blocked.reason and "cup-wall" in blocked.reason
    free = planner.plan(q, goal, carried=("cup",))
    assert free.success
    in_tcp = start.inv() * cup.pose
    shape = fcl.CollisionObject(fcl.Box(2 * cup_half - 2 * CARRIED_CLEARANCE), np.zeros(3), np.array([1.0, 0, 0, 0]))
    obstacle = fcl.CollisionObject(fcl.Box(2 * np.array(wall.half_size)), wall.pose.p, wall.pose.q)
    full = q.copy()
    for row in free.path:
        full[:7] = row
        held = _tcp_world(env, planner, full) * in_tcp
        shape.set_transformation(np.hstack([held.p, held.q]))
        assert not fcl.collide(shape, obstacle, fcl.CollisionRequest()).is_collision(), "the cup went through the wall"
    unreachable = planner.plan(q, sapien.Pose([start.p[0], start.p[1] + 0.125, 0.3], start.q), carried=("cup",))
    assert not unreachable.success and "cup-wall" in unreachable.reason, "the cup in the wall at the goal"


def test_what_a_carried_object_touches_at_the_start_does_not_block_it(planner, env):
    """A cup whose carried box starts 3 cm into a block (deeper than the line's first centimetre) is lifted off it:
    that contact is not a collision."""
    q = _qpos(env).astype(np.float64)
    start = _tcp_world(env, planner, q)
    cup_half = np.array([0.03, 0.03, 0.05])
    cup = Box("cup", tuple(cup_half), sapien.Pose(start.p - [0.0, 0.0, 0.05]))
    block = Box("block", (0.1, 0.1, 0.02), sapien.Pose(start.p - [0.0, 0.0, 0.085]))
    shrunk = fcl.CollisionObject(fcl.Box(2 * cup_half - 2 * CARRIED_CLEARANCE), cup.pose.p, cup.pose.q)
    under = fcl.CollisionObject(fcl.Box(2 * np.array(block.half_size)), block.pose.p, block.pose.q)
    assert fcl.collide(shrunk, under, fcl.CollisionRequest()).is_collision(), "the carried cup starts in the block"
    planner.set_obstacles([cup, block])
    up = sapien.Pose(start.p + [0.0, 0.0, 0.05], start.q)
    assert planner.plan(q, up, linear=True, carried=("cup",)).success


def test_a_sequence_checked_before_it_is_made_plans_each_move_with_the_held_object_where_the_last_left_it(planner, env):
    """``skills.feasible``: a cup lifted 15 cm (not collision-checked) and then carried sideways meets a wall at the
    height it was lifted to, not at the height it stood at; the wall alone does not block the arm. The obstacles are
    as they were afterwards."""
    q = _qpos(env).astype(np.float64)
    start = _tcp_world(env, planner, q)
    cup = Box("cup", (0.03, 0.03, 0.05), sapien.Pose(start.p - [0.0, 0.0, 0.05]))
    up = sapien.Pose(start.p + [0.0, 0.0, 0.15], start.q)
    wall = Box("wall", (0.15, 0.01, 0.04), sapien.Pose(up.p + [0.0, 0.125, -0.1]))
    planner.set_obstacles([cup, wall])
    lift = Move("lift", up, collision=False, linear=True, carried=("cup",))
    across = Move("across", sapien.Pose(up.p + [0.0, 0.25, 0.0], up.q), linear=True, carried=("cup",))
    assert feasible(planner, q, [lift, across._replace(carried=(), ignore=("cup",))], straight=True)
    assert not feasible(planner, q, [lift, across], straight=True)
    assert planner.obstacles() == [cup, wall]


def test_a_rollout_carries_what_the_gripper_holds():
    action = Action(pose=np.eye(4), gripper_open=False, collision=True, demo_step=0)
    motion = action_motion(action, gripper_open=False, held=("cup",))
    assert motion.carried == ("cup",) and motion.ignore == () and motion.straight_first
    assert not action_motion(action, gripper_open=True, held=()).straight_first


def test_straight_first_makes_a_turning_move_a_straight_line_where_the_screw_curves(planner, env):
    """A 25 cm move low over the table with the hand turning 80 degrees on the way (a rope's end dragged into its
    zone): the screw motion's TCP path bows out of the line between the two poses, the straight line first does
    not, and both are collision-checked plans that reach the goal."""
    start = sapien.Pose([0.0, -0.12, 0.03], top_down_quat(0.2))
    ex = SolverExecutor(env, planner)
    assert ex.move(start, label="start").success
    goal = sapien.Pose([-0.05, 0.12, 0.03], top_down_quat(0.2 + np.radians(80)))
    line = goal.p - start.p

    def bow(result) -> float:  # the TCP's largest distance from the start-goal line, m
        points = np.array([_tcp_world(env, planner, np.hstack([q, _qpos(env)[7:]])).p for q in result.path])
        rel = points - start.p
        return float(np.linalg.norm(rel - np.outer(rel @ line / (line @ line), line), axis=1).max())

    screw = planner.plan(_qpos(env), goal)
    straight = planner.plan(_qpos(env), goal, straight_first=True)
    assert screw.success and straight.success and straight.method == "linear", (screw.method, straight.method)
    assert bow(straight) < 0.003 < bow(screw), (bow(straight), bow(screw))


def test_executor_raises_solver_failed_with_label(env, planner):
    ex = SolverExecutor(env, planner)
    with pytest.raises(SolverFailed, match="far_away"):
        ex.move(sapien.Pose([2.0, 0.0, 0.2], top_down_quat(0.0)), label="far_away")


def test_a_straight_line_never_leaves_the_joint_limits(planner, env):
    """The line's IK steps follow the arm's joints; where one would pass its limit, the arm's redundancy takes up
    what it cannot do, and a line that no joint configuration within the limits follows fails. The line turns the
    arm 0.1 m to its left: with joint 1's upper limit 0.05 rad above where it is, the other joints turn it; with
    every joint's upper limit there, nothing can."""
    qpos = _qpos(env)
    tcp = env.unwrapped.agent.tcp.pose
    left = sapien.Pose(tcp.p[0].numpy() + [0.0, 0.1, 0.0], tcp.q[0].numpy())
    goal = planner.planner.transform_goal_to_wrt_base(np.hstack([left.p, left.q]))
    free = planner._plan_linear(qpos, goal)
    assert free.success and free.path[:, 0].max() > qpos[0] + 0.05
    limits = planner.planner.joint_limits
    saved = limits.copy()
    try:
        limits[0, 1] = qpos[0] + 0.05
        around = planner._plan_linear(qpos, goal)
        limits[:7, 1] = qpos[:7] + 0.05
        blocked = planner._plan_linear(qpos, goal)
    finally:
        limits[:] = saved
    assert around.success and around.path[:, 0].max() <= qpos[0] + 0.05 + 1e-3
    end = qpos.astype(np.float64).copy()
    end[:7] = around.path[-1]
    np.testing.assert_allclose(planner._ee_pose(end)[:3], goal[:3], atol=2e-3)
    assert not blocked.success and "joint limit" in blocked.reason


def test_a_move_with_a_line_to_follow_ends_where_that_line_can_be_made(planner, env):
    """``then`` (a mug slid onto a spoke from the tip it was brought to): the move ends in an arm configuration from
    which the straight line to ``then`` stays within the joint limits, and where no configuration of the goal makes
    it, the move fails and says so, though the goal alone can be reached; ``Motion.then`` reaches the planner."""
    planner.set_obstacles([])  # the line that follows is not collision-checked
    qpos = _qpos(env)
    goal = sapien.Pose([0.05, 0.15, 0.15], top_down_quat(0.3))
    below = sapien.Pose(goal.p - [0.0, 0.0, 0.1], goal.q)
    result = planner.plan(qpos, goal, then=below)
    assert result.success
    end = qpos.astype(np.float64).copy()
    end[:7] = result.path[-1]
    then_base = planner.planner.transform_goal_to_wrt_base(np.hstack([below.p, below.q]))
    assert planner._plan_linear(end, then_base).success
    far = sapien.Pose(goal.p + [1.2, 0.0, 0.0], goal.q)
    assert planner.plan(qpos, goal).success
    blocked = planner.plan(qpos, goal, then=far)
    assert not blocked.success and "the line follows from" in blocked.reason
    motion = Motion((goal,), then=far)
    assert not plan_to_goals(planner, qpos, motion, goal.q).success


def test_a_path_that_winds_a_full_turn_joint_is_replanned_a_turn_back(planner, env):
    """mplib's RRT takes its goal's IK branch at random; a wrist wound past pi leaves no range for the straight
    turns after it (TurnTap), so the same pose with the wound joints a turn back is planned instead."""
    qpos = _qpos(env)
    wound = qpos[:7].copy()
    wound[4] = 2 * np.pi - 0.3  # joints 5 and 7 (full-turn joints): the same hand as at -0.3 and -0.5 rad
    wound[6] = 2 * np.pi - 0.5
    path = np.linspace(qpos[:7], wound, 20)
    out = planner._unwound(path, qpos)
    assert out[-1][4] == pytest.approx(-0.3, abs=1e-3) and out[-1][6] == pytest.approx(-0.5, abs=1e-3)
    assert np.allclose(out[-1][[0, 1, 2, 3, 5]], wound[[0, 1, 2, 3, 5]], atol=1e-3)
    full = qpos.copy()
    full[:7] = out[-1]
    same = qpos.copy()
    same[:7] = wound
    a, b = planner._ee_pose(full), planner._ee_pose(same)  # x, y, z, qw, qx, qy, qz
    assert np.allclose(a[:3], b[:3], atol=1e-6) and abs(float(np.dot(a[3:], b[3:]))) == pytest.approx(1.0, abs=1e-6)
    assert planner._unwound(out, qpos) is out, "an unwound path is kept as it is"


def test_a_planner_reused_for_another_episode_checks_moves_against_its_scene(env, planner):
    """A solver checks whole move sequences with the planner before it moves (``skills.feasible``), so the
    planner a solver is given must hold the new episode's obstacles, not those it was last used with."""
    planner.set_obstacles([Box("stale", (0.1, 0.1, 0.1), sapien.Pose([0.3, 0.0, 0.1]))])
    seen = []
    run_solver(env, 1, on_decision=lambda label, collision: seen.append(dict(planner._boxes)), planner=planner)
    assert seen and set(seen[0]) == {b.name for b in env.unwrapped.planning_obstacles()}


def test_a_free_path_ends_on_the_nearest_ik_branch_with_range_left(planner, env):
    """mplib's RRT takes its goal's IK branch at random (TurnTap's approach ended with the base a turn round and the
    wrist at its limit). A free path's goal is the nearest configuration with ``GOAL_MARGIN`` left on every joint:
    from a base wound to 0.2 rad of its limit, a configuration clear of the limits wins over staying wound (the
    nearest), and the choice is the same every time."""
    idx = planner.planner.move_group_joint_indices
    lo, hi = planner.planner.joint_limits[idx, 0], planner.planner.joint_limits[idx, 1]
    wound = _qpos(env).astype(np.float64)
    wound[0] = hi[0] - 0.2
    tcp = planner._ee_pose(wound)  # base frame: x, y, z, qw, qx, qy, qz
    goals = planner._free_path_goals(tcp, wound)
    assert goals and all(np.allclose(planner._ee_pose(np.r_[g, wound[7:]])[:3], tcp[:3], atol=1e-3) for g in goals)
    assert any(np.abs(g - wound[:7]).max() < 1e-2 for g in goals), "the wound branch itself is one of the solutions"
    assert np.minimum(goals[0] - lo, hi - goals[0]).min() >= GOAL_MARGIN and np.abs(goals[0] - wound[:7]).max() > 0.1
    assert all(np.array_equal(a, b) for a, b in zip(goals, planner._free_path_goals(tcp, wound), strict=True))
    start = _qpos(env).astype(np.float64)
    goal = planner.planner.transform_goal_to_wrt_base(np.hstack([[0.05, 0.15, 0.15], top_down_quat(0.3)]))
    goals = planner._free_path_goals(goal, start)
    clear = [g for g in goals if np.minimum(g - lo, hi - g).min() >= GOAL_MARGIN]
    assert clear and np.array_equal(goals[0], min(clear, key=lambda g: np.abs(g - start[:7]).sum()))


def test_a_free_move_is_a_joint_space_line_where_one_is_clear_and_the_same_every_time(planner, env):
    """A free move is first a straight joint-space path to the goal configuration, the same every time; an
    obstacle on it sends the move on to RRT-Connect, whose path is the same every time too (OMPL's sampler restarted
    at a fixed seed: unseeded, the fridge's move from the door to the bottle ended the solver's episodes
    differently)."""
    start = _qpos(env).astype(np.float64)
    goal = planner.planner.transform_goal_to_wrt_base(np.hstack([[0.05, 0.15, 0.15], top_down_quat(0.3)]))
    end = planner._free_path_goals(goal, start)[0]
    path = planner._joint_line(end, start)
    assert path is not None and np.allclose(path[-1], end, atol=1e-6)
    assert np.array_equal(path, planner._joint_line(end, start))
    middle = start.copy()
    middle[:7] = (start[:7] + end) / 2
    robot = env.unwrapped.agent.robot.pose
    base = sapien.Pose(robot.p[0].numpy(), robot.q[0].numpy())
    hand = base * sapien.Pose(planner._ee_pose(middle)[:3])  # where the TCP passes halfway along the line
    planner.set_obstacles([Box("in_the_way", (0.03, 0.03, 0.03), hand)])
    assert planner._joint_line(end, start) is None
    around = planner._free_path_to(end, start)
    assert around is not None and np.allclose((around[-1] - end + np.pi) % (2 * np.pi) - np.pi, 0, atol=1e-3)
    assert all(np.array_equal(around, planner._free_path_to(end, start)) for _ in range(2))


def test_a_solver_episode_does_not_depend_on_what_the_env_ran_before():
    """PhysX keeps contact state across a plain reset: seed 1 after seed 0 in the same env ended 0.8 mm off seed 1 in
    a new env (and SlideCabinetOpenAndPlaceCups' seed 21 failed after seeds 0-20); ``run_solver`` rebuilds the env."""
    task = "ManiLong-SlideCabinetOpenAndPlaceCups-v1"

    def final(env) -> np.ndarray:
        base = env.unwrapped
        return np.concatenate([base.cup.pose.raw_pose[0].numpy(), base.agent.robot.get_qpos()[0].numpy()])

    used = gym.make(task, obs_mode="none", control_mode="pd_joint_pos")
    run_solver(used, 0)
    run_solver(used, 1)
    new = gym.make(task, obs_mode="none", control_mode="pd_joint_pos")
    run_solver(new, 1)
    np.testing.assert_array_equal(final(used), final(new))
    used.close()
    new.close()
