import gymnasium as gym
import numpy as np
import pytest
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.agents.xarm7 import REST_QPOS
from manilong_ms.agents.xarm7_urdf import ARM_LINKS, xarm7_urdf


def test_urdf_is_generated_with_hulls_and_relative_meshes():
    urdf = xarm7_urdf()
    assert urdf.with_suffix(".srdf").exists()
    text = urdf.read_text()
    assert 'name="tcp"' in text and "left_finger_joint" in text
    assert 'filename="/' not in text, "mesh paths must be relative for mplib"
    for link in ARM_LINKS:
        assert (urdf.parent / f"meshes/collision/{link}.obj.convex.stl").exists()


@pytest.fixture(scope="module")
def env():
    e = gym.make("ManiLong-StackBlocks-v1", obs_mode="state_dict", control_mode="pd_joint_delta_pos")
    yield e
    e.close()


def test_zero_actions_keep_the_arm_still(env):
    env.reset(seed=0)
    robot = env.unwrapped.agent.robot
    q0 = robot.get_qpos()[0, :7].clone()
    assert torch.allclose(q0, torch.tensor(REST_QPOS[:7], dtype=torch.float32), atol=1e-4)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[-1] = 1.0  # keep the gripper open
    for _ in range(200):
        env.step(action)
    drift = (robot.get_qpos()[0, :7] - q0).abs().max().item()
    assert drift < 1e-3, f"arm drifted {drift} rad in 200 zero-action steps"


def test_the_robot_is_never_in_contact_with_itself(env):
    """The hand hangs from link7 through a shapeless link, so PhysX does not filter that pair: without the
    collision-group filter they push on each other every step. (Closed on nothing, the fingers touch each other:
    that contact is real.)"""
    env.reset(seed=0)
    u = env.unwrapped
    robot_links = {link.name for link in u.agent.robot.get_links()}
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[:7] = [0.0, 0.05, 0.0, 0.05, 0.0, -0.05, 0.1]  # the wrist moving, fingers open then closing
    pairs = set()
    for step in range(20):
        action[-1] = 1.0 if step < 10 else -1.0
        env.step(action)
        for contact in u.scene.get_contacts():
            names = {body.entity.name for body in contact.bodies}
            if names <= robot_links and names != {"left_finger", "right_finger"}:
                pairs.add(tuple(sorted(names)))
    assert not pairs, f"robot links in contact with each other: {sorted(pairs)}"


def test_rest_pose_points_the_gripper_down(env):
    env.reset(seed=0)
    agent = env.unwrapped.agent
    rot = agent.tcp.pose.to_transformation_matrix()[0, :3, :3]
    assert rot[2, 2] < -0.99, "TCP z axis (approach) should point down at rest"
    assert agent.tcp.pose.p[0, 2] > 0.15, "TCP should start well above the table"
    assert agent.gripper_opening[0] > 0.075


@pytest.mark.parametrize(
    "mode,dim", [("pd_joint_pos", 8), ("pd_joint_delta_pos", 8), ("pd_ee_pose", 7), ("pd_ee_delta_pose", 7)]
)
def test_controllers_step(mode, dim):
    e = gym.make("ManiLong-StackBlocks-v1", obs_mode="state_dict", control_mode=mode)
    e.reset(seed=0)
    assert e.action_space.shape == (dim,)
    agent = e.unwrapped.agent
    tcp0 = agent.tcp.pose.p[0].clone()
    if mode == "pd_ee_delta_pose":
        down = np.array([0, 0, -0.5, 0, 0, 0, 1.0], dtype=np.float32)  # normalised: 5 cm down per step
        for _ in range(10):
            e.step(down)
        assert agent.tcp.pose.p[0, 2] < tcp0[2] - 0.05, "a downward delta should lower the TCP"
        assert torch.allclose(agent.tcp.pose.p[0, :2], tcp0[:2], atol=0.02), (
            "a vertical delta should not move x, y much"
        )
    else:
        for _ in range(5):
            e.step(e.action_space.sample())
    assert torch.isfinite(agent.robot.get_qpos()).all()
    e.close()


def test_batched_grasp_check_matches_maniskills_contact_query():
    from manilong_ms.agents.planner import MotionPlanner
    from manilong_ms.tasks.long_horizon.stack_blocks import grasp_yaw
    from manilong_ms.tasks.sampling import top_down_grasps
    from manilong_ms.tasks.solver import SolverExecutor

    e = gym.make("ManiLong-StackBlocks-v1", obs_mode="none", control_mode="pd_joint_pos")
    e.reset(seed=0)
    u = e.unwrapped
    assert not u.agent.grasped(u.cubes).any()
    ex = SolverExecutor(e, MotionPlanner.for_env(e))
    cube = u.task_state()["targets"][0]
    yaw = grasp_yaw(cube, u.task_state()["pad"].p)
    ex.move(top_down_grasps([*cube.p[:2], 0.12], yaw))
    ex.move(top_down_grasps(cube.p, yaw), linear=True, collision=False)
    ex.close_gripper()
    for obj in u.cubes:
        ref = [u.scene.get_pairwise_contact_forces(f, obj) for f in (u.agent.finger1_link, u.agent.finger2_link)]
        mine = u.agent._cpu_finger_forces([obj])[0]
        assert all(torch.allclose(r, m, atol=1e-4) for r, m in zip(ref, mine, strict=True)), obj.name
    assert u.agent.grasped(u.cubes)[0].tolist() == [True] + [False] * 7
    assert u.agent.is_grasping(u.targets[0]).all()
    e.close()
