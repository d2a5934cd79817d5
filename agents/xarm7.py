"""The xArm7 arm with a parallel-jaw gripper (the Franka hand that ships in the mani-skill wheel)."""

from __future__ import annotations

from copy import deepcopy

import numpy as np
import sapien
import torch
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDEEPoseControllerConfig,
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
    deepcopy_dict,
)
from mani_skill.agents.registration import register_agent
from mani_skill.utils import common, sapien_utils
from mani_skill.utils.structs.actor import Actor

from manilong_ms.agents.xarm7_urdf import xarm7_urdf

ARM_JOINTS = [f"joint{i}" for i in range(1, 8)]
GRIPPER_JOINTS = ["left_finger_joint", "right_finger_joint"]
GRIPPER_OPEN = 0.04  # per finger, metres
REST_QPOS = np.array([0.0, -0.35, 0.0, 0.75, 0.0, 1.1, 0.0, GRIPPER_OPEN, GRIPPER_OPEN])


@register_agent()
class XArm7(BaseAgent):
    """xArm7 + parallel gripper. Action layout in every controller: 7 arm values, then 1 gripper value in
    [-1, 1] (1: fingers at 0.04 m, open; -1: target -0.01 m, closed: the negative target keeps force on thin
    objects)."""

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

    def _after_init(self):
        links = self.robot.get_links()
        self.finger1_link = sapien_utils.get_obj_by_name(links, "left_finger")
        self.finger2_link = sapien_utils.get_obj_by_name(links, "right_finger")
        self.tcp = sapien_utils.get_obj_by_name(links, self.ee_link_name)

    def is_grasping(self, object: Actor, min_force: float = 0.5, max_angle: float = 85) -> torch.Tensor:
        """True where both fingers push on ``object`` with at least ``min_force`` newtons, roughly inwards."""
        l_force = self.scene.get_pairwise_contact_forces(self.finger1_link, object)
        r_force = self.scene.get_pairwise_contact_forces(self.finger2_link, object)
        l_dir = self.finger1_link.pose.to_transformation_matrix()[..., :3, 1]
        r_dir = -self.finger2_link.pose.to_transformation_matrix()[..., :3, 1]
        l_ok = (torch.linalg.norm(l_force, axis=1) >= min_force) & (
            torch.rad2deg(common.compute_angle_between(l_dir, l_force)) <= max_angle
        )
        r_ok = (torch.linalg.norm(r_force, axis=1) >= min_force) & (
            torch.rad2deg(common.compute_angle_between(r_dir, r_force)) <= max_angle
        )
        return l_ok & r_ok

    def is_static(self, threshold: float = 0.2) -> torch.Tensor:
        return torch.max(torch.abs(self.robot.get_qvel()[..., :-2]), 1)[0] <= threshold

    @property
    def gripper_opening(self) -> torch.Tensor:
        """Distance between the fingers in metres, (num_envs,)."""
        return self.robot.get_qpos()[..., -2:].sum(-1)

    @property
    def tcp_pose(self):
        return self.tcp.pose
