"""Edits of env 0's state that the tasks' near misses make (on the CPU, where env 0 is the only env; the other envs
stay as they are): an articulation's joints set at rest (``set_joints_at_rest``), an object put at rest in a frame
(``put_at_rest``), and an object held by the gripper where the solver holds it (``hold_in_gripper``, a probe of
"nothing grasped")."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.articulation import Articulation
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box, MotionPlanner

HOLD_STEPS = (30, 5)
"""The hold probe's physics steps: closing the fingers on the pinned object, then letting it hang in them."""


def set_joints_at_rest(articulation: Articulation, positions: Mapping[int, float]) -> None:
    """Env 0's ``articulation`` with its dofs at ``positions`` (dof index: position) and all its joints at rest."""
    qpos, qvel = articulation.get_qpos().clone(), articulation.get_qvel().clone()
    for dof, position in positions.items():
        qpos[0, dof] = position
    qvel[0] = 0.0
    articulation.set_qpos(qpos)
    articulation.set_qvel(qvel)


def put_at_rest(actor: Actor, frame, local_p, local_q=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Env 0's ``actor`` at rest at (``local_p``, ``local_q``: wxyz) in the frame of ``frame`` (an actor or a link,
    its env 0 pose)."""
    raw = actor.pose.raw_pose.clone()
    local = Pose.create_from_pq(torch.tensor([list(local_p)]), torch.tensor([list(local_q)])).to(raw.device)
    raw[0] = (frame.pose[0] * local).raw_pose[0]
    actor.set_pose(Pose.create(raw))
    linear, angular = actor.linear_velocity.clone(), actor.angular_velocity.clone()
    linear[0], angular[0] = 0.0, 0.0
    actor.set_linear_velocity(linear)
    actor.set_angular_velocity(angular)


def hold_in_gripper(
    env,
    grasps: Iterable[sapien.Pose],
    put_back: Callable[[], None],
    ignore: Callable[[Box], bool],
    what: str,
    steps: tuple[int, int] = HOLD_STEPS,
) -> None:
    """Env 0's arm put by inverse kinematics at the first of the TCP ``grasps`` (world poses, tried in order) that
    has a solution clear of the env's planning obstacles but those ``ignore`` picks (the held object's), at rest,
    with the fingers' drives closed; then ``steps[0]`` physics steps with the object pinned in place
    (``put_back()``, which puts it at rest where the probe stands it: between the open fingers) while the fingers
    close on it, and ``steps[1]`` steps letting it hang in them. The caller sets the scene (doors, the object)
    first; ``what`` names the grasp in the error when no grasp has an IK solution."""
    planner = MotionPlanner.for_env(env)
    planner.set_obstacles([box for box in env.planning_obstacles() if not ignore(box)])
    qpos = env.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)
    status = "no grasp"
    for pose in grasps:
        goal = planner.planner.transform_goal_to_wrt_base(np.hstack([pose.p, pose.q]))  # IK is base-frame
        status, solutions = planner.planner.IK(goal, qpos, n_init_qpos=40)
        if status == "Success":
            break
    else:
        raise RuntimeError(f"no IK solution for {what}: {status}")
    q = env.agent.robot.get_qpos().clone()
    q[0, :7] = torch.as_tensor(solutions[0][:7], dtype=q.dtype)
    env.agent.robot.set_qpos(q)
    env.agent.robot.set_qvel(torch.zeros_like(q))
    closed = q.clone()
    closed[0, 7:] = 0.0
    env.agent.robot.set_joint_drive_targets(closed, env.agent.robot.active_joints)  # CPU: joints required
    for _ in range(steps[0]):
        put_back()  # the object waits in place while the fingers close on it
        env.scene.step()
    for _ in range(steps[1]):  # then it hangs in the fingers
        env.scene.step()
