"""Motion planning for the xArm7 with mplib: screw motion first, RRT-Connect as fallback.

Planning never raises for an unreachable or colliding goal: it returns a failed ``PlanResult`` with a
reason, and RRT-Connect runs under a time limit so a plan always ends in bounded time.
"""

from __future__ import annotations

import ctypes
import itertools
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import mplib
import numpy as np
import sapien
from mplib.pymp.collision_detection import fcl

from manilong_ms.agents.xarm7 import XArm7

MAX_JOINT_STEP = 0.3
"""rad: the most any arm joint may move between consecutive targets of a plan (one control step apart); a plan with
a larger jump (IK landing on another branch, e.g. the last joint 2 pi away) would swing the arm through the scene"""
GOAL_MARGIN = 0.5
"""rad: a free path's goal configuration with this much range left on every joint counts as clear of the limits"""
FREE_PATH_TRIES = 3
"""goal configurations a free path is planned to, best first, before mplib's own goal"""
UNWIND_TRIES = 4
"""plans tried to unwind a free path's wound joints (``MotionPlanner._unwound``)"""
IK_RESTARTS = 20
"""seeded IK restarts whose distinct collision-free solutions a free path may end in (``_free_path_goals``)"""
REACH_RESTARTS = 200
"""seeded IK restarts before a pose counts as unreachable: a pose amid obstacles may have collision-free solutions
on only a small part of the arm's redundancy, which 20 restarts miss (``tests/test_planner.py``: three boxes over
the table). The first 20 are ``IK_RESTARTS``'s, so a pose those reach gets the same solution; 200 take 0.15 s
where none is collision-free."""
CARRIED_CLEARANCE = 0.005
"""m: a carried object's box is this much smaller on every side than its obstacle box, so that resting where it is
put (a cup 1 mm above a shelf) is not a collision"""
SELF_MOTION_STEP, SELF_MOTION_STEPS, SELF_MOTION_LINE_EVERY = 0.05, 60, 4
"""a self-motion's step round the null space (rad), the most steps it takes each way, and how many steps apart it
tries the line (``MotionPlanner._line_after_self_motion``)"""
OMPL_SEED = 1
"""the seed OMPL's sampler starts from at every RRT-Connect plan (``_seeded_ompl``)"""


@cache
def _ompl_set_seed() -> Callable[[int], None]:
    """``ompl::RNG::setSeed`` of the libompl bundled with mplib, which does not expose it."""
    libs = sorted((Path(mplib.__file__).parent.parent / "mplib.libs").glob("libompl*.so*"))
    if not libs:
        raise RuntimeError(f"libompl not found next to mplib ({Path(mplib.__file__).parent.parent / 'mplib.libs'})")
    set_seed = ctypes.CDLL(str(libs[0]))._ZN4ompl3RNG7setSeedEm
    set_seed.argtypes, set_seed.restype = [ctypes.c_ulong], None
    return set_seed


def _seeded_ompl() -> None:
    """Restarts OMPL's seed generator at ``OMPL_SEED``: the sampler of the next RRT-Connect plan then draws the same
    states in every run, so the same query gets the same path (OMPL seeds it from the clock otherwise), unless the
    search runs into its time limit."""
    _ompl_set_seed()(OMPL_SEED)


@dataclass(frozen=True)
class Box:
    """A box obstacle: name, half extents (3,) and world pose; ``part_of``: the free object it is one of several
    boxes of (a tray's), so that naming that object in ``ignore`` leaves out all of them."""

    name: str
    half_size: tuple[float, float, float]
    pose: sapien.Pose
    part_of: str = ""


@dataclass(frozen=True)
class _Carried:
    """A held object's box moving with the TCP (``MotionPlanner._carry``): its pose relative to the TCP (base frame)
    and the obstacles it is checked against."""

    name: str
    shape: fcl.CollisionObject
    in_tcp: np.ndarray
    against: tuple[tuple[str, fcl.CollisionObject], ...]


@dataclass
class PlanResult:
    success: bool
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    """(T, 7) arm joint targets, one per control step."""
    reason: str = ""
    method: str = ""


