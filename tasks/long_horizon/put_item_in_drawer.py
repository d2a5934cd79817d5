"""ManiLong-PutItemInDrawer-v1: open the chosen drawer, then put the cube from the chest top into it (RLBench
``put_item_in_drawer``). The chest layout, the drawer-opening moves and the top-down cube moves defined here are
shared with ManiLong-TakeItemOutOfDrawer-v1."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box, MotionPlanner
from manilong_ms.assets.drawer_chest import (
    DRAWER_HEIGHT,
    DRAWER_WALL,
    SHELL_CENTER_Z,
    SHELL_PLATE,
    SHELL_SIZE,
    drawer_center,
    drawer_interior,
)
from manilong_ms.assets.primitives import build_cube
from manilong_ms.tasks.base import ROBOT_BASE, np_pose
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps, yaw_quat
from manilong_ms.tasks.short_horizon.open_drawer import (
    Move,
    OpenDrawerEnv,
    drawer_moves,
)
from manilong_ms.tasks.solver import SolverFailed

CUBE_HALF = 0.02  # RLBench's item: a 4 cm cube of 0.064 kg
CUBE_MASS = 0.064
CUBE_COLOR = (0.85, 0.85, 1.0)
CHEST_TOP = SHELL_CENTER_Z + SHELL_SIZE / 2 + SHELL_PLATE / 2
"""Height of the chest's top surface above the table (0.469 m)."""

# Layout, in polar coordinates about the robot base's axis (see the docstring of DrawerItemEnv)
CHEST_DISTANCE = 0.60  # chest centre from the base axis, +- CHEST_DISTANCE_RANGE
CHEST_DISTANCE_RANGE = 0.02
CHEST_BEARING = -0.70  # bearing of the chest centre seen from the base (from +x, about +z) ...
CHEST_BEARING_RANGE = 0.10  # ... +- this
CHEST_TURN = -0.70  # the drawer fronts face the base turned by this angle about +z ...
CHEST_TURN_RANGE = math.pi / 8  # ... +- RLBench's base_rotation_bounds
TOP_ITEM_XY = (-0.12, 0.13)
"""Where the cube stands on the chest top (put) and is put down (take), chest frame: the corner nearest the robot
(RLBench's cube stands at (0.025, 0.025))."""

PUT_PULLS = (0.20, 0.17, 0.14)
"""Pull distances the solver tries, longest first (RLBench put_item_in_drawer's waypoint2 pulls 0.2 m)."""
RELEASE_RETREAT = 0.05  # back off the released handle along the pull (RLBench's waypoint3 goes 0.11 m)
GRASP_ABOVE_CENTER = 0.005  # TCP this far above the cube's centre when grasping it
CLEARANCE = 0.025  # the carried cube's underside clears the chest top by this much in transit
TRANSIT_Z = CHEST_TOP + CLEARANCE + CUBE_HALF + GRASP_ABOVE_CENTER
"""TCP height for carrying the cube over the chest (0.519 m)."""
HAND_DOWN_INWARD = 0.10  # see turn_hand_down
MAX_JOINT_STEP = 0.3  # rad between consecutive joint targets of a plan (they are 1 control step apart)
DROP = 0.01  # the cube is released this far above the surface it is put on
PLACE_IN_DRAWER_Y = 0.31
"""Chest-frame y of the cube when it is put into the opened drawer: the middle of the opened part, clear of the
handles of the drawers above (RLBench's waypoint8 is at 0.32)."""


def drawer_floor(index: int) -> float:
    """Height of the inner floor of drawer ``index`` above the table."""
    return float(drawer_center(index)[2]) - DRAWER_HEIGHT / 2 + DRAWER_WALL


def chest_to_world(chest: Pose, local: torch.Tensor) -> torch.Tensor:
    """Points (B, 3) in each env's chest frame -> world positions (B, 3)."""
    return (chest * Pose.create_from_pq(local)).p


def place_in_drawer_y(index: int, opening: float) -> float:
    """Chest-frame y where the cube is put into drawer ``index`` pulled out by ``opening``: ``PLACE_IN_DRAWER_Y``,
    or closer to the chest where the drawer is out less, keeping the cube 2 cm from the drawer's front wall."""
    front_inner = float(drawer_center(index, opening)[1] + drawer_interior()[0][1])
    return min(PLACE_IN_DRAWER_Y, front_inner - CUBE_HALF - 0.02)


