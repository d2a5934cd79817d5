"""The drawer-chest scene shared by OpenDrawer, PutItemInDrawer and TakeItemOutOfDrawer: the chest with its
drawers, openings, planning boxes and task state (``DrawerChestEnv``), the chest plus RLBench's cube
(``DrawerItemEnv``), and the solver moves on them (grasp and pull a handle, carry the cube over the chest)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.drawer_chest import (
    DRAWER_HEIGHT,
    DRAWER_NAMES,
    DRAWER_WALL,
    HANDLE_IN_DRAWER,
    LEG_LENGTH,
    LEG_RADIUS,
    SHELL_CENTER_Z,
    SHELL_PLATE,
    SHELL_SIZE,
    build_drawer_chest,
    drawer_boxes,
    drawer_center,
    drawer_interior,
    handle_box,
    leg_positions,
    shell_boxes,
)
from manilong_ms.assets.primitives import build_cube
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, np_pose
from manilong_ms.tasks.sampling import top_down_grasps, yaw_quat
from manilong_ms.tasks.skills import Move, feasible, go, side_grasp_quat, straight

NOMINAL_CHEST = sapien.Pose(p=[0.305, 0.0, 0.0], q=[math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
"""where the chest is built (each task places it per episode)"""
PRE_GRASP_OFFSET = 0.087  # RLBench open_drawer's waypoint0, in front of the handle
PULL_DISTANCE = 0.237  # RLBench open_drawer's waypoint2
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

RELEASE_RETREAT = 0.05  # back off the released handle along the pull (RLBench's waypoint3 goes 0.11 m)
GRASP_ABOVE_CENTER = 0.005  # TCP this far above the cube's centre when grasping it
CLEARANCE = 0.025  # the carried cube's underside clears the chest top by this much in transit
TRANSIT_Z = CHEST_TOP + CLEARANCE + CUBE_HALF + GRASP_ABOVE_CENTER
"""TCP height for carrying the cube over the chest (0.519 m)."""
HAND_DOWN_INWARD = 0.10  # see turn_hand_down
DROP = 0.01  # the cube is released this far above the surface it is put on
PLACE_IN_DRAWER_Y = 0.31
"""Chest-frame y of the cube when it is put into the opened drawer: the middle of the opened part, clear of the
handles of the drawers above (RLBench's waypoint8 is at 0.32)."""


class DrawerChestEnv(ManiLongEnv):
    """A chest of three drawers on the table (``build_drawer_chest``): its drawers' openings, planning boxes and
    task state. The base of the drawer tasks, not a task itself."""

    variation_names = DRAWER_NAMES

    def _load_task(self, options: dict):
        self.chest = build_drawer_chest(self.scene, "drawer_chest", NOMINAL_CHEST)
        self.drawers = [self.chest.links_map[f"drawer_{name}"] for name in DRAWER_NAMES]
        joint_names = [joint.name for joint in self.chest.active_joints]
        self.drawer_dofs = [joint_names.index(f"drawer_joint_{name}") for name in DRAWER_NAMES]

    def drawer_openings(self) -> torch.Tensor:
        """How far each drawer is pulled out, (num_envs, 3) in metres: bottom, middle, top."""
        return self.chest.get_qpos()[:, self.drawer_dofs]

    def _drawer_progress(self, threshold: float, grasped: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Stages (0..3) and distance of opening the chosen drawer past ``threshold`` metres, ``grasped`` (num_envs,)
        whether its handle is held: 0 before (distance: the TCP to the handle bar's centre), 1 grasped (the pull
        left), 2 grasped and within 3 cm of the threshold, 3 past it (0)."""
        k = self.variation[:, None]
        opening = self.drawer_openings().gather(1, k)[:, 0]
        raw = torch.stack([d.pose.raw_pose for d in self.drawers], 1).gather(1, k[..., None].expand(-1, -1, 7))[:, 0]
        handle = (Pose.create(raw) * sapien.Pose(p=list(HANDLE_IN_DRAWER))).p
        to_handle = torch.linalg.norm(self.agent.tcp.pose.p - handle, dim=-1)
        left = (threshold - opening).clamp(min=0.0)
        opened = opening > threshold
        stages = torch.where(opened, 3.0, torch.where(grasped, torch.where(left < 0.03, 2.0, 1.0), 0.0))
        return stages, torch.where(opened, 0.0, torch.where(grasped, left, to_handle))

    def _set_openings(self, openings: dict[int, float]) -> None:
        """Sets env 0's drawers (index: opening in metres; the others closed) at rest, the other envs' unchanged."""
        qpos, qvel = self.chest.get_qpos().clone(), self.chest.get_qvel().clone()
        qpos[0], qvel[0] = 0.0, 0.0
        for k, opening in openings.items():
            qpos[0, self.drawer_dofs[k]] = opening
        self.chest.set_qpos(qpos)
        self.chest.set_qvel(qvel)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        chest = np_pose(self.chest, env_index)
        boxes = [Box(f"shell_{i}", half, chest * sapien.Pose(p=c)) for i, (half, c) in enumerate(shell_boxes())]
        leg_half = (LEG_RADIUS, LEG_RADIUS, LEG_LENGTH / 2)
        for i, xy in enumerate(leg_positions()):
            boxes.append(Box(f"leg_{i}", leg_half, chest * sapien.Pose(p=[*xy, LEG_LENGTH / 2])))
        handle_half, handle_center = handle_box()
        for name, link in zip(DRAWER_NAMES, self.drawers, strict=True):
            drawer = np_pose(link, env_index)
            for i, (half, c) in enumerate(drawer_boxes()):
                boxes.append(Box(f"drawer_{name}_{i}", half, drawer * sapien.Pose(p=c)))
            boxes.append(Box(f"handle_{name}", handle_half, drawer * sapien.Pose(p=handle_center)))
        return super().planning_obstacles(env_index) + boxes

    def task_state(self) -> dict:
        """The chosen drawer (index), its handle bar's centre as a pose with the chest's yaw, the unit pull
        direction (out of the drawer front) and the chest's pose, all in the world frame, for env 0."""
        k = int(self.variation[0])
        drawer = np_pose(self.drawers[k])
        handle = drawer * sapien.Pose(p=HANDLE_IN_DRAWER)
        pull = drawer.to_transformation_matrix()[:3, 1]
        return dict(drawer=k, handle=handle, pull_direction=pull, chest=np_pose(self.chest))

    def _place_chest(self, pose: Pose) -> None:
        """Puts the chest of the envs being reset at ``pose``, every drawer closed and at rest."""
        self.chest.set_pose(pose)
        self.chest.set_qpos(torch.zeros(len(pose), len(DRAWER_NAMES)))
        self.chest.set_qvel(torch.zeros(len(pose), len(DRAWER_NAMES)))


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


class DrawerItemEnv(DrawerChestEnv):
    """
    The drawer chest (``DrawerChestEnv``) plus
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
    in_slice = True
    symmetries = {"item": 4}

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
        self._place_chest(chest)
        self.item.set_pose(self._initial_item_pose(env_idx, chest))
        self.item.set_linear_velocity(torch.zeros(b, 3))
        self.item.set_angular_velocity(torch.zeros(b, 3))

    def _initial_item_pose(self, env_idx: torch.Tensor, chest: Pose) -> Pose:
        raise NotImplementedError

    def item_in_drawers(self) -> torch.Tensor:
        """Whether the cube's centre lies in each drawer's interior (up to its rim), (num_envs, 3)."""
        half, center = drawer_interior()
        return torch.stack([points_in_box(self.item.pose.p, d.pose, half, center) for d in self.drawers], -1)

    drawer_opened = 0.10
    """For ``stage_progress``: the chosen drawer counts as opened once out this far, when a cube fits into (and
    out of) its opened part with 2 cm to spare; the solvers pull 0.14-0.237 m."""

    def _drawer_then_item_progress(
        self, target: torch.Tensor, in_goal: torch.Tensor, success: torch.Tensor, opened: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Stages 0..6 and distance: OpenDrawer's three stages of pulling the chosen drawer past
        ``drawer_opened`` (or already ``opened``), then 3 before the cube is grasped (distance: the TCP to the
        cube), 4 grasped (the cube to ``target``, world (num_envs, 3)), 5 grasped and ``in_goal`` or within
        3 cm of ``target`` horizontally and above it, 6 ``success`` (0)."""
        grasped = self.agent.grasped([*self.drawers, self.item])
        handle_grasped = grasped[:, :3].gather(1, self.variation[:, None])[:, 0]
        drawer_stages, drawer_distance = self._drawer_progress(self.drawer_opened, handle_grasped)
        done = drawer_stages >= 3 if opened is None else (drawer_stages >= 3) | opened
        held, item = grasped[:, 3], self.item.pose.p
        to_item = torch.linalg.norm(self.agent.tcp.pose.p - item, dim=-1)
        to_target = torch.linalg.norm(item - target, dim=-1)
        over = (torch.linalg.norm(item[:, :2] - target[:, :2], dim=-1) < 0.03) & (item[:, 2] > target[:, 2] - 0.01)
        item_stages = torch.where(held, torch.where(in_goal | over, 2.0, 1.0), 0.0)
        stages = torch.where(success, 6.0, torch.where(done, 3.0 + item_stages, drawer_stages))
        distance = torch.where(done, torch.where(held, to_target, to_item), drawer_distance)
        return stages, torch.where(success, 0.0, distance)

    def _put_item(self, openings: dict[int, float], local) -> None:
        """Env 0's drawers out by ``openings`` (index: metres, the others closed), and its cube at rest at
        ``local`` in the chest frame, edges aligned with the chest; the other envs unchanged."""
        self._set_openings(openings)
        world = Pose.create(self.chest.pose.raw_pose[:1]) * sapien.Pose(p=[float(v) for v in local])
        raw = self.item.pose.raw_pose.clone()
        raw[0] = world.raw_pose[0]
        self.item.set_pose(Pose.create(raw))
        linear, angular = self.item.linear_velocity.clone(), self.item.angular_velocity.clone()
        linear[0], angular[0] = 0.0, 0.0
        self.item.set_linear_velocity(linear)
        self.item.set_angular_velocity(angular)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        return super().planning_obstacles(env_index) + [Box("item", (CUBE_HALF,) * 3, np_pose(self.item, env_index))]

    def task_state(self) -> dict:
        """OpenDrawer's state (chosen drawer, its handle, the pull direction, the chest) plus the cube's pose."""
        return dict(super().task_state(), item=np_pose(self.item))


# ------------------------------------------------------------------------------------------------ solver moves
def drawer_moves(env: DrawerChestEnv, flip: bool, pull_distance: float = PULL_DISTANCE) -> list[Move]:
    """The solver's moves for one of the two grasp flips: ready, pre-grasp, grasp and a pull of
    ``pull_distance`` metres."""
    state = env.task_state()
    handle, pull = state["handle"].p, state["pull_direction"]
    # RLBench's (90, 0, 0) turned with the chest: the fingers close vertically, one above and one below the bar
    q = side_grasp_quat(-pull, [0.0, 0.0, -1.0 if flip else 1.0])
    # Turn the fingers' closing axis while the hand still points down: a straight motion from the rest pose
    # to the horizontal pre-grasp spreads that turn over the forearm and wrist joints and ends near the joint
    # limits that the pull then runs into.
    pointing_down = sapien.Pose(q=q) * sapien.Pose(q=[math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4), 0.0])
    return [
        Move("ready", sapien.Pose(env.agent.tcp.pose.p[0].cpu().numpy(), pointing_down.q)),
        Move("pre_grasp", sapien.Pose(handle + PRE_GRASP_OFFSET * pull, q)),
        Move("grasp", sapien.Pose(handle, q), collision=False, linear=True),
        Move("pull", sapien.Pose(handle + pull_distance * pull, q), collision=False, linear=True),
    ]


def chest_point(state: dict, local) -> np.ndarray:
    """A chest-frame point in the world frame (env 0)."""
    return (state["chest"] * sapien.Pose(p=list(local))).p


def across_drawers_yaw(state: dict) -> float:
    """``top_down_grasps`` yaw whose fingers close along the chest's x axis, across the drawers (its closing
    axis is (sin yaw, -cos yaw)): the hand's thin side then faces the drawer fronts."""
    w, _, _, z = state["chest"].q
    return 2 * math.atan2(z, w) + math.pi / 2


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
    reach = {d: then is None or ex.planner.reachable(then(d), q0) for d in pulls}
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
        ex.move(pose, collision=move.collision, linear=move.linear or straight_lines, label=move.label)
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


def pick_item(ex, item_p: np.ndarray, yaw: float, above_z: float, lift_z: float, prefix: str) -> None:
    """Above the cube, straight down onto it, close, straight up to ``lift_z``."""
    grasp_z = item_p[2] + GRASP_ABOVE_CENTER
    go(ex, [top_down_grasps([*item_p[:2], above_z], yaw)], label=f"above_{prefix}")
    straight(ex, top_down_grasps([*item_p[:2], grasp_z], yaw), label=f"grasp_{prefix}", ignore=("item",))
    ex.close_gripper(label=f"close_on_{prefix}")
    straight(ex, top_down_grasps([*item_p[:2], lift_z], yaw), label=f"lift_{prefix}", ignore=("item",))


def place_item(ex, env: DrawerItemEnv, target_xy: np.ndarray, surface_z: float, yaw: float, prefix: str) -> None:
    """Carry the held cube above ``target_xy`` at the transit height, lower it straight down until it is
    ``DROP`` above ``surface_z``, release, and retreat straight up."""
    # aim the cube, not the TCP: correct for where the cube sits between the fingers
    in_hand = env.task_state()["item"].p[:2] - env.agent.tcp.pose.p[0, :2].cpu().numpy()
    xy = np.asarray(target_xy) - in_hand
    drop_z = surface_z + CUBE_HALF + DROP + GRASP_ABOVE_CENTER
    go(ex, [top_down_grasps([*xy, TRANSIT_Z], yaw)], label=f"above_{prefix}", ignore=("item",))
    straight(ex, top_down_grasps([*xy, drop_z], yaw), label=f"lower_{prefix}", ignore=("item",))
    ex.open_gripper(label=f"release_{prefix}")
    straight(ex, top_down_grasps([*xy, drop_z + 0.06], yaw), label=f"retreat_{prefix}", ignore=("item",))
