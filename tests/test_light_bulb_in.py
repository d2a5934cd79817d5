import math

import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose
from scene_probes import actor_color

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.colors import COLORS
from manilong_ms.assets.lamp import (
    BULB_BASE_RADIUS,
    BULB_GLASS_RADIUS,
    BULB_GLASS_Z,
    BULB_REST_Z,
    SOCKET_INNER_RADIUS,
    SOCKET_SEAT_Z,
    SOCKET_TOP_Z,
    socket_slats,
)
from manilong_ms.tasks.short_horizon.light_bulb_in import (
    HOLDER_MIN_DIST,
    HOLDER_SPAWN_HIGH,
    HOLDER_SPAWN_LOW,
    LAMP_XY,
    LAMP_XY_RANGE,
)

TASK = "ManiLong-LightBulbIn-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_the_layout_stays_in_its_ranges(env):
    sides = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        lamp = u.lamp.pose.p[0]
        rel = torch.stack([h.pose.p[0, :2] for h in u.holders]) - lamp[:2]
        side = torch.sign(rel[:, 1])
        assert side[0] == side[1], "both holders stand on one side of the lamp"
        sides.add(int(side[0]))
        nominal = torch.tensor([LAMP_XY[0], LAMP_XY[1] * side[0]])  # the lamp on the other side
        assert (torch.abs(lamp[:2] - nominal) <= LAMP_XY_RANGE + 1e-6).all(), lamp
        rel[:, 1] *= side
        assert (rel >= torch.tensor(HOLDER_SPAWN_LOW) - 1e-6).all() and (
            rel <= torch.tensor(HOLDER_SPAWN_HIGH) + 1e-6
        ).all()
        assert torch.linalg.norm(rel[0] - rel[1]) >= HOLDER_MIN_DIST - 1e-6
        for holder, bulb in zip(u.holders, u.bulbs, strict=True):
            torch.testing.assert_close(bulb.pose.p[0, :2], holder.pose.p[0, :2])
            assert float(bulb.pose.p[0, 2]) == pytest.approx(BULB_REST_Z, abs=1e-6)
            assert abs(float(bulb.pose.q[0, 1])) + abs(float(bulb.pose.q[0, 2])) < 1e-6, "bulbs stand upright"
    assert sides == {-1, 1}, "the holders should stand on either side"


def test_the_socket_leaves_its_clearance_and_a_seated_bulbs_glass_clears_the_slats():
    for half, pose in socket_slats():
        assert math.hypot(*pose.p[:2]) - half[0] == pytest.approx(SOCKET_INNER_RADIUS)
    assert SOCKET_INNER_RADIUS - BULB_BASE_RADIUS == pytest.approx(0.0015)
    corner = SOCKET_INNER_RADIUS / math.cos(math.pi / len(socket_slats()))  # the slats' ring is an octagon
    glass_low = SOCKET_SEAT_Z + BULB_GLASS_Z - math.sqrt(BULB_GLASS_RADIUS**2 - corner**2)
    assert glass_low > SOCKET_TOP_Z + 0.002


def test_a_bulb_let_go_over_the_socket_drops_in_and_counts(env):
    u = env.unwrapped
    env.reset(seed=0, options=dict(variation=3))
    bulb = u.bulbs[1]
    p = u.lamp.pose.p.clone()
    p[:, 2] = SOCKET_TOP_Z + 0.005  # the base's bottom 5 mm above the slats' tops, on the lamp's axis
    bulb.set_pose(Pose.create_from_pq(p, torch.tensor([[1.0, 0.0, 0.0, 0.0]])))
    hold = torch.cat([u.agent.robot.get_qpos()[0, :7], torch.ones(1)])
    for _ in range(15):
        _, _, _, _, info = env.step(hold)
    assert float(u.bulb_in_lamp_frame()[0, 2]) == pytest.approx(SOCKET_SEAT_Z, abs=1e-3), "seated on the disc"
    assert info["success"].all()


def test_the_target_holder_has_the_variations_colour_and_task_state_its_bulb(env):
    u = env.unwrapped
    for variation in (6, 11):
        env.reset(seed=2, options=dict(variation=variation))
        k = variation % 2
        assert actor_color(u.holders[k]) == pytest.approx(COLORS[variation][1])
        assert actor_color(u.holders[1 - k]) != pytest.approx(COLORS[variation][1]), (
            "the other holder has another colour"
        )
        state = u.task_state()
        assert state["target"] == k and state["name"] == u.bulbs[k].name
        assert state["bulb"].p[:2] == pytest.approx(state["holder"].p[:2], abs=1e-6)
        assert state["holder"].p == pytest.approx(u.holders[k].pose.p[0].numpy(), abs=1e-6)