def points_in_box(world_p: torch.Tensor, frame: Pose, half, center) -> torch.Tensor:
    """Whether each point (B, 3) lies in the box (half size, centre) given in the frame ``frame`` (B poses)."""
    local = (frame.inv() * Pose.create_from_pq(world_p)).p
    rel = local - torch.tensor(center, dtype=local.dtype, device=local.device)
    return (rel.abs() <= torch.tensor(half, dtype=local.dtype, device=local.device)).all(-1)


class DrawerItemEnv(OpenDrawerEnv):
    """
    OpenDrawer's chest (``build_drawer_chest``, its drawers, openings, planning boxes and task state) plus
    RLBench's ``item``, a 4 cm, 0.064 kg cube: the shared base of PutItemInDrawer and TakeItemOutOfDrawer (not a
    task itself).

    **Layout.** RLBench stands the chest 0.175 m to the right of the workspace centre, drawers facing +y (across
    the robot, towards its centre line), yaw +-pi/8, with the cube near the middle of the 0.469 m high top. With
    the xArm7 (base at (-0.45, 0, 0)) three reach limits meet here:

    - a top-down TCP at the chest top's height (0.49-0.52 m) reaches only 0.50-0.55 m from the base axis;
    - a horizontal handle grasp pointing away from the base fails closer than about 0.3 m to it at the bottom
      and middle drawers' heights, so a pull straight towards the base (OpenDrawer's chest faces the robot)
      must start beyond 0.5 m, which puts the nearest spot of the top 0.6 m out;
    - the rest pose's hand (0.36 m in front of the base, 0.27 m up) must stay clear of the chest.

    So the chest is placed in polar coordinates about the base axis: its centre 0.60 +- 0.02 m from it at a
    bearing of -0.70 +- 0.10 rad (40 degrees to the robot's right), its drawer fronts facing the base turned by
    -0.70 +- pi/8 rad (RLBench's base rotation bounds) about +z. The nominal chest stands at (0.01, -0.39) with
    yaw 0.17, drawers facing +y turned 10 degrees towards the robot: RLBench's arrangement (chest at
    (0.025, -0.175), yaw 0), moved 0.21 m further to the robot's right. The pull then runs across the robot's
    front rather than into its base, the cube's spot on the top (the corner nearest the robot, chest frame
    (-0.12, 0.13)) lies 0.40-0.47 m from the base axis, and the handles 0.39-0.56 m. The chest's legs stay on
    the table; its far corner (about a quarter of its footprint) lies beyond PerAct's point-cloud bounds
    (y < -0.5), its fronts, handles, opened drawers and the cube's spot inside them.
    """

    level = "LH-1"
    num_interactions = 6

    def _load_task(self, options: dict):
        super()._load_task(options)
        self.item = build_cube(self.scene, "item", CUBE_HALF, CUBE_MASS, CUBE_COLOR)

    def _sample_chest_pose(self, b: int) -> Pose:
        distance = CHEST_DISTANCE + (2 * torch.rand(b) - 1) * CHEST_DISTANCE_RANGE
        bearing = CHEST_BEARING + (2 * torch.rand(b) - 1) * CHEST_BEARING_RANGE
        turn = CHEST_TURN + (2 * torch.rand(b) - 1) * CHEST_TURN_RANGE
        xyz = torch.stack(
            [ROBOT_BASE.p[0] + distance * torch.cos(bearing), distance * torch.sin(bearing), torch.zeros(b)], -1
        )
        # chest +y (out of the drawer fronts) points from the chest to the base, turned by ``turn``
        return Pose.create_from_pq(xyz, yaw_quat(bearing + math.pi / 2 + turn))

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        chest = self._sample_chest_pose(b)
        self.chest.set_pose(chest)
        self.chest.set_qpos(torch.zeros(b, 3))
        self.chest.set_qvel(torch.zeros(b, 3))
        self.item.set_pose(self._initial_item_pose(env_idx, chest))
        self.item.set_linear_velocity(torch.zeros(b, 3))
        self.item.set_angular_velocity(torch.zeros(b, 3))

    def _initial_item_pose(self, env_idx: torch.Tensor, chest: Pose) -> Pose:
        raise NotImplementedError

    def item_in_drawers(self) -> torch.Tensor:
        """Whether the cube's centre lies in each drawer's interior (up to its rim), (num_envs, 3)."""
        half, center = drawer_interior()
        return torch.stack([points_in_box(self.item.pose.p, d.pose, half, center) for d in self.drawers], -1)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        return super().planning_obstacles(env_index) + [Box("item", (CUBE_HALF,) * 3, np_pose(self.item, env_index))]

    def task_state(self) -> dict:
        """OpenDrawer's state (chosen drawer, its handle, the pull direction, the chest) plus the cube's pose."""
        return dict(super().task_state(), item=np_pose(self.item))


