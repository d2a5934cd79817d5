"""Solver skills: the moves scripted solvers are made of, on top of ``solver.SolverExecutor``.

Each is one of RLBench's waypoint patterns (approach and grasp, lift, carry and place, pull along a joint, turn
about an axis, insert along an axis, release and retreat), so that a task's solver reads as its waypoints. Poses
are world-frame TCP poses of env 0; a list of poses is a set of equivalent goals (e.g. a symmetric grasp and its
180-degree flip), of which the executor takes the first it can plan, nearest orientation first. Moves onto or
with an object (grasp, lift, lower, pull, turn, insert, retreat) are straight TCP lines without collision checking
(RLBench's ``linear`` and ``ignore_collisions``); transit moves are planned around the obstacles.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import sapien
from mani_skill.utils.structs.actor import Actor

from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.tasks.base import np_pose
from manilong_ms.tasks.sampling import top_down_grasps, top_down_quat, yaw_of
from manilong_ms.tasks.solver import SolverExecutor, SolverFailed

Poses = sapien.Pose | list[sapien.Pose]


class Move(NamedTuple):
    """One solver move: a TCP pose, planned with or without the obstacles (``ignore``: those left out, e.g. what
    the gripper holds), as a straight TCP line or not."""

    label: str
    pose: sapien.Pose
    collision: bool = True
    linear: bool = False
    ignore: tuple[str, ...] = ()
    self_motion: bool = False
    """a straight line that fails from the arm's configuration may start from another (``MotionPlanner.plan``)"""
    then: sapien.Pose | None = None
    """where the TCP goes straight on to after this move (``MotionPlanner.plan``)"""
    carried: tuple[str, ...] = ()
    """what the gripper holds, moved with it (and, where the move is collision-checked, checked against the rest:
    ``MotionPlanner.plan``)"""


def _poses(poses: Poses) -> list[sapien.Pose]:
    return poses if isinstance(poses, list) else [poses]


def _translated(poses: Poses, offset) -> list[sapien.Pose]:
    return [sapien.Pose(np.add(p.p, offset), p.q) for p in _poses(poses)]


def tcp_position(ex: SolverExecutor) -> np.ndarray:
    return ex.base.agent.tcp.pose.p[0].cpu().numpy()


# ------------------------------------------------------------------------------------------------ grasping
def approach_and_grasp(ex: SolverExecutor, grasp: Poses, approach: Poses, name: str) -> None:
    """To the pre-grasp pose ``approach`` (planned around the obstacles, ``name`` excluded), straight onto
    ``grasp``, close."""
    ex.move(_poses(approach), label=f"above_{name}")
    ex.move(_poses(grasp), linear=True, collision=False, label=f"grasp_{name}")
    ex.close_gripper(label=f"close_{name}")


def top_down_grasp(ex: SolverExecutor, xyz, yaw: float, above_z: float, name: str) -> None:
    """A top-down grasp at ``xyz`` (fingers closing along (sin yaw, -cos yaw, 0)), approached from ``above_z``."""
    approach_and_grasp(ex, top_down_grasps(xyz, yaw), top_down_grasps([*xyz[:2], above_z], yaw), name)


