import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.drawer_chest import drawer_center
from manilong_ms.tasks.long_horizon.put_item_in_drawer import CHEST_TOP, CUBE_HALF, TOP_ITEM_XY, drawer_floor
from manilong_ms.tasks.long_horizon.take_item_out_of_drawer import ITEM_IN_DRAWER_Y, TOP_REGION_CENTER, TOP_REGION_HALF
from manilong_ms.tasks.registry import get_task

TASK = "ManiLong-TakeItemOutOfDrawer-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, control_mode="pd_joint_pos", obs_mode="none")
    yield e
    e.close()


def _yaw(q) -> float:
    return 2 * math.atan2(float(q[3]), float(q[0]))


def place_item(env, link, local) -> None:
    """Puts the cube at ``local`` in the frame of ``link`` (a drawer link or the chest), edges aligned with it."""
    u = env.unwrapped
    world = link.pose * Pose.create_from_pq(torch.tensor([local], dtype=torch.float32))
    u.item.set_pose(Pose.create_from_pq(world.p, u.chest.pose.q))
    u.item.set_linear_velocity(torch.zeros(1, 3))
    u.item.set_angular_velocity(torch.zeros(1, 3))


def on_top(x: float, y: float) -> list[float]:
    """A cube resting on the chest top at (x, y) of the chest frame."""
    return [x, y, CHEST_TOP + CUBE_HALF]


def test_task_info():
    info = get_task(TASK).info()
    assert (info.level, info.num_interactions, info.num_variations) == ("LH-1", 6, 3)


def test_reset_puts_the_cube_in_the_chosen_closed_drawer_and_never_succeeds(env):
    u = env.unwrapped
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        k = int(u.variation[0])
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        assert torch.equal(u.drawer_openings(), torch.zeros(1, 3)), "drawers must start closed"
        inside = u.item_in_drawers()[0].tolist()
        assert inside == [i == k for i in range(3)], (seed, k, inside)
        local = (u.drawers[k].pose.inv() * u.item.pose).p[0].numpy()
        floor = drawer_floor(k) - float(drawer_center(k)[2])
        np.testing.assert_allclose(local, [0.0, ITEM_IN_DRAWER_Y, floor + CUBE_HALF], atol=1e-3)
        turn = _yaw(u.item.pose.q[0]) - _yaw(u.chest.pose.q[0])
        assert abs((turn + math.pi) % (2 * math.pi) - math.pi) < 1e-4
        variations.add(k)
    assert variations == {0, 1, 2}, "all three drawers should be sampled"


def test_holding_still_never_succeeds_and_the_cube_stays_in_its_drawer():
    e = gym.make(TASK, control_mode="pd_joint_delta_pos", obs_mode="none")
    try:
        for variation in range(3):
            e.reset(seed=variation, options=dict(variation=variation))
            start = e.unwrapped.item.pose.p.clone()
            for _ in range(50):
                _, _, _, _, info = e.step(torch.zeros(e.action_space.shape))
                assert not info["success"].any()
            assert torch.linalg.norm(e.unwrapped.item.pose.p - start) < 2e-3, "the cube must rest in its drawer"
            assert bool(e.unwrapped.item_in_drawers()[0, variation])
    finally:
        e.close()


def test_success_is_the_cube_on_top_of_the_chest(env):
    u = env.unwrapped
    env.reset(seed=2, options=dict(variation=1))
    assert not u.evaluate()["success"].any(), "still in the drawer"
    place_item(env, u.chest, on_top(*TOP_ITEM_XY))
    assert u.evaluate()["success"].all(), "the cube where the solver puts it"
    hold = torch.cat([u.agent.robot.get_qpos()[0, :7], torch.ones(1)])
    for _ in range(10):
        _, _, _, _, info = env.step(hold)
    assert info["success"].all(), "a cube resting on the top stays a success"
    place_item(env, u.chest, on_top(TOP_REGION_CENTER[0], TOP_REGION_CENTER[1]))
    assert u.evaluate()["success"].all(), "the middle of the top"

    cx, cy = TOP_REGION_CENTER[:2]
    hx, hy = TOP_REGION_HALF[:2]
    for x, y in ((cx + hx + CUBE_HALF + 0.05, cy), (cx - hx - CUBE_HALF - 0.05, cy), (cx, cy + hy + CUBE_HALF + 0.05)):
        place_item(env, u.chest, on_top(x, y))
        assert not u.evaluate()["success"].any(), f"5 cm beside the top region ({x:.2f}, {y:.2f})"
    place_item(env, u.chest, [cx, cy, CHEST_TOP + 2 * TOP_REGION_HALF[2] + 2 * CUBE_HALF + 0.05])
    assert not u.evaluate()["success"].any(), "high above the top region"
    place_item(env, u.chest, [0.0, 0.5, CUBE_HALF])
    assert not u.evaluate()["success"].any(), "on the table in front of the chest"

    # back in the top drawer, right under the chest's top plate
    k = 2
    floor = drawer_floor(k) - float(drawer_center(k)[2])
    place_item(env, u.drawers[k], [0.0, 0.0, floor + CUBE_HALF])
    assert not u.evaluate()["success"].any(), "inside the top drawer is not on top of the chest"
    place_item(env, u.drawers[k], [0.0, 0.0, floor + 3 * CUBE_HALF + 0.03])
    assert not u.evaluate()["success"].any(), "nor is a cube high up inside the top drawer"
