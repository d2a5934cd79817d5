"""Geometric registration of a demo region onto the live cloud (``manilong_ms.registration``), on synthetic
table-top scenes of box-shaped objects seen from all sides."""

import math

import numpy as np
import pytest

from manilong_ms.geometry import yaw_about
from manilong_ms.registration import (
    RegistrationConfig,
    contact_region,
    four_dof,
    grasp_offset,
    register_region,
    vertical_axis,
)


def box_points(center, half, rng, n=600, yaw=0.0) -> np.ndarray:
    """Points on the visible surfaces (all but the bottom) of a box standing on the table."""
    half = np.asarray(half, dtype=np.float64)
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            if axis == 2 and sign < 0:
                continue
            p = rng.uniform(-1, 1, (n // 5, 3)) * half
            p[:, axis] = sign * half[axis]
            faces.append(p)
    p = np.concatenate(faces)
    c, s = math.cos(yaw), math.sin(yaw)
    return p @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + np.asarray(center)


def l_shape(center, rng, yaw=0.0) -> np.ndarray:
    """An L of two boxes: no symmetry about the vertical."""
    c, s = math.cos(yaw), math.sin(yaw)
    arm = np.array([0.04 * c, 0.04 * s, 0.0])
    return np.concatenate(
        [
            box_points(center, (0.05, 0.015, 0.02), rng, yaw=yaw),
            box_points(center + arm + [0, 0, 0.02], (0.01, 0.015, 0.02), rng, yaw=yaw),
        ]
    )


def moved(points: np.ndarray, yaw: float, shift, pivot) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = np.asarray(pivot) + np.asarray(shift) - T[:3, :3] @ np.asarray(pivot)
    return points @ T[:3, :3].T + T[:3, 3], T


def errors(T: np.ndarray, truth: np.ndarray, pivot) -> tuple[float, float]:
    """cm at the pivot, degrees."""
    cm = 100 * float(np.linalg.norm((T - truth)[:3, :3] @ pivot + (T - truth)[:3, 3]))
    deg = math.degrees(math.acos(np.clip((np.trace(T[:3, :3].T @ truth[:3, :3]) - 1) / 2, -1, 1)))
    return cm, deg


@pytest.mark.parametrize(
    "yaw, shift", [(0.4, (0.05, -0.03, 0.0)), (-2.5, (-0.25, 0.2, 0.0)), (math.pi, (0.3, 0.0, 0.0))]
)
def test_a_region_is_found_wherever_it_moved_and_however_it_turned(yaw, shift):
    rng = np.random.default_rng(0)
    region = l_shape(np.array([0.1, 0.0, 0.02]), rng)
    others = np.concatenate(
        [
            box_points([-0.15, 0.2, 0.03], (0.03, 0.03, 0.03), rng),
            box_points([0.0, -0.25, 0.05], (0.02, 0.04, 0.05), rng),
        ]
    )
    demo = np.concatenate([region, others])
    pivot = region.mean(0)
    live_region, truth = moved(l_shape(np.array([0.1, 0.0, 0.02]), rng), yaw, shift, pivot)  # resampled points
    live = np.concatenate([live_region + rng.normal(0, 0.001, live_region.shape), others])
    result = register_region(region, demo, live)
    cm, deg = errors(result.transform, truth, pivot)
    assert cm < 0.5 and deg < 2.0, (cm, deg)
    assert result.fitness > 0.9 and result.candidates >= 3


def test_of_two_identical_objects_the_one_that_moved_least_is_chosen():
    rng = np.random.default_rng(1)
    center = np.array([0.0, 0.0, 0.02])
    region = l_shape(center, rng)
    near, truth = moved(l_shape(center, rng), 0.1, (0.03, 0.02, 0.0), region.mean(0))
    far, _ = moved(l_shape(center, rng), 0.1, (0.0, 0.25, 0.0), region.mean(0))
    result = register_region(region, region, np.concatenate([near, far]))
    cm, deg = errors(result.transform, truth, region.mean(0))
    assert cm < 0.5 and deg < 2.0, (cm, deg)


def test_with_a_prior_the_identical_object_it_predicts_is_chosen_over_the_least_moved():
    """StackCups: the cup just grasped is farther from where the demo's was than its twin; the previous decision's
    motion (the prior) says which one the interaction goes on with."""
    rng = np.random.default_rng(1)
    center = np.array([0.0, 0.0, 0.02])
    region = l_shape(center, rng)
    pivot = region.mean(0)
    twin, _ = moved(l_shape(center, rng), 0.1, (0.03, 0.02, 0.0), pivot)
    grasped, truth = moved(l_shape(center, rng), -0.2, (0.0, 0.25, 0.0), pivot)
    prior = truth.copy()
    prior[:3, 3] += [0.01, -0.005, 0.0]  # the previous decision's estimate, a little off
    live = np.concatenate([twin, grasped])
    result = register_region(region, region, live, prior=prior)
    cm, deg = errors(result.transform, truth, pivot)
    assert cm < 0.5 and deg < 2.0, (cm, deg)
    assert errors(register_region(region, region, live).transform, truth, pivot)[0] > 10.0, "without it: the twin"


def test_a_symmetric_object_takes_the_least_turn_that_fits():
    """A square block turned by 100 degrees fits equally at 10 degrees: that one is chosen."""
    rng = np.random.default_rng(2)
    region = box_points([0.0, 0.0, 0.025], (0.025, 0.025, 0.025), rng)
    live, _ = moved(
        box_points([0.0, 0.0, 0.025], (0.025, 0.025, 0.025), rng), math.radians(100), (0.04, 0.0, 0.0), region.mean(0)
    )
    result = register_region(region, region, live)
    _, least = moved(region, math.radians(10), (0.04, 0.0, 0.0), region.mean(0))
    cm, deg = errors(result.transform, least, region.mean(0))
    assert cm < 0.5 and deg < 3.0, (cm, deg)


def test_four_dof_keeps_the_yaw_and_the_pivot():
    T = np.eye(4)
    roll = math.radians(8)
    T[:3, :3] = np.array([[math.cos(0.3), -math.sin(0.3), 0], [math.sin(0.3), math.cos(0.3), 0], [0, 0, 1]]) @ np.array(
        [[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]]
    )
    T[:3, 3] = [0.1, -0.2, 0.05]
    pivot = np.array([0.3, 0.1, 0.02])
    P = four_dof(T, pivot)
    assert np.allclose(P[2, :3], [0, 0, 1]) and math.atan2(P[1, 0], P[0, 0]) == pytest.approx(0.3, abs=1e-3)
    assert np.allclose(P[:3, :3] @ pivot + P[:3, 3], T[:3, :3] @ pivot + T[:3, 3])


def test_empty_clouds_are_refused_by_name():
    with pytest.raises(ValueError, match="region has 0"):
        register_region(np.zeros((0, 3)), np.zeros((5, 3)), np.ones((5, 3)), RegistrationConfig())


def test_a_same_shape_object_of_another_colour_is_not_the_region():
    """StackBlocks' distractors: cubes like the target's but of another colour; the nearer one is the distractor."""
    rng = np.random.default_rng(3)
    half = (0.02, 0.02, 0.02)
    region = box_points([0.0, 0.0, 0.02], half, rng)
    red, green = np.array([200, 30, 30]), np.array([30, 180, 40])
    distractor, _ = moved(box_points([0.0, 0.0, 0.02], half, rng), 0.0, (0.03, 0.0, 0.0), region.mean(0))
    target, truth = moved(box_points([0.0, 0.0, 0.02], half, rng), 0.2, (-0.15, 0.1, 0.0), region.mean(0))
    live = np.concatenate([distractor, target])
    live_rgb = np.concatenate([np.tile(green, (len(distractor), 1)), np.tile(red, (len(target), 1))])
    region_rgb = np.tile(red, (len(region), 1))
    result = register_region(region, region, live, region_rgb=region_rgb, demo_rgb=region_rgb, live_rgb=live_rgb)
    cm, _ = errors(result.transform, truth, region.mean(0))
    assert cm < 0.5 and result.fitness > 0.9, cm
    blind = register_region(region, region, live)  # without colours the nearer cube is as good a fit
    assert errors(blind.transform, truth, region.mean(0))[0] > 10.0


def test_an_object_of_the_regions_colour_partly_hidden_is_the_region_over_a_full_view_of_another_colour():
    """StackBlocks: identical target cubes fit 0.86-0.94 as other cubes hide parts of them from the cameras; a
    target that fits a little worse than a distractor of another colour beside the demo's place is the region."""
    rng = np.random.default_rng(9)
    half = (0.02, 0.02, 0.02)
    red, green = np.array([200, 30, 30]), np.array([30, 180, 40])
    region = box_points([0.0, 0.0, 0.02], half, rng)
    distractor, _ = moved(box_points([0.0, 0.0, 0.02], half, rng), 0.0, (0.03, 0.0, 0.0), region.mean(0))
    target = box_points([0.0, 0.0, 0.02], half, rng)
    target = target[~((target[:, 0] > 0.0199) & (target[:, 1] > -0.01))]  # most of one side hidden
    target, truth = moved(target, 0.2, (-0.15, 0.1, 0.0), region.mean(0))
    live = np.concatenate([distractor, target])
    live_rgb = np.concatenate([np.tile(green, (len(distractor), 1)), np.tile(red, (len(target), 1))])
    args = dict(region_rgb=np.tile(red, (len(region), 1)), demo_rgb=np.tile(red, (len(region), 1)), live_rgb=live_rgb)
    result = register_region(region, region, live, **args)
    assert errors(result.transform, truth, region.mean(0))[0] < 0.5 and 0.85 < result.fitness < 0.95
    narrow = register_region(region, region, live, RegistrationConfig(fits=0.05), **args)
    assert errors(narrow.transform, truth, region.mean(0))[0] > 10.0, "else the hidden side costs nothing"


def test_a_same_shape_object_of_another_demo_objects_colour_is_that_object():
    """StackCups: the cup to pick gets a new colour in every layout, the base cup keeps its own; the base, nearer
    to where the picked cup was, is not the region, as its colour is another demo object's."""
    rng = np.random.default_rng(6)
    half = (0.02, 0.02, 0.02)
    red, blue, green = np.array([200, 30, 30]), np.array([30, 40, 200]), np.array([30, 180, 40])
    region = box_points([0.0, 0.0, 0.02], half, rng)
    base = box_points([0.3, 0.0, 0.02], half, rng)
    demo = np.concatenate([region, base])
    demo_rgb = np.concatenate([np.tile(red, (len(region), 1)), np.tile(blue, (len(base), 1))])
    picked, truth = moved(box_points([0.0, 0.0, 0.02], half, rng), 0.0, (-0.45, 0.1, 0.0), region.mean(0))
    live_base, _ = moved(box_points([0.0, 0.0, 0.02], half, rng), 0.0, (0.2, 0.0, 0.0), region.mean(0))
    live = np.concatenate([picked, live_base])
    live_rgb = np.concatenate([np.tile(green, (len(picked), 1)), np.tile(blue, (len(live_base), 1))])
    args = dict(region_rgb=demo_rgb[: len(region)], demo_rgb=demo_rgb, live_rgb=live_rgb)
    result = register_region(region, demo, live, **args)
    assert errors(result.transform, truth, region.mean(0))[0] < 0.5
    unclaimed = register_region(region, demo, live, RegistrationConfig(claimed=1.0), **args)
    assert errors(unclaimed.transform, truth, region.mean(0))[0] > 10.0, "else the least motion takes the base"


def test_a_same_shape_object_where_the_hand_put_one_down_is_that_one():
    """StackCups' third cup: the stack the second cup was put on looks like a cup too and is nearer to where the
    demo's third cup stood; given where the live hand put an object down, the free cup is the region."""
    rng = np.random.default_rng(8)
    half = (0.02, 0.02, 0.04)
    region = box_points([0.0, 0.0, 0.04], half, rng)
    free, truth = moved(box_points([0.0, 0.0, 0.04], half, rng), 0.3, (-0.35, 0.1, 0.0), region.mean(0))
    stack, _ = moved(box_points([0.0, 0.0, 0.04], half, rng), 0.0, (0.15, 0.0, 0.0), region.mean(0))
    live = np.concatenate([free, stack])
    nearest = register_region(region, region, live)
    assert errors(nearest.transform, truth, region.mean(0))[0] > 10.0, "else the least motion does not take the stack"
    put = register_region(region, region, live, occupied=[stack.mean(0)[:2] + [0.03, 0.0]])
    assert errors(put.transform, truth, region.mean(0))[0] < 0.5


def test_nothing_where_the_hand_put_an_object_down_is_the_region_however_well_it_fits():
    """EmptyContainer's second object: in the live layout the objects have other shapes than the demo's, and the one
    the hand put down in the small tray fits the region better than the one still to pick. Where the live hand put
    an object down is known, so that fit is out; a place only estimated (``occupied``) drops a fit only for an
    equally good one elsewhere."""
    rng = np.random.default_rng(9)
    region = box_points([0.0, 0.0, 0.02], (0.02, 0.02, 0.02), rng)
    other_shape = box_points([0.0, 0.0, 0.015], (0.035, 0.012, 0.015), rng)
    to_pick, truth = moved(other_shape, 0.4, (0.05, 0.05, 0.0), region.mean(0))
    put, _ = moved(box_points([0.0, 0.0, 0.02], (0.02, 0.02, 0.02), rng), 0.0, (-0.1, 0.25, 0.0), region.mean(0))
    live = np.concatenate([to_pick, put])
    place = [put.mean(0)[:2]]
    estimated = register_region(region, region, live, occupied=place)
    assert errors(estimated.transform, truth, region.mean(0))[0] > 10.0, "the better fit stands against a worse one"
    known = register_region(region, region, live, put_down=place)
    assert errors(known.transform, truth, region.mean(0))[0] < 3.0


def test_the_contact_region_is_the_whole_object_the_demos_motion_leads_to():
    rng = np.random.default_rng(4)
    target = box_points((0.0, 0.0, 0.02), (0.02, 0.02, 0.02), rng)
    other = box_points((0.15, 0.0, 0.02), (0.02, 0.02, 0.02), rng)
    fragment = np.array([0.0, -0.055, 0.02]) + rng.normal(0, 0.002, (6, 3))  # a handle's few points, nearest of all
    xyz = np.concatenate([target, other, fragment])
    on_target = np.arange(len(xyz)) < len(target)
    contact = np.array([0.0, -0.045, 0.03])
    assert np.array_equal(contact_region(xyz, contact), on_target), "not the fragment: the object beside it"
    held = contact_region(xyz, contact, held_at=np.array([0.0, 0.0, 0.05]))
    index = np.arange(len(xyz))
    assert np.array_equal(held, (index >= len(target)) & (index < len(target) + len(other))), "the other box"
    assert not contact_region(xyz[-6:], contact).any(), "no segment qualifies: no region"


def test_a_far_fragment_stands_for_the_fixture_it_belongs_to():
    """Where no object lies near the contact (the tray's grasp, the hand hiding it), the nearest segment of enough
    points can be a fragment of a fixture far away; the region is then the whole fixture, not the fragment. An
    object 12 cm away (enough points) and a small object near the contact stay the region as they are, and so
    does the fragment where the closed hand touches its fixture."""
    rng = np.random.default_rng(6)
    clumps = [np.array([0.0, y, 0.0]) + rng.normal(0, 0.004, (40, 3)) for y in np.arange(0.2, 0.51, 0.06)]
    fixture = np.concatenate(clumps)  # 6 cm apart: fragments at region_eps, one at structure_eps
    contact = np.array([0.0, 0.0, 0.0])
    region = contact_region(fixture, contact)
    assert region.all(), "the fixture, every fragment of it"
    assert contact_region(fixture, contact, cfg=RegistrationConfig(fragment_reach=1.0)).sum() == 40, "one fragment"
    box = box_points((0.0, -0.14, 0.02), (0.02, 0.02, 0.02), rng)  # 12 cm away
    with_box = np.concatenate([fixture, box])
    assert np.array_equal(contact_region(with_box, contact), np.arange(len(with_box)) >= len(fixture)), "the box"
    small = np.array([0.0, -0.06, 0.0]) + rng.normal(0, 0.004, (40, 3))
    with_small = np.concatenate([fixture, small])
    assert np.array_equal(contact_region(with_small, contact), np.arange(len(with_small)) >= len(fixture))
    floor = [np.array([x, 0.3, 0.0]) + rng.normal(0, 0.006, (200, 3)) for x in np.arange(-0.12, 0.13, 0.08)]
    floor = np.concatenate(floor)  # a fixture's floor in large pieces, 30 cm from the contact
    assert contact_region(floor, contact).all(), "however large the piece, that far it is a part of the fixture"
    assert contact_region(floor, contact, cfg=RegistrationConfig(fixture_reach=1.0)).sum() == 200
    pushed = contact_region(fixture, contact, held_at=np.array([0.0, 0.5, 0.03]))
    assert pushed.sum() == 40, "the closed hand touches the fixture: it is not the region, the fragment stays"


def test_a_sparsely_sampled_object_is_one_region_not_fragments():
    """The demo's 2048 points space a grocery box's faces about 2 cm apart: at ``region_eps`` it is one segment,
    where the live cloud's tighter ``segment_eps`` breaks it into noise and the dense object beside it is taken."""
    rng = np.random.default_rng(5)
    grid = np.arange(-0.066, 0.067, 0.022)
    sparse = np.array([(x, y, 0.1) for x in grid for y in grid])  # a top face, points 2.2 cm apart
    dense = box_points((0.2, 0.0, 0.02), (0.02, 0.02, 0.02), rng)
    xyz = np.concatenate([sparse, dense])
    contact = np.array([0.0, 0.0, 0.12])
    region = contact_region(xyz, contact)
    assert not region[len(sparse) :].any() and region[: len(sparse)].mean() > 0.9, "the sparse box, (nearly) whole"
    fine = contact_region(xyz, contact, cfg=RegistrationConfig(region_eps=0.02))
    assert np.array_equal(fine, np.arange(len(xyz)) >= len(sparse)), "at 2 cm the box is noise"


def _held_scene(in_hand: np.ndarray, tcp: np.ndarray, rng) -> np.ndarray:
    """A box held 2 cm below the TCP (its pose ``tcp`` (4, 4)), placed in the hand by ``in_hand`` (TCP frame), and a
    box on the table far from the hand."""
    held = box_points((0.0, 0.0, 0.02), (0.015, 0.025, 0.02), rng, n=1500)
    held = held @ in_hand[:3, :3].T + in_hand[:3, 3]
    other = box_points((0.3, 0.2, 0.02), (0.03, 0.03, 0.03), rng)
    return np.concatenate([held @ tcp[:3, :3].T + tcp[:3, 3], other])


def test_the_grasp_offset_is_where_the_held_object_sits_in_the_live_hand_against_the_demos():
    rng = np.random.default_rng(6)
    demo_tcp = yaw_about(0.3, np.zeros(3), np.array([0.1, 0.0, 0.3]))
    live_tcp = yaw_about(-1.1, np.zeros(3), np.array([-0.2, 0.15, 0.25]))
    slip = yaw_about(0.08, np.zeros(3), np.array([0.003, -0.002, 0.001]))  # 4.6 deg and 3.7 mm in the hand
    demo = _held_scene(np.eye(4), demo_tcp, rng)
    D = grasp_offset(demo, demo_tcp, _held_scene(slip, live_tcp, rng), live_tcp)
    assert errors(D, slip, np.zeros(3))[0] < 0.05 and errors(D, slip, np.zeros(3))[1] < 0.5
    same = grasp_offset(demo, demo_tcp, _held_scene(np.eye(4), live_tcp, rng), live_tcp)
    assert errors(same, np.eye(4), np.zeros(3))[0] < 0.05, "the same grasp, other points: no offset"

    empty = np.concatenate([demo[1500:], demo[1500:] + 0.001])  # the hand holds nothing
    assert np.array_equal(grasp_offset(empty, demo_tcp, empty, live_tcp), np.eye(4))
    far = yaw_about(0.0, np.zeros(3), np.array([0.0, 0.0, 0.03]))  # another object, not a slip
    assert np.array_equal(grasp_offset(demo, demo_tcp, _held_scene(far, live_tcp, rng), live_tcp), np.eye(4))


def _revolved(profile, rng, n=400, centre=(0.3, -0.2), arc=(-2.6, 2.6)) -> np.ndarray:
    """n points of the surface of revolution of ``profile`` (height -> radius) about the vertical through
    ``centre``, seen round ``arc`` (radians)."""
    theta, z = rng.uniform(*arc, n), rng.uniform(0.0, 0.14, n)
    r = profile(z)
    return np.column_stack([centre[0] + r * np.cos(theta), centre[1] + r * np.sin(theta), z])


def test_a_surface_of_revolution_stands_on_its_vertical_axis_and_nothing_else_does():
    """A tapered cup, a bottle with a shoulder and a jar with its lid's top are surfaces of revolution: their axis,
    to the millimetre, from points round part of them; a cube, a mug's handle, a flat wall and a cup lying on its
    side are none."""
    rng = np.random.default_rng(7)
    cup = _revolved(lambda z: 0.03 + 0.118 * z, rng)
    bottle = _revolved(lambda z: np.where(z < 0.08, 0.035, np.maximum(0.035 - 0.5 * (z - 0.08), 0.012)), rng)
    lid = np.column_stack([0.3 + rng.uniform(-0.03, 0.03, (300, 2)) * [1, 1], np.full(300, 0.14)])
    lid = lid[np.linalg.norm(lid[:, :2] - [0.3, 0.0], axis=1) < 0.035] + [0.0, -0.2, 0.0]
    jar = np.concatenate([_revolved(lambda z: np.full_like(z, 0.036), rng), lid])
    for name, points in (("cup", cup), ("bottle", bottle), ("jar", jar), ("sparse cup", cup[:60])):
        axis = vertical_axis(points)
        assert axis is not None and np.linalg.norm(axis - [0.3, -0.2]) < 1e-3, f"{name}: {axis}"
    cube = box_points((0.3, -0.2, 0.02), (0.02, 0.02, 0.02), rng)
    u, v = rng.uniform(-np.pi / 2, np.pi / 2, 80), rng.uniform(0, 2 * np.pi, 80)  # a half torus on the wall
    ring = 0.03 + 0.006 * np.cos(v)
    handle = np.column_stack([0.333 + ring * np.cos(u), -0.2 + 0.006 * np.sin(v), 0.07 + ring * np.sin(u)])
    mug = np.concatenate([_revolved(lambda z: np.full_like(z, 0.033), rng, n=300), handle])
    wall = np.column_stack([np.full(300, 0.3), rng.uniform(-0.1, 0.1, 300), rng.uniform(0.0, 0.1, 300)])
    lying = cup[:, [2, 1, 0]]  # its axis along x
    for name, points in (("cube", cube), ("mug", mug), ("wall", wall), ("lying cup", lying)):
        assert vertical_axis(points) is None, name
    assert vertical_axis(cup[:20]) is None, "too few points to tell"