@register_task("ManiLong-PutItemInDrawer-v1", max_episode_steps=1200)
class PutItemInDrawerEnv(DrawerItemEnv):
    """
    **Task Description:**
    A chest of three drawers stands on the table, a 4 cm cube on its top. Open the chosen drawer, then pick the
    cube from the chest top and put it into that drawer (6 physical interactions: pre-grasp, grasp and pull of
    the handle; pre-grasp, grasp and place of the cube).

    **Randomizations:**
    - variation v in {bottom, middle, top} chooses the drawer;
    - the chest's pose, uniform in polar coordinates about the robot base's axis (layout in
      ``DrawerItemEnv``): centre 0.60 +- 0.02 m from the axis at a bearing of -0.70 +- 0.10 rad, drawer fronts
      facing the base turned by -0.70 rad +- pi/8 (RLBench's base rotation bounds), which leaves them facing
      about +y as RLBench's do; all drawers closed and at rest;
    - the cube stands on the chest top at a fixed spot of the chest frame, as in RLBench (which does not
      resample it): the corner nearest the robot, (-0.12, 0.13) from the top's centre (RLBench: (0.025, 0.025),
      out of the xArm7's top-down reach), edges aligned with the chest.

    **Success Conditions:**
    - the cube's centre lies inside the chosen drawer's interior (between its walls, from its floor up to its
      rim: ``drawer_interior`` in the drawer's link frame), wherever the drawer has slid. RLBench detects the
      cube in a 0.30 x 0.30 x 0.075 m box inside the drawer and has no "nothing grasped" or drawer-joint
      condition for this task; neither has this.
    """

    def _initial_item_pose(self, env_idx: torch.Tensor, chest: Pose) -> Pose:
        b = len(env_idx)
        local = torch.tensor([[*TOP_ITEM_XY, CHEST_TOP + CUBE_HALF + 1e-4]]).expand(b, -1)
        return Pose.create_from_pq(chest_to_world(chest, local), chest.q)

    def evaluate(self):
        inside = self.item_in_drawers()
        return dict(success=inside.gather(1, self.variation[:, None])[:, 0], item_in_drawer=inside)


# ------------------------------------------------------------------------------------------------- solvers
def chest_point(state: dict, local) -> np.ndarray:
    """A chest-frame point in the world frame (env 0)."""
    return (state["chest"] * sapien.Pose(p=list(local))).p


def across_drawers_yaw(state: dict) -> float:
    """``top_down_grasps`` yaw whose fingers close along the chest's x axis, across the drawers (its closing
    axis is (sin yaw, -cos yaw)): the hand's thin side then faces the drawer fronts."""
    w, _, _, z = state["chest"].q
    return 2 * math.atan2(z, w) + math.pi / 2


def jump_free(result, qpos: np.ndarray) -> bool:
    """Whether a plan succeeded without a jump between consecutive joint targets. The planner finishes a screw
    motion with a closed-loop IK refinement that can land on another branch (e.g. the last joint 4 pi away)
    and appends it as one step, which swings the arm through the scene."""
    if not result.success:
        return False
    path = np.vstack([np.asarray(qpos)[: result.path.shape[1]], result.path])
    return float(np.abs(np.diff(path, axis=0)).max()) <= MAX_JOINT_STEP


def feasible(planner: MotionPlanner, qpos: np.ndarray, moves: list[Move], straight: bool) -> bool:
    """Whether every move can be planned without a joint jump, each from where the previous one ends: as a
    straight TCP line or screw motion (``straight``, as OpenDrawer's ``straight_line_feasible``), or as the
    solver plans it (free paths where a move is not linear)."""
    q = np.asarray(qpos, dtype=np.float64)
    for move in moves:
        result = planner.plan(q, move.pose, collision=move.collision, linear=move.linear or straight)
        if not jump_free(result, q):
            return False
        q = np.concatenate([result.path[-1], q[result.path.shape[1] :]])
    return True


