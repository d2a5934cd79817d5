import math

import gymnasium as gym
import numpy as np
import pytest
import sapien

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.safe import (
    DETECTOR_HALF,
    DETECTOR_X,
    FRONT_X,
    MONEY_HALF,
    PLATE,
    ROOF_TOP,
    SAFE_DEPTH,
    SAFE_WIDTH,
    SHELF_TOPS,
    money_sample_points,
    safe_boxes,
)
from manilong_ms.tasks.base import np_pose
from manilong_ms.tasks.sampling import yaw_of
from manilong_ms.tasks.short_horizon.put_money_in_safe import (
    GRASP_TURN,
    MONEY_Y_RANGE,
    MONEY_YAW_RANGE,
    OVERHANG,
    PAD_REACH,
    SAFE_XY,
    SAFE_XY_RANGE,
    SAFE_YAW_RANGE,
)

TASK = "ManiLong-PutMoneyInSafe-v1"
HAND_HALF_LENGTH = 0.104  # the Franka hand reaches this far from the TCP along the fingers' closing axis


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_the_safe_and_the_money_stay_in_their_ranges(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        safe = np_pose(u.safe)
        assert np.all(np.abs(safe.p[:2] - SAFE_XY) <= np.array(SAFE_XY_RANGE) + 1e-6), safe.p
        assert safe.p[2] == pytest.approx(0.0, abs=1e-6) and abs(yaw_of(safe.q)) <= SAFE_YAW_RANGE + 1e-6
        money = safe.inv() * np_pose(u.money)
        turn = yaw_of(money.q)
        assert abs(turn) <= MONEY_YAW_RANGE + 1e-6
        edge = (money * sapien.Pose(p=[-MONEY_HALF[0], 0.0, 0.0])).p
        assert OVERHANG[0] - 1e-6 <= FRONT_X - edge[0] <= OVERHANG[1] + 1e-6, "the near edge sticks out over the roof"
        assert abs(edge[1]) <= MONEY_Y_RANGE + 1e-6
        assert money.p[0] > FRONT_X + 0.005, "the money's centre of mass must stay over the roof"
        assert money.p[2] == pytest.approx(ROOF_TOP + MONEY_HALF[2], abs=1e-5)
        variations.add(int(u.variation[0]))
    assert variations == {0, 1, 2}, "all three shelves should be sampled"


def test_shelves_detectors_and_door_are_where_the_docstring_says():
    assert SHELF_TOPS == pytest.approx((0.139, 0.284, 0.439)) and ROOF_TOP == pytest.approx(0.615)
    boxes = {name: (np.array(half), np.array(center)) for name, half, center in safe_boxes()}
    ceilings = [boxes[name][1][2] - boxes[name][0][2] for name in ("shelf_middle", "shelf_top", "roof")]
    assert np.diff(SHELF_TOPS).tolist() == pytest.approx([0.145, 0.155])
    assert (np.array(ceilings) - SHELF_TOPS).tolist() == pytest.approx([0.135, 0.145, 0.166])
    # the hand, 20.8 cm long across the held stack, clears the table with the money on the bottom shelf
    assert SHELF_TOPS[0] + MONEY_HALF[2] - HAND_HALF_LENGTH > 0.05
    # RLBench's 1 cm detector slab lies on each shelf from 6 mm inside the front to 2 cm short of the back wall
    assert DETECTOR_X - DETECTOR_HALF[0] == pytest.approx(FRONT_X + 0.006, abs=5e-4)
    assert DETECTOR_X + DETECTOR_HALF[0] == pytest.approx(SAFE_DEPTH / 2 - PLATE - 0.02, abs=5e-4)
    assert DETECTOR_HALF[2] == pytest.approx(0.005)
    door_half, door_center = boxes["door"]
    assert door_center[0] + door_half[0] == pytest.approx(FRONT_X), "the door lies flat in the front plane ..."
    assert door_center[1] - door_half[1] >= SAFE_WIDTH / 2 - PLATE - 0.003, "... beside the opening"


def test_money_points_fill_the_stack_at_most_1_cm_apart():
    points = money_sample_points()
    assert np.abs(points).max(0) == pytest.approx(MONEY_HALF)
    for axis in range(3):
        steps = np.diff(np.unique(points[:, axis]))
        assert steps.max() <= 0.01 + 1e-9


def test_task_state_grasps_the_near_edge_clear_of_the_roof(env):
    u = env.unwrapped
    env.reset(seed=3, options=dict(variation=2))
    state = u.task_state()
    assert state["shelf"] == 2 and state["shelf_top"] == pytest.approx(SHELF_TOPS[2])
    grasp = state["safe"].inv() * sapien.Pose(p=state["grasp_point"])
    money = state["safe"].inv() * state["money"]
    assert grasp.p[2] == pytest.approx(money.p[2], abs=1e-5), "at the stack's mid-height"
    assert grasp.p[0] < money.p[0] - MONEY_HALF[0] + 0.011, "at its near edge"
    # the pads (1.75 cm wide, reaching PAD_REACH past the TCP) stay in front of the roof with the turned hand
    turn = yaw_of(money.q) + GRASP_TURN
    assert grasp.p[0] + PAD_REACH * math.cos(turn) + 0.00875 * abs(math.sin(turn)) < FRONT_X - 0.005
    names = {box.name for box in u.planning_obstacles()}
    assert {"table", "money", "safe_roof", "safe_door", "safe_shelf_middle", "safe_plinth"} <= names
    stages, distance = u.stage_progress()
    tcp = u.agent.tcp.pose.p[0].numpy()
    assert float(stages[0]) == 0.0
    assert float(distance[0]) == pytest.approx(float(np.linalg.norm(tcp - state["grasp_point"])), abs=1e-4)
