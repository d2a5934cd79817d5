import math

import gymnasium as gym
import pytest
import sapien
import torch
from mani_skill.utils.structs.pose import Pose
from scene_probes import actor_color

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.colors import COLORS
from manilong_ms.assets.square_peg import (
    BASE_CENTER,
    PEG_BOTTOM,
    PEG_HALF_WIDTH,
    PEG_TOP,
    PEG_X,
    PEG_Y,
    RING_HALF_HEIGHT,
    RING_HALF_HOLE,
    RING_HALF_OUTER,
    RING_MASS,
)
from manilong_ms.tasks.sampling import yaw_of
from manilong_ms.tasks.short_horizon.insert_onto_square_peg import (
    BOUNDARY_CENTER,
    BOUNDARY_HALF,
    STAND_XY,
    STAND_XY_RANGE,
)

TASK = "ManiLong-InsertOntoSquarePeg-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _to_stand(env, xy: torch.Tensor) -> torch.Tensor:
    """World xy of env 0 -> the stand's frame (found from the base plate's pose)."""
    plate = env.unwrapped.stand_base.pose
    yaw = yaw_of(plate.q[0].tolist())
    c, s = math.cos(yaw), math.sin(yaw)
    d = xy - plate.p[0, :2]
    return torch.stack([c * d[0] + s * d[1], -s * d[0] + c * d[1]]) + torch.tensor(BASE_CENTER)


def test_layout_stays_in_its_documented_ranges(env):
    targets = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        plate = u.stand_base.pose
        yaw = yaw_of(plate.q[0].tolist())
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = BASE_CENTER
        center = plate.p[0, :2] - torch.tensor([c * bx - s * by, s * bx + c * by])
        assert (torch.abs(center - torch.tensor(STAND_XY)) <= torch.tensor(STAND_XY_RANGE) + 1e-5).all(), center
        slots = []
        for peg in u.pegs:
            assert yaw_of(peg.pose.q[0].tolist()) == pytest.approx(yaw, abs=1e-4), "the pegs turn with the stand"
            local = _to_stand(env, peg.pose.p[0, :2])
            assert float(local[1]) == pytest.approx(PEG_Y, abs=1e-5)
            slots.append(min(range(3), key=lambda k: abs(float(local[0]) - PEG_X[k])))
            assert float(local[0]) == pytest.approx(PEG_X[slots[-1]], abs=1e-5)
        assert sorted(slots) == [0, 1, 2], "one peg in each of the row's places"
        ring = u.ring.pose
        assert float(ring.p[0, 2]) == pytest.approx(RING_HALF_HEIGHT), "the ring lies flat on the table"
        turn = yaw_of(ring.q[0].tolist()) - yaw
        reach = RING_HALF_OUTER * (abs(math.cos(turn)) + abs(math.sin(turn)))
        local = _to_stand(env, ring.p[0, :2])
        inside = (local - torch.tensor(BOUNDARY_CENTER)).abs() <= torch.tensor(BOUNDARY_HALF) - reach + 1e-5
        assert inside.all(), f"the ring's turned box leaves boundary0 for seed {seed}"
        targets.add(slots[0])
    assert targets == {0, 1, 2}, "the target peg should stand in every place of the row"


def test_the_target_peg_has_the_variations_colour_and_the_others_differ(env):
    u = env.unwrapped
    for variation in (0, 9, 19):
        env.reset(seed=variation, options=dict(variation=variation))
        colors = [tuple(actor_color(peg)) for peg in u.pegs]
        assert colors[0] == pytest.approx(COLORS[variation][1])
        assert len(set(colors)) == 3, "three different colours"
        torch.testing.assert_close(torch.tensor(u.task_state()["peg"].p, dtype=torch.float32), u.target_peg.pose.p[0])


def test_geometry_is_rlbenchs_and_the_ring_weighs_20g(env):
    u = env.unwrapped
    assert RING_HALF_HOLE - PEG_HALF_WIDTH == pytest.approx(0.0025), "2.5 mm of play per side"
    assert (RING_HALF_OUTER, RING_HALF_HOLE, PEG_TOP) == pytest.approx((0.025, 0.015, 0.14))
    assert u.ring._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).mass == pytest.approx(
        RING_MASS
    )


def test_a_ring_released_over_the_target_peg_slides_down_and_succeeds(env):
    """The play is enough: let go 2 cm down the peg, 1 mm off its axis and turned by 5 degrees, the ring falls
    to the plate by gravity alone, as the solver's release does."""
    u = env.unwrapped
    env.reset(seed=3)
    peg = u.target_peg.pose
    yaw = yaw_of(peg.q[0].tolist()) + math.radians(5)
    p = peg.p.clone()
    p[0] += torch.tensor([0.001, 0.0, PEG_TOP - 0.02])
    q = torch.tensor([[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]])
    u.ring.set_pose(Pose.create_from_pq(p, q))
    hold = torch.cat([u.agent.robot.get_qpos()[0, :7], torch.ones(1)])
    for _ in range(20):
        _, _, _, _, info = env.step(hold)
    assert float(u.ring.pose.p[0, 2]) == pytest.approx(PEG_BOTTOM + RING_HALF_HEIGHT, abs=1e-3)
    assert info["success"].all()