def checked_move(
    ex, poses, label: str, collision: bool = True, linear: bool = False, ignore: tuple[str, ...] = ()
) -> None:
    """``ex.move`` to the first of the equivalent ``poses`` (in the executor's order: nearest orientation first)
    whose plan has no joint jump (``jump_free``); raises ``SolverFailed`` if there is none. Line and screw plans
    are deterministic, so the executor's own plan is the one checked here."""
    poses = poses if isinstance(poses, list) else [poses]
    ex.planner.set_obstacles(ex.base.planning_obstacles())
    tcp_q = ex.base.agent.tcp.pose.q[0].cpu().numpy()
    reasons = []
    for goal in sorted(poses, key=lambda g: -abs(float(np.dot(g.q, tcp_q)))):
        result = ex.planner.plan(ex.qpos(), goal, collision=collision, linear=linear, ignore=ignore)
        if jump_free(result, ex.qpos()):
            ex.move(goal, collision=collision, linear=linear, ignore=ignore, label=label)
            return
        reasons.append(result.reason or "joint jump in the plan")
    raise SolverFailed(f"{label}: {' | '.join(reasons)}")


def reachable(planner: MotionPlanner, qpos: np.ndarray, poses: list[sapien.Pose]) -> bool:
    """Whether a collision-free IK solution reaches one of the equivalent ``poses`` (the planner's bounded,
    seeded IK check)."""
    return any(
        planner._reachable(planner.planner.transform_goal_to_wrt_base(np.hstack([p.p, p.q])), qpos) for p in poses
    )


def open_chosen_drawer(
    env: DrawerItemEnv, ex, pulls: tuple[float, ...], then: Callable[[float], list[sapien.Pose]] | None = None
) -> None:
    """OpenDrawer's moves (ready, pre-grasp, grasp, pull straight out), then release and back off the handle.
    Of the pull distances ``pulls`` (longest first) and the two grasp flips it takes the first whose moves are
    all straight TCP lines (or screw motions) and after which ``then(pull)`` (equivalent poses the rest of the
    solver needs) is reachable: where the drawer faces the base the full pull would end too close to it,
    where it faces across the robot a cube in the pulled drawer can end out of reach."""
    candidates = []
    for pull_distance in pulls:
        for flip in (False, True):
            moves = drawer_moves(env, flip, pull_distance)
            end = moves[-1].pose
            back = sapien.Pose(end.p + RELEASE_RETREAT * env.task_state()["pull_direction"], end.q)
            candidates.append((pull_distance, [*moves, Move("handle_retreat", back, collision=False, linear=True)]))
    # turning the hand at the rest position (the ready move) can swing the elbow into the chest beside it:
    # then go without it, and only then accept free paths, which end in arbitrary arm configurations
    candidates += [(d, m[1:]) for d, m in candidates]
    ex.planner.set_obstacles(env.planning_obstacles())  # the executor's planner may come from another episode
    q0 = ex.qpos()
    reach = {d: then is None or reachable(ex.planner, q0, then(d)) for d in pulls}
    moves = next((m for d, m in candidates if reach[d] and feasible(ex.planner, q0, m, straight=True)), None)
    straight_lines = moves is not None
    if moves is None:
        ordered = [m for d, m in candidates if reach[d]] + [m for d, m in candidates if not reach[d]]
        moves = next((m for m in ordered if feasible(ex.planner, q0, m, straight=False)), candidates[0][1])
    for move in moves:
        pose = move.pose
        if move.label == "handle_retreat":  # straight back from where the handle is now, at its height
            state = env.task_state()
            pose = sapien.Pose(state["handle"].p + RELEASE_RETREAT * state["pull_direction"], pose.q)
        # as checked: straight lines (or screw motions) where they were found, so the arm keeps a known
        # configuration; OpenDrawer's own solver plans its ready and pre-grasp moves freely
        checked_move(ex, pose, move.label, collision=move.collision, linear=move.linear or straight_lines)
        if move.label == "grasp":
            ex.close_gripper(label="close_on_handle")
        elif move.label == "pull":
            ex.open_gripper(label="release_handle")


def turn_hand_down(env: DrawerItemEnv, ex, yaw: float, z: float) -> None:
    """From the released handle, point the hand down at height ``z`` on a straight line (or screw motion), so
    that the arm keeps its configuration for the top-down moves that follow (a free path ends in an arbitrary
    one). Where the drawer faces across the robot that spot can be out of reach: then up there a little closer
    to the base, then only 5 cm up, then any path."""
    p = env.agent.tcp.pose.p[0].cpu().numpy()
    inward = ROBOT_BASE.p[:2] - p[:2]
    inward = HAND_DOWN_INWARD * inward / np.linalg.norm(inward)
    spots = [[p[0], p[1], z], [p[0] + inward[0], p[1] + inward[1], z], [p[0], p[1], p[2] + 0.05]]
    go(ex, [top_down_grasps(spot, yaw) for spot in spots], label="hand_down")


