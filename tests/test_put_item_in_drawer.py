import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.drawer_chest import drawer_center, leg_positions
from manilong_ms.tasks.base import ROBOT_BASE, TABLE_CENTER, TABLE_HALF_SIZE
from manilong_ms.tasks.drawer_scene import (
    CHEST_BEARING,
    CHEST_BEARING_RANGE,
    CHEST_DISTANCE,
    CHEST_DISTANCE_RANGE,
    CHEST_TOP,
    CHEST_TURN,
    CHEST_TURN_RANGE,
    CUBE_HALF,
    TOP_ITEM_XY,
    drawer_floor,
)

TASK = "ManiLong-PutItemInDrawer-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, control_mode="pd_joint_pos", obs_mode="none")
    yield e
    e.close()


def _yaw(q) -> float:
    return 2 * math.atan2(float(q[3]), float(q[0]))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def chest_local(env, xyz) -> np.ndarray:
    """The cube's position in the chest frame."""
    u = env.unwrapped
    return (u.chest.pose.inv() * Pose.create_from_pq(torch.tensor([xyz], dtype=torch.float32))).p[0].numpy()


def place_item(env, link, local) -> None:
    """Puts the cube at ``local`` in the frame of ``link`` (a drawer link or the chest), edges aligned with it."""
    u = env.unwrapped
    world = link.pose * Pose.create_from_pq(torch.tensor([local], dtype=torch.float32))
    u.item.set_pose(Pose.create_from_pq(world.p, u.chest.pose.q))
    u.item.set_linear_velocity(torch.zeros(1, 3))
    u.item.set_angular_velocity(torch.zeros(1, 3))


def open_drawer(env, drawer: int, opening: float) -> None:
    u = env.unwrapped
    qpos = torch.zeros(1, 3)
    qpos[0, u.drawer_dofs[drawer]] = opening
    u.chest.set_qpos(qpos)


def on_floor(drawer: int, y: float = 0.05) -> list[float]:
    """A cube resting on the floor of ``drawer``, ``y`` in front of its centre, in the drawer's link frame."""
    return [0.0, y, drawer_floor(drawer) + CUBE_HALF - float(drawer_center(drawer)[2])]


def test_reset_layout_is_in_range_on_the_table_and_never_successful(env):
    u = env.unwrapped
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        assert torch.equal(u.drawer_openings(), torch.zeros(1, 3)), "drawers must start closed"
        xy = u.chest.pose.p[0, :2].numpy() - ROBOT_BASE.p[:2]
        distance, bearing = float(np.linalg.norm(xy)), math.atan2(xy[1], xy[0])
        turn = _wrap(_yaw(u.chest.pose.q[0]) - bearing - math.pi / 2)
        assert abs(distance - CHEST_DISTANCE) <= CHEST_DISTANCE_RANGE + 1e-5
        assert abs(bearing - CHEST_BEARING) <= CHEST_BEARING_RANGE + 1e-5
        assert abs(turn - CHEST_TURN) <= CHEST_TURN_RANGE + 1e-5
        # every leg stands on the table
        yaw, c = _yaw(u.chest.pose.q[0]), u.chest.pose.p[0].numpy()
        for lx, ly in leg_positions():
            leg = c[:2] + [math.cos(yaw) * lx - math.sin(yaw) * ly, math.sin(yaw) * lx + math.cos(yaw) * ly]
            assert np.all(np.abs(leg - TABLE_CENTER[:2]) < np.array(TABLE_HALF_SIZE[:2])), (seed, leg)
        # the cube stands on the chest top at its spot, aligned with the chest
        local = chest_local(env, u.item.pose.p[0].tolist())
        np.testing.assert_allclose(local, [*TOP_ITEM_XY, CHEST_TOP + CUBE_HALF], atol=1e-3)
        assert abs(_wrap(_yaw(u.item.pose.q[0]) - yaw)) < 1e-4
        assert not u.item_in_drawers().any()
        variations.add(int(u.variation[0]))
    assert variations == {0, 1, 2}, "all three drawers should be sampled"


def test_task_state_has_the_cube_and_the_chosen_handle(env):
    u = env.unwrapped
    env.reset(seed=5, options=dict(variation=2))
    state = u.task_state()
    assert state["drawer"] == 2
    np.testing.assert_allclose(state["item"].p, u.item.pose.p[0].numpy(), atol=1e-6)
    handle = chest_local(env, state["handle"].p.tolist())
    assert handle[2] > 0.4 and handle[1] > 0.2, "the top drawer's handle, on the chest front"
