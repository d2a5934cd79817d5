import gymnasium as gym
import numpy as np
import pytest
import torch
from scene_probes import actor_color, hold_still

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets import procedural_objects as po
from manilong_ms.assets.colors import COLORS
from manilong_ms.tasks.base import points_in_frame, points_to_world
from manilong_ms.tasks.long_horizon.empty_container import (
    LAYOUT_HIGH,
    LAYOUT_LOW,
    LAYOUT_YAW,
    OBJECT_GAP,
    SMALL_TRAY_Y,
    SPAWN_HALF,
)
from manilong_ms.tasks.sampling import yaw_of

TASK = "ManiLong-EmptyContainer-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def test_library_objects_are_reproducible_varied_and_within_the_hands_limits():
    kinds = set()
    for index in (0, 1, 2, 500, 999):
        kind, mesh, color = po.object_mesh(index)
        again = po.object_mesh(index)[1]
        np.testing.assert_array_equal(mesh.vertices, again.vertices)
        kinds.add(kind)
        v = mesh.vertices
        assert mesh.is_watertight and v[:, 2].max() == pytest.approx(0.0, abs=1e-9), "the origin at the top"
        assert po.HEIGHT_RANGE[0] <= -v[:, 2].min() <= po.HEIGHT_RANGE[1]
        width = v[:, 0].max() - v[:, 0].min()
        assert width <= po.MAX_NARROW_WIDTH, "the open hand spans 8 cm"
        assert width <= po.narrowest_width(v[:, :2], steps=360)[0] + 1e-3, "x is across the narrowest width"
        assert 2 * np.linalg.norm(v[:, :2], axis=1).max() <= po.MAX_FOOTPRINT_DIAGONAL
        lo, hi = mesh.bounds
        np.testing.assert_allclose((lo + hi)[:2], 0.0, atol=1e-9)
    assert kinds == set(po.KINDS)
    assert not np.array_equal(po.object_mesh(0)[1].vertices, po.object_mesh(3)[1].vertices)
    with pytest.raises(ValueError, match="out of range"):
        po.object_mesh(po.LIBRARY_SIZE)


def test_a_star_prism_is_concave_and_decomposed_once_into_cached_convex_pieces(tmp_path, monkeypatch):
    monkeypatch.setenv("MANILONG_CACHE_DIR", str(tmp_path))
    po.procedural_object.cache_clear()
    made = []
    original = po.object_mesh
    monkeypatch.setattr(po, "object_mesh", lambda i: made.append(i) or original(i))
    try:
        obj = po.procedural_object(2)
        assert obj.kind == "star_prism" and len(obj.parts) >= 2, "a star cannot be one convex piece"
        assert all(p.is_relative_to(tmp_path) for p in obj.parts)
        po.procedural_object.cache_clear()
        again = po.procedural_object(2)
        assert len(made) == 1, "a cached object is not generated again"
        assert again.parts == obj.parts and again.color == obj.color
        np.testing.assert_allclose(again.center_of_mass, obj.center_of_mass)
    finally:
        po.procedural_object.cache_clear()


def test_the_seed_picks_the_shapes_when_the_scene_is_rebuilt(env):
    u = env.unwrapped
    env.reset(seed=3, options=dict(reconfigure=True))
    first = u.shape_indices
    env.reset(seed=4, options=dict(reconfigure=True))
    other = u.shape_indices
    env.reset(seed=3, options=dict(reconfigure=True))
    assert u.shape_indices == first != other
    assert first[0] != first[1], "two different shapes"


def test_layout_ranges_spacing_and_the_target_trays_colour_and_side(env):
    u = env.unwrapped
    sides = set()
    for seed in range(12):
        env.reset(seed=seed)
        large = u.large_tray.pose
        center, yaw = large.p[0], yaw_of(large.q[0].tolist())
        assert (center[:2] >= torch.tensor(LAYOUT_LOW) - 1e-6).all() and (
            center[:2] <= torch.tensor(LAYOUT_HIGH) + 1e-6
        ).all()
        assert abs(yaw) <= LAYOUT_YAW + 1e-5
        for k, tray in enumerate(u.small_trays):
            local = points_in_frame(large, tray.pose.p[:, None])[0, 0]
            torch.testing.assert_close(local, torch.tensor([0.0, (2 * k - 1) * SMALL_TRAY_Y, 0.0]), atol=1e-5, rtol=0)
        objects = points_in_frame(large, torch.stack([o.pose.p for o in u.objects], 1))[0]
        assert (objects[:, :2].abs() <= SPAWN_HALF + 1e-5).all()
        gap = torch.linalg.norm(objects[0, :2] - objects[1, :2]) - u.footprint_radii[:, 0].sum()
        assert gap >= OBJECT_GAP - 1e-5, f"seed {seed}: the objects' footprints overlap"
        v = int(u.variation[0])
        side = v % 2
        sides.add(side)
        assert actor_color(u.small_trays[side]) == pytest.approx(COLORS[v][1], abs=1e-4)
        assert actor_color(u.small_trays[1 - side]) != pytest.approx(COLORS[v][1], abs=1e-4)
    assert sides == {0, 1}


def test_objects_put_in_the_target_tray_settle_there_and_succeed(env):
    """The valid goal state of the near-miss table, simulated: both objects stay inside and success holds once the
    scene has settled (the success volume is where the tray really holds them)."""
    u = env.unwrapped
    for seed in (0, 5):
        env.reset(seed=seed)
        probe = next(p for p in u.near_misses() if p.success)
        probe.edit(u)
        info = hold_still(env, 30)
        assert bool(info["success"][0]), f"seed {seed}"
        assert not u.agent.grasped(u.objects).any()


def _in_tray(tray, local) -> torch.Tensor:
    """The world position of the point ``local`` of env 0's tray frame."""
    return points_to_world(tray, torch.tensor([local]))[0, 0]


def test_an_object_over_the_tray_falls_in_and_one_off_the_sensor_does_not_count(env):
    u = env.unwrapped
    env.reset(seed=1)
    tray = u.target_tray_pose()
    for k, obj in enumerate(u.objects):
        raw = obj.pose.raw_pose.clone()
        raw[0, :3] = _in_tray(tray, [(2 * k - 1) * 0.05, 0.0, 0.10])
        obj.set_pose(type(obj.pose).create(raw))
    assert not bool(u.evaluate()["success"][0]), "10 cm over the floor is above the sensor"
    info = hold_still(env, 40)
    assert bool(info["success"][0]), "dropped from 10 cm they land inside"
    raw = u.objects[1].pose.raw_pose.clone()
    raw[0, :3] = _in_tray(tray, [0.10 + 0.03, 0.0, 0.0])
    u.objects[1].set_pose(type(u.objects[1].pose).create(raw))
    assert not bool(u.evaluate()["success"][0])