def side_grasp_quat(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """TCP quaternion (wxyz) moving along ``approach`` with the fingers closing along ``closing`` (made
    orthogonal to it): a horizontal grasp of a handle, bottle or banknote stack from its side."""
    z = np.asarray(approach, dtype=np.float64) / np.linalg.norm(approach)
    y = np.asarray(closing, dtype=np.float64) - np.dot(closing, z) * z
    y /= np.linalg.norm(y)
    mat = np.eye(4)
    mat[:3, :3] = np.stack([np.cross(y, z), y, z], 1)
    return sapien.Pose(mat).q


def lift(ex: SolverExecutor, poses: Poses, name: str) -> None:
    """Straight up (or out) to ``poses`` holding what was grasped."""
    ex.move(_poses(poses), linear=True, collision=False, label=f"lift_{name}")


# ------------------------------------------------------------------------------------------- carrying
def aim_held(ex: SolverExecutor, held: Actor, target) -> np.ndarray:
    """The TCP position that puts the held object's origin at ``target``: corrects for where the object sits
    between the fingers, which the grasp never gets exactly (place the object, not the TCP)."""
    in_hand = held.pose.p[0].cpu().numpy() - tcp_position(ex)
    return np.asarray(target, dtype=np.float64) - in_hand


def aim_held_turned(ex: SolverExecutor, held: Actor, target, turns: list[float]) -> list[sapien.Pose]:
    """Top-down TCP poses that bring the origin of ``held``, held as it is now, to ``target`` after the wrist
    turns about the vertical by each of ``turns`` (rad): ``aim_held`` for a held object that must also be turned
    to fit (a ring onto a square peg, a shape into its hole)."""
    tcp = np_pose(ex.base.agent.tcp)
    in_hand = tcp.inv() * np_pose(held)
    goals = []
    for turn in turns:
        goal = sapien.Pose(tcp.p, top_down_quat(yaw_of(tcp.q) + turn))
        goal.set_p(goal.p + np.subtract(target, (goal * in_hand).p))
        goals.append(goal)
    return goals


def carry(ex: SolverExecutor, held: Actor, poses: Poses, name: str) -> None:
    """A transit move holding ``held`` (planned around the obstacles, the held object not one of them)."""
    ex.move(_poses(poses), ignore=(held.name,), label=f"above_{name}")


def place_held(
    ex: SolverExecutor, held: Actor, target, yaw: float, transit_z: float, name: str, xy_only: bool = False
) -> np.ndarray:
    """Carry ``held`` top-down over ``target`` at ``transit_z``, lower it straight until its origin is at
    ``target`` (``xy_only``: only over it, the TCP lowered to ``target``'s height), and open. Returns the TCP
    position it was released at."""
    tcp = aim_held(ex, held, target)
    if xy_only:
        tcp[2] = target[2]
    carry(ex, held, top_down_grasps([*tcp[:2], transit_z], yaw), name)
    ex.move(top_down_grasps(tcp, yaw), linear=True, collision=False, label=f"lower_{name}")
    ex.open_gripper(label=f"release_{name}")
    return tcp


def release_and_retreat(ex: SolverExecutor, offset, name: str, release: bool = True) -> None:
    """Open (unless already open: ``release=False``), then back the TCP straight off by ``offset`` (m, world)."""
    if release:
        ex.open_gripper(label=f"release_{name}")
    here = ex.base.agent.tcp.pose
    pose = sapien.Pose(tcp_position(ex), here.q[0].cpu().numpy())
    ex.move(_translated(pose, offset), linear=True, collision=False, label=f"retreat_{name}")


# ------------------------------------------------------------------------------------ articulations
def pull_along(ex: SolverExecutor, direction, distance: float, name: str) -> None:
    """Straight along ``direction`` by ``distance`` from where the TCP is, keeping its orientation (pull a drawer
    out, push a button or a lever)."""
    u = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    here = sapien.Pose(tcp_position(ex), ex.base.agent.tcp.pose.q[0].cpu().numpy())
    ex.move(_translated(here, distance * u), linear=True, collision=False, label=f"pull_{name}")


def turned_about(pose: sapien.Pose, point, axis, angle: float) -> sapien.Pose:
    """``pose`` rotated by ``angle`` about the world axis through ``point`` along ``axis``."""
    u = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    rotation = sapien.Pose(q=[math.cos(angle / 2), *(math.sin(angle / 2) * u)])
    pivot = sapien.Pose(np.asarray(point, dtype=np.float64))
    return pivot * rotation * pivot.inv() * pose


def turn_about(
    ex: SolverExecutor, point, axis, angle: float, name: str, step: float = math.radians(15), turn_hand: bool = True
) -> None:
    """Turn the TCP (and what it holds) by ``angle`` about the world axis through ``point``, as straight TCP moves
    of at most ``step`` each (a tap's handle, a knob, a lid screwed on, a door swung by its handle);
    ``turn_hand=False`` moves the TCP along that arc keeping its orientation (pushing something round it)."""
    start = sapien.Pose(tcp_position(ex), ex.base.agent.tcp.pose.q[0].cpu().numpy())
    n = max(1, math.ceil(abs(angle) / step))
    for i in range(1, n + 1):
        pose = turned_about(start, point, axis, angle * i / n)
        if not turn_hand:
            pose = sapien.Pose(pose.p, start.q)
        ex.move(pose, linear=True, collision=False, label=f"turn_{name}_{i}")


def hand_axis(ex: SolverExecutor) -> np.ndarray:
    """The TCP's approach axis (its z axis) in the world frame: where the fingers point."""
    return sapien.Pose(q=ex.base.agent.tcp.pose.q[0].cpu().numpy()).to_transformation_matrix()[:3, 2]


def swing_by_the_handle(
    ex: SolverExecutor,
    grasp: Poses,
    approach: Poses,
    hinge,
    axis,
    pull: float,
    name: str,
    release_back: float = 0.035,
    door: tuple[str, ...] = (),
    handle: tuple[str, ...] = (),
    step: float = math.radians(15),
) -> None:
    """Open a hinged door by its handle as RLBench's waypoints do: to the pre-grasp ``approach``, onto the handle
    ``grasp`` and close; swing the door by ``pull`` (rad) about the hinge, the world axis ``axis`` through
    ``hinge`` (positive angles open it), holding the handle, as straight TCP lines of at most ``step`` along its
    arc, the hand turning with the door; open and back off ``release_back`` along the hand (the fingertips clear
    the bar).

    ``grasp`` and ``approach`` are equivalent poses in the same order (e.g. the two flips of a grasp, or grips at
    other angles round a round bar): it takes the first whose moves are all straight TCP lines (or screw motions)
    clear of the obstacles but ``handle`` (the box round the bar, between the open fingers) and, once the bar is
    held, ``door`` (the door's boxes, which move with the hand), so that the arm swings the door in a known
    configuration and its elbow and wrist meet nothing on the way; else the first that can be planned."""
    n = max(1, math.ceil(abs(pull) / step))
    candidates = []
    for held, pre in zip(_poses(grasp), _poses(approach), strict=True):
        arc = [turned_about(held, hinge, axis, pull * i / n) for i in range(1, n + 1)]
        back = -release_back * arc[-1].to_transformation_matrix()[:3, 2]
        moves = [
            Move(f"above_{name}", pre),
            Move(f"grasp_{name}", held, linear=True, ignore=handle),  # (the planner's fingers are closed)
            *(Move(f"turn_{name}_open_{i + 1}", pose, linear=True, ignore=door) for i, pose in enumerate(arc)),
            Move(f"retreat_{name}", sapien.Pose(arc[-1].p + back, arc[-1].q), linear=True, ignore=door),
        ]
        candidates.append(moves)
    k, straight_lines = choose_feasible(ex, candidates)
    for move in candidates[k]:
        if move.label == f"retreat_{name}":
            ex.open_gripper(label=f"release_{name}")
        # onto the bar and along the arc the hand touches the door: RLBench's ignore_collisions (the lines were
        # checked clear of all else above); a demonstration records them so, and its imitators then carry these
        # moves by the live gripper rather than plan them around the door
        collision = move.collision and not move.ignore
        ex.move(move.pose, collision=collision, linear=move.linear or straight_lines, label=move.label)
        if move.label == f"grasp_{name}":
            ex.close_gripper(label=f"close_{name}")


def open_bottom_hinged_door(
    ex: SolverExecutor,
    grasp: Poses,
    approach: Poses,
    hinge,
    axis,
    pull: float,
    push: sapien.Pose,
    open_angle: float,
    name: str,
    door_angle=None,
    back_off: float = 0.08,
    release_back: float = 0.035,
    door: tuple[str, ...] = (),
    handle: tuple[str, ...] = (),
) -> None:
    """Open a door hinged along its bottom edge (an oven's, a dishwasher's) as RLBench's waypoints do: to the
    pre-grasp ``approach``, onto the handle ``grasp`` and close; swing the door down by ``pull`` (rad) about the
    hinge, the world axis ``axis`` through ``hinge`` (positive angles open it), holding the handle, along its arc;
    open and back off ``release_back`` along the hand (the fingertips clear the bar). The hand cannot hold the
    handle much further (it would end under the door), so then, fingers closed, it backs out from under the door,
    rises past its top edge and presses the door's inside down the rest of the way: ``push`` is the TCP pressing
    the inside with the door closed; its position is turned with the door to where it was left (``door_angle()``,
    or ``pull``), approached from ``back_off`` back along the hand, and moved on along the arc to ``open_angle``,
    the hand keeping ``push``'s orientation; then the fingers open and the hand rises ``back_off``. The swing is
    ``swing_by_the_handle``'s (``grasp``, ``approach``, ``door`` and ``handle`` as there)."""
    swing_by_the_handle(ex, grasp, approach, hinge, axis, pull, name, release_back, door, handle)
    ex.close_gripper(label=f"close_for_{name}_push")
    left_at = pull if door_angle is None else door_angle()
    start = sapien.Pose(turned_about(push, hinge, axis, left_at).p, push.q)
    into = start.to_transformation_matrix()[:3, 2]
    # out from under the door (the hand is in front of its outside) and up past its top edge, turning to push
    clear = tcp_position(ex) - back_off * hand_axis(ex) + [0.0, 0.0, 2 * back_off]
    go(ex, [sapien.Pose(clear, push.q)], label=f"clear_of_{name}")
    go(ex, [sapien.Pose(start.p - back_off * into, start.q)], label=f"above_{name}")
    ex.move(start, linear=True, collision=False, label=f"onto_{name}")
    turn_about(ex, hinge, axis, open_angle - left_at, f"{name}_down", turn_hand=False)
    release_and_retreat(ex, [0.0, 0.0, back_off], f"{name}_pushed")


def insert_along(ex: SolverExecutor, axis, depth: float, name: str) -> None:
    """Straight along ``axis`` by ``depth`` from where the TCP is (into a socket, onto a peg, into a slot)."""
    u = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    here = sapien.Pose(tcp_position(ex), ex.base.agent.tcp.pose.q[0].cpu().numpy())
    ex.move(_translated(here, depth * u), linear=True, collision=False, label=f"insert_{name}")


# ------------------------------------------------------------------------------------------- planning
def feasible(planner: MotionPlanner, qpos: np.ndarray, moves: list[Move], straight: bool) -> bool:
    """Whether every move can be planned, each from where the previous one ends, with what the gripper holds where
    the previous one left it: all as straight TCP lines (or screw motions where a line meets a singularity:
    ``straight``), or as the solver plans them."""
    q = np.asarray(qpos, dtype=np.float64)
    boxes = planner.obstacles() if any(move.carried for move in moves) else None
    try:
        for move in moves:
            result = planner.plan(
                q,
                move.pose,
                collision=move.collision,
                linear=move.linear or straight,
                ignore=move.ignore,
                self_motion=move.self_motion,
                then=move.then,
                carried=move.carried,
            )
            if not result.success:
                return False
            end = np.concatenate([result.path[-1], q[result.path.shape[1] :]])
            if move.carried:
                planner.carry_along(move.carried, q, end)
            q = end
        return True
    finally:
        if boxes is not None:  # what carry_along moved goes back
            planner.set_obstacles(boxes)


def choose_feasible(ex: SolverExecutor, candidates: list[list[Move]]) -> tuple[int, bool]:
    """The index of the first of ``candidates`` (alternative move sequences from where the arm is now, e.g. one
    per grasp flip) whose moves can all be straight TCP lines or screw motions, and True; else of the first that
    can be planned as its moves say (free paths where they are not linear), or 0, and False. A solver that then
    follows the straight ones keeps the arm in a known configuration, where free paths end in arbitrary ones."""
    ex.planner.set_obstacles(ex.base.planning_obstacles())  # as they are now, not at the last move's start
    q0 = ex.qpos()
    for k, moves in enumerate(candidates):
        if feasible(ex.planner, q0, moves, straight=True):
            return k, True
    return next((k for k, m in enumerate(candidates) if feasible(ex.planner, q0, m, straight=False)), 0), False


def make(ex: SolverExecutor, move: Move, straight: bool) -> None:
    """One of the moves ``choose_feasible`` chose: as a straight TCP line or screw motion where it chose straight
    ones (the arm's configuration is then the one checked), falling back on the move as it says, or as it says."""
    kwargs = dict(
        collision=move.collision,
        ignore=move.ignore,
        label=move.label,
        carried=move.carried,
        self_motion=move.self_motion,
        then=move.then,
    )
    if straight and not move.linear:
        try:
            ex.move(move.pose, linear=True, **kwargs)
            return
        except SolverFailed:
            pass
    ex.move(move.pose, linear=move.linear, **kwargs)


def go(ex: SolverExecutor, goals: list[Poses], label: str, ignore: tuple[str, ...] = ()) -> None:
    """A collision-checked move to the first of ``goals`` (each a set of equivalent poses) reached by a straight
    TCP line or screw motion (the arm keeps a known configuration), or, where none is, by a free path to the
    first."""
    for poses in goals:
        try:
            ex.move(_poses(poses), linear=True, ignore=ignore, label=label)
            return
        except SolverFailed:
            pass
    ex.move(_poses(goals[0]), ignore=ignore, label=label)


def straight(ex: SolverExecutor, poses: Poses, label: str, ignore: tuple[str, ...] = ()) -> None:
    """A straight TCP line clear of the obstacles (``ignore`` left out), or, where there is none, a straight line
    ignoring collisions (RLBench's ``ignore_collisions``)."""
    try:
        ex.move(_poses(poses), linear=True, ignore=ignore, label=label)
    except SolverFailed:
        ex.move(_poses(poses), linear=True, collision=False, label=label)
