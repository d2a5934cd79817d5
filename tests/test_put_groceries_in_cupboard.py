import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.agents.xarm7 import GRIPPER_OPEN, REST_QPOS
from manilong_ms.assets.groceries import GROCERIES
from manilong_ms.tasks.sampling import yaw_of
from manilong_ms.tasks.short_horizon.put_groceries_in_cupboard import (
    CRACKERS_MIN_DIST,
    CUPBOARD,
    CUPBOARD_XY,
    CUPBOARD_XY_RANGE,
    CUPBOARD_YAW_RANGE,
    DROP,
    GRASP_DEPTH,
    ITEM_MIN_DIST,
    SPAWN_HIGH,
    SPAWN_LOW,
    insertion_line,
    item_corners,
    transit_height,
)

TASK = "ManiLong-PutGroceriesInCupboard-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_the_layout_stays_in_its_ranges_and_the_chosen_grocery_has_a_clear_grasp(env):
    u = env.unwrapped
    chosen = set()
    for seed in range(20):
        env.reset(seed=seed)
        cupboard = u.cupboard.pose
        assert (cupboard.p[0, :2] - torch.tensor(CUPBOARD_XY)).abs().le(torch.tensor(CUPBOARD_XY_RANGE) + 1e-6).all()
        assert abs(yaw_of(cupboard.q[0].tolist())) <= CUPBOARD_YAW_RANGE + 1e-6
        p = torch.stack([a.pose.p[0] for a in u.items])
        assert (p[:, :2] >= torch.tensor(SPAWN_LOW) - 1e-6).all() and (
            p[:, :2] <= torch.tensor(SPAWN_HIGH) + 1e-6
        ).all()
        torch.testing.assert_close(p[:, 2], torch.tensor([g.half_size[2] for g in GROCERIES]))  # standing upright
        gaps = torch.cdist(p[:, :2], p[:, :2]) + torch.eye(len(GROCERIES))
        assert gaps[0].min() >= CRACKERS_MIN_DIST - 1e-6 and gaps[1:, 1:].min() >= ITEM_MIN_DIST - 1e-6
        xy, yaw = p[None, :, :2], torch.tensor([[yaw_of(a.pose.q[0].tolist()) for a in u.items]])
        k = u.variation[:1]
        assert u.clear_grasps(k, xy, yaw, torch.tensor([yaw_of(cupboard.q[0].tolist())]))[1].any()
        assert u.within_reach(k, xy).all()
        assert u.task_state()["name"] == GROCERIES[int(k)].name
        chosen.add(int(k))
    assert len(chosen) > 4, "the variation should choose among the groceries"


def test_every_grocery_fits_the_gripper_and_the_bottom_shelf():
    headroom = CUPBOARD.middle_shelf - CUPBOARD.bottom_shelf
    for g in GROCERIES:
        assert g.size[1] <= 2 * GRIPPER_OPEN - 0.01, f"{g.name}: grasped across {g.size[1]} m"
        assert 0.1 <= g.mass <= 0.4
        assert max(g.size) <= headroom, f"{g.name} cannot stand on the bottom shelf"
        # carried lying in the hand (its x axis vertical) it clears both shelves
        assert g.size[0] + DROP <= headroom - 0.02
    # carried at its transit height, or into the bottom shelf, an item clears every other one on the table
    for k, g in enumerate(GROCERIES):
        tallest_other = max(o.size[2] for i, o in enumerate(GROCERIES) if i != k)
        assert transit_height(k) - (g.size[2] - GRASP_DEPTH) > tallest_other
        assert CUPBOARD.bottom_shelf + DROP > tallest_other


def test_the_arm_reaches_into_the_bottom_shelf_at_the_cupboards_extreme_placements(env):
    """Both ends of every grocery's straight insertion (held as grasped) are reachable at the corners of the
    cupboard's range of positions and yaws, and the insertion is pitched down by at most 16 degrees."""
    env.reset(seed=0)
    planner = MotionPlanner.for_env(env)
    planner.set_obstacles([])
    for k, g in enumerate(GROCERIES):
        in_hand = item_corners(k) * [1, 1, -1] + [0.0, 0.0, g.half_size[2] - GRASP_DEPTH]  # top-down, TCP frame
        lines = [insertion_line(in_hand, transit_height(k), flip) for flip in (False, True)]
        pitch = math.degrees(math.asin(-lines[0][1].to_transformation_matrix()[2, 2]))
        assert 0.0 <= pitch <= 16.01, f"{g.name}: pitched down {pitch:.1f} degrees"
        for sx, sy, sa in itertools.product((-1, 1), repeat=3):
            center = np.add(CUPBOARD_XY, np.multiply([sx, sy], CUPBOARD_XY_RANGE))
            turn = sa * CUPBOARD_YAW_RANGE
            cupboard = sapien.Pose([*center, 0.0], [math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2)])
            for end in (0, 1):
                poses = [cupboard * line[end] for line in lines]
                assert planner.reachable(poses, REST_QPOS), f"{g.name}: cupboard at {center}, yaw {turn:.2f}"