def go(ex, goals: list[list[sapien.Pose]], label: str, ignore: tuple[str, ...] = ()) -> None:
    """A collision-free move to the first of ``goals`` (each a list of equivalent poses) reached by a straight
    TCP line or screw motion, or, where none is, by a free path to the first."""
    for poses in goals:
        try:
            checked_move(ex, poses, label, linear=True, ignore=ignore)
            return
        except SolverFailed:
            pass
    checked_move(ex, goals[0], label, ignore=ignore)


def carry(ex, poses: list[sapien.Pose], label: str) -> None:
    """A transit move holding the cube (which is then not an obstacle)."""
    go(ex, [poses], label, ignore=("item",))


def straight(ex, poses: list[sapien.Pose], label: str) -> None:
    """A straight TCP line clear of the chest (the cube being grasped or held is not an obstacle), or, where
    there is none, a straight line ignoring collisions (RLBench's ``ignore_collisions``)."""
    try:
        checked_move(ex, poses, label, linear=True, ignore=("item",))
    except SolverFailed:
        checked_move(ex, poses, label, linear=True, collision=False)


def pick_item(ex, item_p: np.ndarray, yaw: float, above_z: float, lift_z: float, prefix: str) -> None:
    """Above the cube, straight down onto it, close, straight up to ``lift_z``."""
    grasp_z = item_p[2] + GRASP_ABOVE_CENTER
    go(ex, [top_down_grasps([*item_p[:2], above_z], yaw)], label=f"above_{prefix}")
    straight(ex, top_down_grasps([*item_p[:2], grasp_z], yaw), label=f"grasp_{prefix}")
    ex.close_gripper(label=f"close_on_{prefix}")
    straight(ex, top_down_grasps([*item_p[:2], lift_z], yaw), label=f"lift_{prefix}")


def place_item(ex, env: DrawerItemEnv, target_xy: np.ndarray, surface_z: float, yaw: float, prefix: str) -> None:
    """Carry the held cube above ``target_xy`` at the transit height, lower it straight down until it is
    ``DROP`` above ``surface_z``, release, and retreat straight up."""
    # aim the cube, not the TCP: correct for where the cube sits between the fingers
    in_hand = env.task_state()["item"].p[:2] - env.agent.tcp.pose.p[0, :2].cpu().numpy()
    xy = np.asarray(target_xy) - in_hand
    drop_z = surface_z + CUBE_HALF + DROP + GRASP_ABOVE_CENTER
    carry(ex, top_down_grasps([*xy, TRANSIT_Z], yaw), label=f"above_{prefix}")
    straight(ex, top_down_grasps([*xy, drop_z], yaw), label=f"lower_{prefix}")
    ex.open_gripper(label=f"release_{prefix}")
    straight(ex, top_down_grasps([*xy, drop_z + 0.06], yaw), label=f"retreat_{prefix}")


@register_solver("ManiLong-PutItemInDrawer-v1")
def solve_put_item_in_drawer(env: PutItemInDrawerEnv, ex) -> None:
    """RLBench's waypoints: open the drawer with OpenDrawer's moves (pull 0.2 m, or 0.17 / 0.14 m where that
    is out of reach), release and back off; point the hand down; above the cube, down, close, lift; over the
    opened part of the drawer, down into it, release, up. The fingers close across the drawers (along the
    chest's x axis), so the hand's thin side passes the handles of the drawers above. Every move is a straight
    TCP line or screw motion where one exists, which keeps the episode deterministic."""
    state = env.task_state()
    yaw = across_drawers_yaw(state)
    drawer = state["drawer"]

    def above_drawer(pull: float):  # where the cube is carried to once the drawer is pulled out by ``pull``
        return top_down_grasps([*chest_point(state, (0.0, place_in_drawer_y(drawer, pull), 0.0))[:2], TRANSIT_Z], yaw)

    open_chosen_drawer(env, ex, PUT_PULLS, then=above_drawer)
    # up to the transit height in front of the chest, then across to above the cube
    turn_hand_down(env, ex, yaw, TRANSIT_Z)
    pick_item(ex, state["item"].p, yaw, TRANSIT_Z, TRANSIT_Z, "item")
    # the drawer may have slid less than the pull: place by where it is
    target = chest_point(state, (0.0, place_in_drawer_y(drawer, float(env.drawer_openings()[0, drawer])), 0.0))
    place_item(ex, env, target[:2], drawer_floor(drawer), yaw, "drawer")
