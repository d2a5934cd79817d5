import math

import gymnasium as gym
import pytest
import torch

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.rope import LENGTH, NUM_SEGMENTS, PITCH, SEGMENT_NAMES, chain_poses
from manilong_ms.tasks.base import points_in_frame
from manilong_ms.tasks.long_horizon.straighten_rope import (
    CHORD_RANGE,
    SELF_CLEARANCE,
    ZONE_CLEARANCE,
    ZONE_GAP,
    ZONE_HALF,
)
from manilong_ms.tasks.sampling import yaw_of
from manilong_ms.tasks.solver import run_solver

TASK = "ManiLong-StraightenRope-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _centres(u) -> torch.Tensor:
    return torch.stack([link.pose.p[0] for link in u.segments])


def test_the_rope_is_one_articulation_of_18_segments_whose_knots_are_never_seen(env):
    """RLBench's 18 links on a 2.26 cm pitch (0.384 m straight), two revolute joints per spherical one; the tail
    (the articulation's floating root) and the head are graspable, the shapeless knots neither graspable nor in
    the segmentation's names."""
    u = env.unwrapped
    env.reset(seed=0)
    assert u.rope.max_dof == 2 * (NUM_SEGMENTS - 1) and LENGTH == pytest.approx(0.384, abs=1e-3)
    assert not bool(u.rope.fixed_root_link.any()) and u.rope.links[0].name == "rope_tail"
    graspable = set(u.graspable_objects())
    assert set(SEGMENT_NAMES) == graspable
    names = {name for name, _ in u.segmentation_names().values()}
    assert set(SEGMENT_NAMES) <= names and not any("knot" in n for n in names)


def test_only_neighbouring_segments_pass_through_each_other(env):
    """PhysX filters an articulation link's contacts with its parent only; a knot makes neighbours grandparent and
    grandchild, so they share a group-2 bit, and no other pair does (the rope cannot cross itself)."""
    u = env.unwrapped
    bits = [link._bodies[0].get_collision_shapes()[0].get_collision_groups()[2] for link in u.segments]
    for i in range(NUM_SEGMENTS):
        for j in range(i + 1, NUM_SEGMENTS):
            assert bool(bits[i] & bits[j]) == (j == i + 1), (i, j)


def test_the_rope_lies_as_its_layout_says_and_the_layouts_meet_the_randomizations(env):
    """The segments' simulated centres are the layout's (``chain_poses`` from the tail's pose and the z joints),
    flat on the table; over 10 seeds the rope is crumpled (tail to head within the chord range), no two segments
    but neighbours overlap, each end starts outside its zone and the zones are 0.37 m apart."""
    u = env.unwrapped
    for seed in range(10):
        env.reset(seed=seed)
        p = _centres(u)
        bends = u.rope.get_qpos()[0, 0::2]
        local, _ = chain_poses(bends[None])
        yaw = yaw_of(u.tail.pose.q[0].tolist())
        c, s = math.cos(yaw), math.sin(yaw)
        expected = local[0] @ torch.tensor([[c, s], [-s, c]]) + p[0, :2]
        assert torch.allclose(expected, p[:, :2], atol=1e-4), seed
        assert torch.allclose(p[:, 2], torch.full((NUM_SEGMENTS,), 0.005), atol=1e-4)
        assert u.rope.get_qpos()[0, 1::2].abs().max() < 1e-6, "the out-of-plane joints start straight"
        assert CHORD_RANGE[0] <= float(torch.linalg.norm(p[-1] - p[0])) <= CHORD_RANGE[1]
        index = torch.arange(NUM_SEGMENTS)
        assert float(torch.cdist(p, p)[(index[:, None] - index[None]).abs() >= 2].min()) >= SELF_CLEARANCE
        zones = [z.pose.p[0, :2] for z in u.zones]
        assert float(torch.linalg.norm(zones[0] - zones[1])) == pytest.approx(ZONE_GAP, abs=1e-5)
        for end, zone in ((u.tail, u.zones[0]), (u.head, u.zones[1])):
            local_end = points_in_frame(zone.pose, end.pose.p[:, None])[0, 0]
            outside = (local_end[0].abs() - ZONE_HALF[0], local_end[1].abs() - ZONE_HALF[1])
            assert max(outside) >= ZONE_CLEARANCE - 1e-6, (seed, local_end)


def test_a_solved_episode_keeps_the_rope_whole(env):
    """The scripted drags of one seed: every step finite, no neighbour pair more than 3 % beyond the pitch apart,
    and the episode solved."""
    u = env.unwrapped
    worst = [0.0]
    step = u.step

    def watched(action):
        out = step(action)
        p = _centres(u)
        assert torch.isfinite(p).all(), "the rope blew up"
        worst[0] = max(worst[0], float(torch.linalg.norm(p[1:] - p[:-1], dim=-1).max()))
        return out

    u.step = watched
    try:
        outcome = run_solver(env, 3)
    finally:
        del u.step
    assert outcome.success, outcome.failure
    assert worst[0] <= 1.03 * PITCH, f"neighbours {1000 * worst[0]:.1f} mm apart"