@contextmanager
def _native_stdout_silenced():
    """Sends what native code writes to file descriptor 1 to /dev/null for the duration."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def as_pose(target: sapien.Pose | np.ndarray) -> sapien.Pose:
    """Accepts a sapien.Pose or a 4x4 homogeneous matrix."""
    if isinstance(target, sapien.Pose):
        return target
    mat = np.asarray(target, dtype=np.float64)
    if mat.shape != (4, 4):
        raise ValueError(f"target pose must be a sapien.Pose or a 4x4 matrix, got shape {mat.shape}")
    return sapien.Pose(mat)


def _jump_free(path: np.ndarray, qpos: np.ndarray) -> bool:
    """Whether no joint moves more than ``MAX_JOINT_STEP`` between consecutive targets, starting from ``qpos``."""
    full = np.vstack([np.asarray(qpos)[: path.shape[1]], path])
    return float(np.abs(np.diff(full, axis=0)).max()) <= MAX_JOINT_STEP


class MotionPlanner:
    """Plans TCP-pose goals for one env's robot, with boxes (table, fixtures) as obstacles."""

    def __init__(
        self,
        base_pose: sapien.Pose,
        control_dt: float,
        urdf_path: str,
        link_names: list[str],
        joint_names: list[str],
        vel_scale: float = 0.9,
        acc_scale: float = 0.9,
        rrt_time_limit: float = 1.0,
    ):
        self.control_dt = control_dt
        self.rrt_time_limit = rrt_time_limit
        self.planner = mplib.Planner(
            urdf=urdf_path,
            srdf=urdf_path.replace(".urdf", ".srdf"),
            user_link_names=link_names,
            user_joint_names=joint_names,
            move_group=XArm7.ee_link_name,
            joint_vel_limits=np.ones(7) * vel_scale,
            joint_acc_limits=np.ones(7) * acc_scale,
        )
        self.planner.set_base_pose(np.hstack([base_pose.p, base_pose.q]))
        self._base = base_pose.to_transformation_matrix()
        self._boxes: dict[str, Box] = {}
        self._objects: dict[str, fcl.CollisionObject] = {}
        """the enabled boxes' collision objects, by name"""
        self._carried: tuple[_Carried, ...] = ()
        self._qpos = np.zeros(0)
        """the full joint vector (fingers included) of the plan in progress: an arm configuration's TCP pose"""

    @staticmethod
    def arguments(env) -> dict:
        """The constructor's arguments for the env's robot (picklable: planner processes build their own)."""
        base = env.unwrapped
        robot = base.agent.robot
        return dict(
            base_pose=sapien.Pose(robot.pose.p[0].cpu().numpy(), robot.pose.q[0].cpu().numpy()),
            control_dt=base.control_timestep,
            urdf_path=base.agent.urdf_path,
            link_names=[link.get_name() for link in robot.get_links()],
            joint_names=[joint.get_name() for joint in robot.get_active_joints()],
        )

    @classmethod
    def for_env(cls, env, **kwargs) -> MotionPlanner:
        """A planner for the (single, CPU) env's agent, with the env's planning obstacles loaded."""
        planner = cls(**cls.arguments(env), **kwargs)
        planner.set_obstacles(env.unwrapped.planning_obstacles())
        return planner

    def set_obstacles(self, boxes: list[Box]) -> None:
        """Replaces all box obstacles."""
        self._set_enabled(list(self._boxes), False)
        self._boxes = {b.name: b for b in boxes}
        self._set_enabled(list(self._boxes), True)

    def obstacles(self) -> list[Box]:
        """The box obstacles, as ``set_obstacles`` last set them or ``carry_along`` moved them."""
        return list(self._boxes.values())

    def carry_along(self, objects: tuple[str, ...], start: np.ndarray, end: np.ndarray) -> None:
        """Moves the boxes of the held ``objects`` as the TCP moves from the full joint vector ``start`` to ``end``:
        a sequence of moves checked before any is made (``skills.feasible``) plans each from where the last one left
        what the gripper holds."""
        self._qpos = np.asarray(start, dtype=np.float64)
        motion = self._tcp_world(end) @ np.linalg.inv(self._tcp_world(start))
        names = self._named(objects)
        for name in names:
            box = self._boxes[name]
            self._boxes[name] = Box(
                name, box.half_size, sapien.Pose(motion @ box.pose.to_transformation_matrix()), box.part_of
            )
        self._set_enabled(names, True)

    def _named(self, objects: tuple[str, ...]) -> list[str]:
        """The obstacles that make up the ``objects``: a box of that name, or one that is ``part_of`` it (a tray's
        five), so that a rollout that names what the gripper holds leaves all of it out. A door's boxes are not
        parts of the door link: a held door turns about its hinge, it does not go with the hand."""
        return [name for name, box in self._boxes.items() if name in objects or box.part_of in objects]

    def _set_enabled(self, names: list[str], enabled: bool) -> None:
        for name in names:
            if enabled:
                box = self._boxes[name]
                size = 2 * np.asarray(box.half_size, dtype=np.float64)
                self._objects[name] = fcl.CollisionObject(fcl.Box(size), box.pose.p, box.pose.q)
                self.planner.set_normal_object(name, self._objects[name])
            else:
                self.planner.remove_normal_object(name)
                self._objects.pop(name, None)

    def _tcp_world(self, q: np.ndarray) -> np.ndarray:
        """The world-frame TCP pose (4x4) of the arm configuration ``q`` (7) or full joint vector."""
        full = self._qpos.copy()
        full[: len(q)] = q
        pose = self._ee_pose(full)
        return self._base @ sapien.Pose(pose[:3], pose[3:]).to_transformation_matrix()

    def _carry(self, objects: tuple[str, ...], qpos: np.ndarray) -> tuple[_Carried, ...]:
        """The boxes of the held ``objects`` as they sit in the gripper at ``qpos``, each checked against the enabled
        obstacles but those it touches there already (what it is lifted off or slides along)."""
        tcp = self._tcp_world(qpos)
        carried = []
        for name in self._named(objects):
            box = self._boxes[name]
            size = np.maximum(2 * np.asarray(box.half_size, dtype=np.float64) - 2 * CARRIED_CLEARANCE, 1e-3)
            shape = fcl.CollisionObject(fcl.Box(size), box.pose.p, box.pose.q)
            request = fcl.CollisionRequest()
            against = tuple(
                (other, obj)
                for other, obj in self._objects.items()
                if not fcl.collide(shape, obj, request).is_collision()
            )
            in_tcp = np.linalg.inv(tcp) @ box.pose.to_transformation_matrix()
            carried.append(_Carried(name, shape, in_tcp, against))
        return tuple(carried)

    def _carried_collisions(self, q: np.ndarray) -> list[str]:
        """The colliding pairs (carried object - obstacle) of the arm configuration ``q`` (7) or full joint vector."""
        if not self._carried:
            return []
        tcp, request, pairs = self._tcp_world(q), fcl.CollisionRequest(), []
        for held in self._carried:
            pose = sapien.Pose(tcp @ held.in_tcp)
            held.shape.set_transformation(np.hstack([pose.p, pose.q]))
            pairs += [
                f"{held.name}-{name}"
                for name, obj in held.against
                if fcl.collide(held.shape, obj, request).is_collision()
            ]
        return pairs

    def _in_collision(self, q: np.ndarray) -> bool:
        """Whether the arm configuration ``q`` (7) collides with the obstacles or itself, or what it carries does."""
        world = self.planner.planning_world
        world.set_qpos_all(q)
        return bool(world.collide()) or bool(self._carried_collisions(q))

    def _path_ok(self, path: np.ndarray, qpos: np.ndarray) -> bool:
        """Whether a path of mplib's (screw, RRT) from ``qpos`` is ``_jump_free`` and what the gripper carries stays
        clear of the obstacles along it (mplib checks the arm only)."""
        return _jump_free(path, qpos) and not any(self._carried_collisions(q) for q in path)

    def _ee_pose(self, full_q: np.ndarray) -> np.ndarray:
        model = self.planner.pinocchio_model
        model.compute_forward_kinematics(full_q)
        return np.asarray(model.get_link_pose(self.planner.move_group_link_id))

    def _ik_near(
        self, goal_base: np.ndarray, seed_q: np.ndarray, tol: float = 1e-3, clamp: bool = False
    ) -> np.ndarray | None:
        """Closed-loop IK from ``seed_q`` (so the solution stays on the seed's branch); None if it misses.
        ``clamp``: every iterate is held within the joint limits, so that the arm's redundancy takes up what a
        joint at its limit cannot do."""
        model, link = self.planner.pinocchio_model, self.planner.move_group_link_id
        if clamp:
            limits = self.planner.joint_limits
            q = model.compute_IK_CLIK_JL(link, goal_base, seed_q, limits[:, 0], limits[:, 1])[0]
        else:
            q = model.compute_IK_CLIK(link, goal_base, seed_q, [])[0]
        pose = self._ee_pose(q)
        if np.linalg.norm(pose[:3] - goal_base[:3]) > tol or abs(np.dot(pose[3:], goal_base[3:])) < 1 - 1e-5:
            return None
        return q

    def reachable(self, poses: sapien.Pose | list[sapien.Pose], qpos: np.ndarray) -> bool:
        """Whether a collision-free IK solution reaches one of the equivalent world-frame TCP ``poses`` (bounded,
        seeded: closed-loop IK from ``qpos``, then from a fixed set of start configurations)."""
        qpos = np.asarray(qpos, dtype=np.float64)
        return any(
            not self._unreachable(self.planner.transform_goal_to_wrt_base(np.hstack([p.p, p.q])), qpos)
            for p in (poses if isinstance(poses, list) else [poses])
        )

    def _within_limits(self, q: np.ndarray) -> bool:
        """Whether the full joint vector ``q`` keeps the arm's joints within their limits (1 mrad of slack)."""
        idx = self.planner.move_group_joint_indices
        lo, hi = self.planner.joint_limits[idx, 0], self.planner.joint_limits[idx, 1]
        return bool((q[idx] >= lo - 1e-3).all() and (q[idx] <= hi + 1e-3).all())

    def _ik_within_limits(
        self, goal_base: np.ndarray, qpos: np.ndarray, restarts: int = IK_RESTARTS
    ) -> Iterator[np.ndarray]:
        """IK solutions within the joint limits (full joint vectors), collisions not checked: closed-loop IK from
        ``qpos``, then from a fixed, seeded set of start configurations (mplib's own IK restarts from an unseeded
        random state)."""
        idx = self.planner.move_group_joint_indices
        lo, hi = self.planner.joint_limits[idx, 0], self.planner.joint_limits[idx, 1]
        rng = np.random.default_rng(0)
        for k in range(restarts + 1):
            seed_q = qpos.copy()
            if k:
                seed_q[idx] = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
            q = self._ik_near(goal_base, seed_q)
            if q is not None and self._within_limits(q):
                yield q

    def _collisions(self, q: np.ndarray) -> list[str]:
        """The colliding pairs (robot link - obstacle or link) of the full joint vector ``q``, sorted."""
        self.planner.planning_world.set_qpos_all(q[self.planner.move_group_joint_indices])
        return sorted(
            {
                f"{r.link_name1}-{r.object_name2 if r.collision_type == 'normal_object' else r.link_name2}"
                for r in self.planner.planning_world.collide_full()
            }
            | set(self._carried_collisions(q))
        )

    def _ik_solutions(
        self, goal_base: np.ndarray, qpos: np.ndarray, restarts: int = IK_RESTARTS
    ) -> Iterator[np.ndarray]:
        """The collision-free ``_ik_within_limits``."""
        for q in self._ik_within_limits(goal_base, qpos, restarts):
            if not self._in_collision(q[self.planner.move_group_joint_indices]):
                yield q

    def _unreachable(self, goal_base: np.ndarray, qpos: np.ndarray) -> str:
        """Why no collision-free IK solution reaches the goal, "" where one does (``_ik_within_limits`` with
        ``REACH_RESTARTS``, stopping at the first clear one): none within the joint limits (reach), or what the
        first solution within them collides with (the obstacle in the way), so that failures can be counted by
        cause."""
        first = None
        for q in self._ik_within_limits(goal_base, qpos, REACH_RESTARTS):
            if not self._in_collision(q[self.planner.move_group_joint_indices]):
                return ""
            first = q if first is None else first
        if first is None:
            return "IK: no solution within the joint limits reaches the pose"
        return f"IK: no collision-free solution reaches the pose (in the way: {', '.join(self._collisions(first)[:3])})"

    def _free_path_goals(
        self, goal_base: np.ndarray, qpos: np.ndarray, accept: Callable[[np.ndarray], bool] = lambda q: True
    ) -> list[np.ndarray]:
        """The arm configurations a free (RRT-Connect) path is planned to, best first: the distinct
        ``_ik_solutions`` that ``accept`` takes (of ``REACH_RESTARTS`` where ``IK_RESTARTS`` give none), those with
        ``GOAL_MARGIN`` of range left on every joint first, then the nearest to ``qpos``. mplib's own goal takes a
        random IK branch (TurnTap's approach ended with the base turned by 6.1 rad and the wrist at its limit, with
        no range left for the straight turns after it), so the same episode ended in different configurations from
        run to run."""
        idx = self.planner.move_group_joint_indices
        lo, hi = self.planner.joint_limits[idx, 0], self.planner.joint_limits[idx, 1]
        goals: list[np.ndarray] = []
        for restarts in (IK_RESTARTS, REACH_RESTARTS):
            for q in self._ik_solutions(goal_base, qpos, restarts):
                if all(np.abs(q[idx] - g).max() > 1e-2 for g in goals) and accept(q[idx]):
                    goals.append(q[idx])
            if goals:
                break

        def key(q: np.ndarray) -> tuple[float, float]:
            margin = float(np.minimum(q - lo, hi - q).min())
            return -min(margin, GOAL_MARGIN), float(np.abs(q - qpos[idx]).sum())

        return sorted(goals, key=key)

    def _finish_on_target(self, path: np.ndarray, qpos: np.ndarray, goal_base: np.ndarray) -> np.ndarray | None:
        """mplib's screw path stops up to a centimetre short of the goal: refine its last configuration with
        closed-loop IK and append it. None when that does not reach the goal."""
        full = qpos.copy()
        full[: path.shape[1]] = path[-1]
        refined = self._ik_near(goal_base, full, tol=2e-3)
        if refined is None:
            return None
        end = refined[: path.shape[1]]
        jump = np.abs(end - path[-1]).max()
        if jump > MAX_JOINT_STEP:  # IK landed on another branch (e.g. the last joint wrapped by 2 pi)
            return None
        return path if jump < 1e-4 else np.vstack([path, end])

    def _unwound(self, path: np.ndarray, qpos: np.ndarray) -> np.ndarray:
        """An RRT path whose end winds full-turn joints (range 4 pi) past +-pi (mplib's IK picks the goal's branch at
        random) replanned to the same pose with those joints a turn back, all of them or, where that plan fails,
        as many as can be (at most ``UNWIND_TRIES`` plans), when such a plan exists: the wound wrist has no range
        left for the straight turns that follow (TurnTap's wrist ended at -6.21 rad, its limit -6.28)."""
        idx = self.planner.move_group_joint_indices
        lo, hi = self.planner.joint_limits[idx, 0], self.planner.joint_limits[idx, 1]
        end = path[-1]
        wound = np.flatnonzero(((hi - lo) > 3 * np.pi) & (np.abs(end) > np.pi))
        subsets = [s for r in range(len(wound), 0, -1) for s in itertools.combinations(wound, r)]
        for subset in subsets[:UNWIND_TRIES]:
            goal = end.copy()
            goal[list(subset)] -= np.sign(goal[list(subset)]) * 2 * np.pi
            unwound = self._free_path_to(goal, qpos)
            if unwound is not None:
                return unwound
        return path

    def _joint_line(self, end: np.ndarray, qpos: np.ndarray, step: float = 0.02) -> np.ndarray | None:
        """The straight joint-space path from ``qpos`` to the arm configuration ``end``, collision-checked every
        ``step`` rad of the joint that moves most and time-parameterised; None where it collides. Where it is
        clear it is the shortest move in joint space, and it does not depend on a search's time limit as an RRT
        path does."""
        idx = self.planner.move_group_joint_indices
        start = qpos[idx]
        n = max(2, int(np.ceil(np.abs(end - start).max() / step)))
        path = [start + (end - start) * i / n for i in range(n + 1)]
        if any(self._in_collision(q) for q in path[1:]):
            return None
        _, positions, _, _, _ = self.planner.TOPP(np.vstack(path), self.control_dt)
        return positions

    def _line_follows(self, end: np.ndarray, qpos: np.ndarray, then_base: np.ndarray) -> bool:
        """Whether a straight TCP line to ``then_base`` from the arm configuration ``end`` stays within the joint
        limits without a jump (``_plan_linear`` without collision checking, as the line that follows is planned)."""
        full = qpos.copy()
        full[: len(end)] = end
        return self._plan_linear(full, then_base, collision=False).success

    def _free_path_to(self, end: np.ndarray, qpos: np.ndarray) -> np.ndarray | None:
        """An RRT-Connect path from ``qpos`` to the arm configuration ``end``, None when none is found in time or it
        jumps."""
        _seeded_ompl()
        with _native_stdout_silenced():  # OMPL prints every invalid start state to stdout, breaking --json
            res = self.planner.plan_qpos_to_qpos(
                [end], qpos.copy(), time_step=self.control_dt, planning_time=self.rrt_time_limit
            )
        return res["position"] if res["status"] == "Success" and self._path_ok(res["position"], qpos) else None

    def _plan_linear(
        self, qpos: np.ndarray, goal_base: np.ndarray, max_joint_step: float = 0.15, collision: bool = True
    ) -> PlanResult:
        # ``max_joint_step`` is per IK sample (a centimetre apart), before time parameterisation
        """A straight TCP line (position lerp, rotation slerp) solved by IK every centimetre / 3 degrees,
        checked for joint jumps and (``collision``) collisions, then time-parameterised."""
        start = self._ee_pose(qpos)
        dist = float(np.linalg.norm(goal_base[:3] - start[:3]))
        dot = float(np.clip(abs(np.dot(start[3:], goal_base[3:])), 0.0, 1.0))
        angle = 2 * np.arccos(dot)
        n = max(2, int(np.ceil(dist / 0.01)), int(np.ceil(angle / 0.05)))
        q1 = goal_base[3:] if np.dot(start[3:], goal_base[3:]) >= 0 else -goal_base[3:]
        idx = self.planner.move_group_joint_indices
        path, q = [qpos[idx].copy()], qpos.copy()
        for i in range(1, n + 1):
            t = i / n
            if angle > 1e-6:
                w0, w1 = np.sin((1 - t) * angle / 2), np.sin(t * angle / 2)
                quat = (w0 * start[3:] + w1 * q1) / np.sin(angle / 2)
            else:
                quat = start[3:]
            pose = np.hstack([(1 - t) * start[:3] + t * goal_base[:3], quat / np.linalg.norm(quat)])
            nxt = self._ik_near(pose, q)
            if nxt is None:
                return PlanResult(False, reason=f"linear: no IK solution {t:.0%} along the line")
            if not self._within_limits(nxt):  # the same pose with the joints held within their limits, if any
                nxt = self._ik_near(pose, q, clamp=True)
                if nxt is None or not self._within_limits(nxt):
                    return PlanResult(False, reason=f"linear: a joint limit {t:.0%} along the line")
            if np.abs(nxt[idx] - q[idx]).max() > max_joint_step:
                return PlanResult(False, reason=f"linear: joint jump {t:.0%} along the line (singularity)")
            if collision and self._in_collision(nxt[idx]):
                pairs = ", ".join(self._collisions(nxt)[:3])
                return PlanResult(False, reason=f"linear: collision {t:.0%} along the line ({pairs})")
            q = nxt
            path.append(q[idx].copy())
        _, positions, _, _, _ = self.planner.TOPP(np.vstack(path), self.control_dt)
        return PlanResult(True, positions, "", "linear")

    def _line_after_self_motion(self, qpos: np.ndarray, goal_base: np.ndarray, check: list[str]) -> PlanResult:
        """A straight TCP line to the goal from another arm configuration at the TCP's present pose, reached by a
        self-motion: the elbow walks round the arm's null space (one way, then the other) in steps of
        ``SELF_MOTION_STEP`` rad, each brought back onto the pose by closed-loop IK, with the TCP (and what the
        gripper holds) held. The walk is checked against the obstacles ``check`` as well, but for the pairs that
        collide where it starts (the fingers round a held handle: the hand stays where it is); every
        ``SELF_MOTION_LINE_EVERY`` steps the line is tried from where it has got. The demo's straight descent with a
        tray, repeated from a live grasp, met the arm itself (link2 against link6) in the configuration it started
        from, not in another."""
        idx = self.planner.move_group_joint_indices
        model, link = self.planner.pinocchio_model, self.planner.move_group_link_id
        pose = self._ee_pose(qpos)
        self._set_enabled(check, True)  # for the walk; the line is planned without them
        touching = set(self._collisions(qpos))
        reasons = []
        for direction in (1.0, -1.0):
            q, path, heading = qpos.copy(), [qpos[idx].copy()], None
            for k in range(1, SELF_MOTION_STEPS + 1):
                model.compute_forward_kinematics(q)
                null = np.linalg.svd(model.compute_single_link_jacobian(q, link)[:, idx])[2][-1]
                heading = direction * null if heading is None else np.sign(np.dot(null, heading)) * null
                seed = q.copy()
                seed[idx] += SELF_MOTION_STEP * heading
                nxt = self._ik_near(pose, seed)
                if (
                    nxt is None
                    or not self._within_limits(nxt)
                    or np.abs(nxt[idx] - q[idx]).max() > 2 * SELF_MOTION_STEP
                ):
                    reasons.append(f"the IK leaves the pose or the joint limits {k * SELF_MOTION_STEP:.2f} rad round")
                    break
                colliding = sorted(set(self._collisions(nxt)) - touching)
                if colliding:
                    reasons.append(
                        f"the arm collides {k * SELF_MOTION_STEP:.2f} rad round ({', '.join(colliding[:3])})"
                    )
                    break
                q = nxt
                path.append(q[idx].copy())
                if k % SELF_MOTION_LINE_EVERY == 0:
                    self._set_enabled(check, False)
                    line = self._plan_linear(q, goal_base)
                    if line.success:
                        _, motion, _, _, _ = self.planner.TOPP(np.vstack(path), self.control_dt)
                        return PlanResult(True, np.vstack([motion, line.path]), "", "self_motion+linear")
                    self._set_enabled(check, True)
            else:
                reasons.append(f"no line from {SELF_MOTION_STEPS * SELF_MOTION_STEP:.1f} rad round")
        self._set_enabled(check, False)
        return PlanResult(False, reason=f"self-motion: {'; '.join(reasons)}")

    def plan(
        self,
        qpos: np.ndarray,
        target: sapien.Pose | np.ndarray,
        collision: bool = True,
        linear: bool = False,
        ignore: tuple[str, ...] = (),
        self_motion: bool = False,
        carried: tuple[str, ...] = (),
        then: sapien.Pose | None = None,
        straight_first: bool = False,
    ) -> PlanResult:
        """Plans from the full joint vector ``qpos`` (arm + fingers) to the world-frame TCP ``target``.

        ``linear=True`` moves the TCP on a straight line (RLBench's ``linear``), or on the screw motion where
        the line meets a singularity, never on a free path; otherwise a screw motion, then a straight joint-space
        path to one of the goal configurations (``_free_path_goals``), then RRT-Connect.
        ``collision=False`` plans against the robot itself only (RLBench's ``ignore_collisions``);
        ``ignore`` names objects to leave out (e.g. the object about to be grasped; ``_named``).
        ``self_motion``: where a linear move's line and screw fail, the line from another arm configuration at the
        start pose, reached first by moving the elbow round with the TCP held (``_line_after_self_motion``;
        checked against the obstacles but ``ignore`` even without ``collision``).
        ``carried``: held objects, left out as obstacles but moved with the TCP as they sit in the gripper at
        ``qpos`` and checked against the other obstacles along every collision-checked path (``_carry``; mplib's
        attached objects are checked against point clouds only).
        ``then``: a world-frame TCP pose the arm goes on to by a straight line without collision checking (a mug slid
        onto a spoke): the plan ends only in a configuration from which that line stays within the joint limits
        (``_line_follows``), where the configuration a plan would otherwise end in is one of many.
        ``straight_first``: a collision-checked motion that is not ``linear`` tries the straight TCP line before the
        screw motion, whose path curves wherever the hand turns on the way (a rope's end dragged across the table).
        """
        pose = as_pose(target)
        goal = np.hstack([pose.p, pose.q])
        qpos = np.asarray(qpos, dtype=np.float64).copy()
        disabled = list(self._boxes) if not collision else self._named(ignore + carried)
        self._set_enabled(disabled, False)
        self._qpos = qpos
        try:
            self._carried = self._carry(carried, qpos) if collision else ()
            # IK first: it is bounded (a fixed number of restarts), while mplib's screw loop can wander for
            # tens of thousands of steps toward an unreachable goal and still report success
            goal_base = self.planner.transform_goal_to_wrt_base(goal)
            unreachable = self._unreachable(goal_base, qpos)
            if unreachable:
                return PlanResult(False, reason=unreachable)
            then_base = None if then is None else self.planner.transform_goal_to_wrt_base(np.hstack([then.p, then.q]))

            def follows(end: np.ndarray) -> bool:
                return then_base is None or self._line_follows(end, qpos, then_base)

            if straight_first and collision and not linear:  # falls back on every other path
                first = self._plan_linear(qpos, goal_base)
                if first.success and follows(first.path[-1]):
                    return first
            line = self._plan_linear(qpos, goal_base) if linear else None
            if line is not None and line.success and follows(line.path[-1]):
                return line
            res = self.planner.plan_screw(goal, qpos.copy(), time_step=self.control_dt)
            path = self._finish_on_target(res["position"], qpos, goal_base) if res["status"] == "Success" else None
            if path is not None and self._path_ok(path, qpos) and follows(path[-1]):
                return PlanResult(True, path, "", "screw")
            screw_reason = res["status"] if res["status"] != "Success" else "ended off target, jumped or collided"
            if line is not None:  # a linear move may fall back on the screw motion, never on a free path
                if self_motion:
                    check = [n for n in disabled if n not in self._named(ignore + carried)]
                    after = self._line_after_self_motion(qpos, goal_base, check)
                    if after.success:
                        return after
                    return PlanResult(False, reason=f"{line.reason}; screw: {screw_reason}; {after.reason}")
                return PlanResult(False, reason=f"{line.reason}; screw: {screw_reason}")
            ends = self._free_path_goals(goal_base, qpos, follows)[:FREE_PATH_TRIES]
            if then_base is not None and not ends:
                return PlanResult(False, reason=f"screw: {screw_reason}; no goal configuration the line follows from")
            for end in ends:
                path = self._joint_line(end, qpos)
                if path is not None:
                    return PlanResult(True, path, "", "joint_line")
            for end in ends:
                path = self._free_path_to(end, qpos)
                if path is not None:
                    return PlanResult(True, path, "", "rrt_connect")
            _seeded_ompl()
            with _native_stdout_silenced():  # mplib's own goal, where none of those could be reached
                res = self.planner.plan_qpos_to_pose(
                    goal, qpos.copy(), time_step=self.control_dt, planning_time=self.rrt_time_limit, wrt_world=True
                )
            if res["status"] == "Success" and self._path_ok(res["position"], qpos):
                path = self._unwound(res["position"], qpos)
                if follows(path[-1]):
                    return PlanResult(True, path, "", "rrt_connect")
                rrt_reason = "ends where the line that follows cannot be made"
            else:
                rrt_reason = res["status"] if res["status"] != "Success" else "joint jump or collision in the path"
            return PlanResult(False, reason=f"screw: {screw_reason}; rrt_connect: {rrt_reason}")
        except RuntimeError as err:  # mplib raises on degenerate goals; a failed plan is a result
            return PlanResult(False, reason=f"planner error: {err}")
        finally:
            self._carried = ()
            self._set_enabled(disabled, True)
