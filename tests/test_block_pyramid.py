import math

import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose
from scene_probes import actor_color, hold_still

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.colors import COLORS
from manilong_ms.tasks.base import points_in_frame
from manilong_ms.tasks.long_horizon.block_pyramid import (
    CUBE_HALF,
    PITCH,
    PLANE_HALF,
    PLANE_KEEPOUT,
    PLANE_YAW,
    SLOTS,
    SPAWN_HIGH,
    SPAWN_LOW,
    pyramid,
)
from manilong_ms.tasks.sampling import yaw_of

TASK = "ManiLong-BlockPyramid-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _full(u) -> dict:
    """Targets 0..3 in the robot's four slots, 4 and 5 in the pre-placed ones."""
    return {c.name: SLOTS[k] for k, c in enumerate(u.targets)}


def _in_plane(u, actor) -> torch.Tensor:
    """``actor``'s position in env 0's plane frame, z above the plane's top."""
    return points_in_frame(u.plane.pose, actor.pose.p[:, None])[0, 0] - torch.tensor([0.0, 0.0, PLANE_HALF[2]])


def test_reset_layout_spawn_region_spacing_yaw_and_the_preplaced_base(env):
    u = env.unwrapped
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        assert abs(yaw_of(u.plane.pose.q[0].tolist())) <= PLANE_YAW + 1e-5
        xy = torch.stack([c.pose.p[0, :2] for c in u.spawned])
        assert len(u.spawned) == 10 and len(u.preplaced) == 2
        assert (xy >= torch.tensor(SPAWN_LOW) - 1e-6).all() and (xy <= torch.tensor(SPAWN_HIGH) + 1e-6).all()
        assert torch.pdist(xy).min() >= 0.08 - 1e-6, "RLBench's minimum distance"
        assert torch.linalg.norm(xy - u.plane.pose.p[0, :2], dim=-1).min() >= PLANE_KEEPOUT - 1e-6
        for cube in u.spawned:
            w, x, y, z = cube.pose.q[0].tolist()
            assert abs(x) < 1e-6 and abs(y) < 1e-6, "upright"
            assert abs(yaw_of([w, x, y, z])) <= math.pi / 4 + 1e-5
            assert cube.pose.p[0, 2] == pytest.approx(CUBE_HALF, abs=1e-6)
        # the two outer base cubes stand in place on the plane, turned with it, in layer 0 only
        for cube, y in zip(u.preplaced, (-PITCH, PITCH), strict=True):
            torch.testing.assert_close(_in_plane(u, cube), torch.tensor([0.0, y, CUBE_HALF]), atol=1e-5, rtol=0)
            turn = yaw_of(cube.pose.q[0].tolist()) - yaw_of(u.plane.pose.q[0].tolist())
            assert abs(turn) < 1e-5
        assert u.evaluate()["layer_counts"][0].tolist() == [2, 0, 0]
        assert u.stage_progress()[0].tolist() == [0.0], "the pre-placed cubes are no stage done"
        variations.add(int(u.variation[0]))
    assert len(variations) > 5, "colour variations should be sampled"


def test_variation_colours_the_targets_and_one_other_colour_the_distractors(env):
    u = env.unwrapped
    for v in (0, 6, 19):
        env.reset(seed=v, options=dict(variation=v))
        assert all(actor_color(c) == pytest.approx(COLORS[v][1]) for c in u.targets)
        other = actor_color(u.distractors[0])
        assert other != pytest.approx(COLORS[v][1])
        assert all(actor_color(c) == pytest.approx(other) for c in u.distractors), "the distractors share one colour"


def test_a_stacked_pyramid_succeeds_and_stands_for_20_steps(env):
    u = env.unwrapped
    env.reset(seed=1)
    pyramid(_full(u))(u)
    assert u.evaluate()["success"].all()
    info = hold_still(env, 20)
    assert info["success"].all(), "the pyramid must stand"
    assert u.evaluate()["layer_counts"][0].tolist() == [3, 2, 1], "each cube in its own layer's detector only"
    for cube, slot in zip(u.targets, SLOTS, strict=True):
        torch.testing.assert_close(_in_plane(u, cube), torch.tensor(slot), atol=2e-3, rtol=0)
    assert u.stage_progress()[0].tolist() == [12.0]


def test_the_pyramid_without_its_top_cube_fails(env):
    u = env.unwrapped
    env.reset(seed=2)
    layout = _full(u)
    del layout[u.targets[3].name]  # target_cube_3 stays where it was spawned
    pyramid(layout)(u)
    assert not u.evaluate()["success"].any()
    assert u.evaluate()["layer_counts"][0].tolist() == [3, 2, 0]
    assert u.stage_progress()[0].tolist() == [9.0], "three of the robot's four slots filled"
    pyramid({u.targets[3].name: SLOTS[3]})(u)
    assert u.evaluate()["success"].all()


def test_a_turned_top_cube_counts_by_its_corner_not_its_centre(env):
    """Layer 2's detector is 5 cm long: a top cube 4.95 cm off the centre along the plane's y misses it square,
    but turned 45 degrees its corner reaches 2.3 cm from the centre, inside."""
    u = env.unwrapped
    env.reset(seed=3)
    layout = _full(u)
    off = {u.targets[3].name: (0.0, 0.0495, SLOTS[3][2])}
    pyramid(dict(layout, **off))(u)
    assert not u.evaluate()["success"].any(), "square to the plane it is off the detector"
    pyramid(off, turn=math.pi / 4)(u)
    assert u.evaluate()["success"].all(), "turned 45 degrees its corner is in the detector"
    cube = u.targets[3]
    cube.set_pose(Pose.create_from_pq(cube.pose.p + torch.tensor([0.0, 0.0, 0.1]), cube.pose.q))
    assert not u.evaluate()["success"].any(), "10 cm above layer 2 it is in no detector"
