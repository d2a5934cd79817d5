"""The xArm7 arm with a parallel-jaw gripper (the Franka hand that ships in the mani-skill wheel)."""

from __future__ import annotations

from copy import deepcopy

import numpy as np
import sapien
import torch
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDEEPosControllerConfig,
    PDEEPoseControllerConfig,
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
    deepcopy_dict,
)
from mani_skill.agents.registration import register_agent
from mani_skill.utils import common, sapien_utils
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.link import Link

from manilong_ms.agents.xarm7_urdf import xarm7_urdf

ARM_JOINTS = [f"joint{i}" for i in range(1, 8)]
GRIPPER_JOINTS = ["left_finger_joint", "right_finger_joint"]
GRIPPER_OPEN = 0.04  # per finger, metres
REST_QPOS = np.array([0.0, -0.35, 0.0, 0.75, 0.0, 1.1, 0.0, GRIPPER_OPEN, GRIPPER_OPEN])


SELF_FILTERED_LINKS = ("link6", "link7", "hand")
"""Links in contact by design that PhysX does not filter (not parent and child)."""
SELF_COLLISION_BIT = 29


@register_agent()
class XArm7(BaseAgent):
    """xArm7 + parallel gripper. Action layout in every controller: the arm's values (7 joints for ``pd_joint_*``,
    a TCP pose for ``pd_ee_pose`` / ``pd_ee_delta_pose``, a TCP translation for ``pd_ee_delta_pos``), then 1
    gripper value in [-1, 1] (1: fingers at 0.04 m, open; -1: target -0.01 m, closed: the negative target keeps
    force on thin objects)."""

    uid = "xarm7"
    urdf_config = dict(
        _materials=dict(gripper=dict(static_friction=2.0, dynamic_friction=2.0, restitution=0.0)),
        link=dict(
            left_finger=dict(material="gripper", patch_radius=0.1, min_patch_radius=0.1),
            right_finger=dict(material="gripper", patch_radius=0.1, min_patch_radius=0.1),
        ),
    )
    keyframes = dict(rest=Keyframe(qpos=REST_QPOS, pose=sapien.Pose()))
    arm_joint_names = ARM_JOINTS
    gripper_joint_names = GRIPPER_JOINTS
    ee_link_name = "tcp"
    arm_stiffness = 1e3
    arm_damping = 1e2
    arm_force_limit = 100
    gripper_stiffness = 1e3
    gripper_damping = 1e2
    gripper_force_limit = 100

    @property
    def urdf_path(self) -> str:
        return str(xarm7_urdf())

    @property
    def _controller_configs(self):
        arm_kw = dict(stiffness=self.arm_stiffness, damping=self.arm_damping, force_limit=self.arm_force_limit)
        ee_kw = dict(arm_kw, joint_names=self.arm_joint_names, ee_link=self.ee_link_name, urdf_path=self.urdf_path)
        arm = dict(
            pd_joint_pos=PDJointPosControllerConfig(
                self.arm_joint_names, lower=None, upper=None, normalize_action=False, **arm_kw
            ),
            pd_joint_delta_pos=PDJointPosControllerConfig(
                self.arm_joint_names, lower=-0.1, upper=0.1, use_delta=True, **arm_kw
            ),
            pd_ee_pose=PDEEPoseControllerConfig(
                pos_lower=-2.0, pos_upper=2.0, use_delta=False, normalize_action=False, **ee_kw
            ),
            pd_ee_delta_pose=PDEEPoseControllerConfig(
                pos_lower=-0.1, pos_upper=0.1, rot_lower=-0.1, rot_upper=0.1, **ee_kw
            ),
            pd_ee_delta_pos=PDEEPosControllerConfig(pos_lower=-0.1, pos_upper=0.1, **ee_kw),
        )
        gripper = PDJointPosMimicControllerConfig(
            self.gripper_joint_names,
            lower=-0.01,
            upper=GRIPPER_OPEN,
            stiffness=self.gripper_stiffness,
            damping=self.gripper_damping,
            force_limit=self.gripper_force_limit,
            mimic={"right_finger_joint": {"joint": "left_finger_joint"}},
        )
        return deepcopy_dict({name: dict(arm=cfg, gripper=deepcopy(gripper)) for name, cfg in arm.items()})

    def _after_loading_articulation(self):
        # the hand's collision mesh overlaps link7's and touches link6's; PhysX filters only a link's direct parent,
        # and the hand hangs from link7 through the shapeless link_eef, so that pair was in permanent contact (an
        # impulse of about 360 N s every step). Shapes sharing a group-2 bit never collide (ManiSkill's xArm6 does
        # the same for its gripper)
        for name in SELF_FILTERED_LINKS:
            self.robot.links_map[name].set_collision_group_bit(group=2, bit_idx=SELF_COLLISION_BIT, bit=1)

    def _after_init(self):
        links = self.robot.get_links()
        self.finger1_link = sapien_utils.get_obj_by_name(links, "left_finger")
        self.finger2_link = sapien_utils.get_obj_by_name(links, "right_finger")
        self.tcp = sapien_utils.get_obj_by_name(links, self.ee_link_name)

    def grasped(self, objects: list[Actor | Link], min_force: float = 0.5, max_angle: float = 85) -> torch.Tensor:
        """(num_envs, len(objects)): where both fingers push on the object with at least ``min_force``
        newtons, roughly inwards. On CPU the scene's contacts are read once for all objects."""
        if self.scene.gpu_sim_enabled:
            pairs = [
                (
                    self.scene.get_pairwise_contact_forces(self.finger1_link, o),
                    self.scene.get_pairwise_contact_forces(self.finger2_link, o),
                )
                for o in objects
            ]
        else:
            pairs = self._cpu_finger_forces(objects)
        l_dir = self.finger1_link.pose.to_transformation_matrix()[..., :3, 1]
        r_dir = -self.finger2_link.pose.to_transformation_matrix()[..., :3, 1]
        out = []
        for l_force, r_force in pairs:
            l_ok = (torch.linalg.norm(l_force, axis=1) >= min_force) & (
                torch.rad2deg(common.compute_angle_between(l_dir, l_force)) <= max_angle
            )
            r_ok = (torch.linalg.norm(r_force, axis=1) >= min_force) & (
                torch.rad2deg(common.compute_angle_between(r_dir, r_force)) <= max_angle
            )
            out.append(l_ok & r_ok)
        return torch.stack(out, -1) if out else torch.zeros(self.scene.num_envs, 0, dtype=torch.bool)

    def _cpu_finger_forces(self, objects: list) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Contact forces on each object from each finger, from one pass over the scene's contacts (the
        per-pair query walks every contact again for every pair)."""
        fingers = [self.finger1_link._bodies[0].entity, self.finger2_link._bodies[0].entity]
        index = {o._bodies[0].entity: i for i, o in enumerate(objects)}
        impulse = np.zeros((2, len(objects), 3))
        for contact in self.scene.px.get_contacts():
            a, b = contact.bodies[0].entity, contact.bodies[1].entity
            for f, finger in enumerate(fingers):
                if a is finger and b in index:  # the impulse acts on the first body (ManiSkill's convention)
                    sign, k = 1.0, index[b]
                elif b is finger and a in index:
                    sign, k = -1.0, index[a]
                else:
                    continue
                impulse[f, k] += sign * np.sum([pt.impulse for pt in contact.points], axis=0)
        forces = torch.as_tensor(impulse / self.scene.px.timestep, dtype=torch.float32)
        return [(forces[0, k][None], forces[1, k][None]) for k in range(len(objects))]

    def is_grasping(self, object: Actor | Link, min_force: float = 0.5, max_angle: float = 85) -> torch.Tensor:
        """True where both fingers push on ``object`` with at least ``min_force`` newtons, roughly inwards."""
        return self.grasped([object], min_force, max_angle)[:, 0]

    def is_static(self, threshold: float = 0.2) -> torch.Tensor:
        return torch.max(torch.abs(self.robot.get_qvel()[..., :-2]), 1)[0] <= threshold

    @property
    def gripper_opening(self) -> torch.Tensor:
        """Distance between the fingers in metres, (num_envs,)."""
        return self.robot.get_qpos()[..., -2:].sum(-1)

    @property
    def tcp_pose(self):
        return self.tcp.pose
