"""The shoebox and the shoes (``assets/shoebox.py``) and the layout of PutShoesInBox / TakeShoesOutOfBox (what the
contract tests do not check: that the shoe is a closed concave mesh whose opening the decomposition keeps open and
that the hand can grasp, that the lid turns up and back about the box's back edge and stays open past vertical,
where the shoes start, and that the slots and the success volumes fit the box)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
import trimesh
from mani_skill.utils.structs.pose import Pose

import manilong_ms.tasks  # noqa: F401
from manilong_ms.agents.xarm7 import GRIPPER_OPEN
from manilong_ms.assets.shoebox import (
    BOX_HEIGHT,
    BOX_WIDTH,
    FLOOR_TOP,
    HINGE,
    INNER_HALF,
    INSOLE,
    LID_DEPTH,
    LID_LIMITS,
    OPENING_CENTER,
    SHOE_LENGTH,
    SHOE_SIDES,
    TAB_RADIUS,
    base_boxes,
    lid_boxes,
    shoe,
    shoe_mesh,
)
from manilong_ms.tasks.base import points_in_frame, points_to_world
from manilong_ms.tasks.long_horizon.put_shoes_in_box import TABLE_XY_RANGE, TABLE_YAW_RANGE
from manilong_ms.tasks.long_horizon.take_shoes_out_of_box import BOX_SLOT_RANGE, BOX_SLOT_YAW
from manilong_ms.tasks.sampling import yaw_of
from manilong_ms.tasks.shoebox_scene import BOX_TURN, BOX_XY, BOX_XY_RANGE, IN_BOX, ON_TABLE, OUT_TOP, OUT_X, OUT_Y

HAND_HALF_LENGTH = 0.104  # the hand's reach either side of the TCP along its closing axis (its collision mesh)
FINGER = 0.015  # a finger's thickness along the closing axis


@pytest.fixture(scope="module")
def env():
    e = gym.make("ManiLong-PutShoesInBox-v1", obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _in_hull(piece: trimesh.Trimesh, point) -> bool:
    hull = piece.convex_hull
    return bool((np.einsum("ij,ij->i", hull.face_normals, point - hull.triangles[:, 0]) <= 1e-9).all())


@pytest.mark.parametrize("side", SHOE_SIDES)
def test_the_shoe_is_a_closed_concave_mesh_whose_opening_the_decomposition_keeps_open(side):
    mesh = shoe_mesh(side)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert mesh.volume < 0.8 * mesh.convex_hull.volume, "concave: the foot opening is a pocket"
    s = shoe(side)
    pieces = [trimesh.load(p, force="mesh") for p in s.parts]
    assert len(pieces) > 3 and all(p.is_convex for p in pieces)
    assert s.volume == pytest.approx(mesh.volume, rel=0.1)
    opening = [OPENING_CENTER - SHOE_LENGTH / 2, 0.0, INSOLE + 0.03]  # in the foot opening, 3 cm over the insole
    toe = [0.07, 0.0, 0.02]
    assert not any(_in_hull(p, opening) for p in pieces), "the decomposition filled the opening"
    assert any(_in_hull(p, toe) for p in pieces)
    lo, hi = s.bounds
    assert hi[0] - lo[0] == pytest.approx(0.213, abs=0.002) and hi[1] - lo[1] < 0.07 and hi[2] < 0.076
    assert lo[2] == pytest.approx(0.0, abs=1e-6), "the shoe frame's origin is on the underside"


def test_the_left_shoe_is_the_right_one_mirrored_and_the_hand_grasps_either_across_its_middle():
    left, right = shoe("left"), shoe("right")
    np.testing.assert_allclose(left.center_of_mass, right.center_of_mass * [1, -1, 1], atol=1e-6)
    assert left.volume == pytest.approx(right.volume, rel=1e-6)
    for s in (left, right):
        assert abs(s.grasp[0] - s.center_of_mass[0]) < 1e-6, "over the centre of mass"
        assert 2 * GRIPPER_OPEN - s.grasp_width > 0.02, "1 cm clear of either finger as the hand closes"
        assert 0.02 < s.grasp[2] < s.bounds[1, 2] - 0.02, "the pads on the wall, the fingertips over the sole"


def test_the_box_is_open_at_the_top_and_the_lid_covers_it():
    (_, floor, _), *walls = base_boxes()
    assert floor[2] * 2 == pytest.approx(FLOOR_TOP)
    top = max(c[2] + h[2] for _, h, c in walls)
    assert top == pytest.approx(BOX_HEIGHT)
    plate = dict((part, (h, c)) for part, h, c in lid_boxes())["plate"]
    (hx, hy, _), (cx, _, _) = plate
    assert cx + hx == pytest.approx(0.0) and 2 * hx == LID_DEPTH and 2 * hy == BOX_WIDTH, "hinged at its back edge"
    assert HINGE[0] - LID_DEPTH < -INNER_HALF[0] - 0.01, "it overhangs the front wall"
    assert LID_LIMITS == (0.0, 2.37)


def test_the_lid_turns_up_about_the_back_edge_and_stays_open_past_vertical(env):
    u = env.unwrapped
    env.reset(seed=0)
    names = [j.name for j in u.box.active_joints]
    assert names == ["shoebox_lid_joint"]
    np.testing.assert_allclose(u.box.get_qlimits()[0, 0].tolist(), LID_LIMITS, atol=1e-6)
    assert float(u.lid_angle()[0]) == 0.0, "closed at the start"
    u._set_lid(math.pi / 2)
    edge = points_to_world(u.lid.pose, torch.tensor([[-LID_DEPTH, 0.0, 0.0]]))  # the front edge's middle
    np.testing.assert_allclose(
        points_in_frame(u.box.pose, edge)[0, 0].numpy(), [HINGE[0], 0.0, HINGE[2] + LID_DEPTH], atol=1e-4
    )
    away = u.box.pose.raw_pose.clone()
    away[:, 0] += 0.25  # the lid's arc clear of the hand at rest
    u.box.set_pose(Pose.create(away))
    hold = torch.cat([u.agent.robot.get_qpos()[0, :7], torch.ones(1)])
    u._set_lid(math.radians(95))
    for _ in range(60):
        env.step(hold)
    assert float(u.lid_angle()[0]) == pytest.approx(LID_LIMITS[1], abs=0.02), "past vertical it falls open"
    u._set_lid(math.radians(80))
    for _ in range(40):
        env.step(hold)
    assert float(u.lid_angle()[0]) < 0.05, "short of vertical it falls shut"


def test_the_shoes_start_on_the_table_beside_the_box_within_the_ranges(env):
    u = env.unwrapped
    for seed in range(10):
        env.reset(seed=seed)
        box = u.box.pose
        p, yaw = box.p[0].numpy(), yaw_of(box.q[0].numpy())
        assert (
            all(abs(p[i] - BOX_XY[i]) <= BOX_XY_RANGE[i] + 1e-6 for i in (0, 1))
            and BOX_TURN[0] - 1e-6 <= -yaw <= BOX_TURN[1] + 1e-6
        )
        for k, (x, y, slot_yaw) in enumerate(ON_TABLE):
            local = points_in_frame(box, u.shoes[k].pose.p[:, None])[0, 0].numpy()
            assert abs(local[0] - x) <= TABLE_XY_RANGE[0] + 1e-5 and abs(local[1] - y) <= TABLE_XY_RANGE[1] + 1e-5
            assert local[2] == pytest.approx(0.0, abs=1e-5), "lying on the table"
            turn = (yaw_of(u.shoes[k].pose.q[0].numpy()) - yaw - slot_yaw + math.pi) % (2 * math.pi) - math.pi
            assert abs(turn) <= TABLE_YAW_RANGE + 1e-5
        assert not u.shoes_in_box().any() and u.shoes_out_of_box().all(), "where TakeShoesOutOfBox puts them"


def _corners(x: float, y: float, yaw: float, s) -> np.ndarray:
    """The corners of shoe ``s``'s footprint at (x, y, yaw) in the box frame."""
    lo, hi = s.bounds[:, :2]
    c, d = math.cos(yaw), math.sin(yaw)
    return np.array([[x + c * a - d * b, y + d * a + c * b] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])])


def test_the_slots_fit_the_box_and_the_hand_and_lie_in_the_success_volumes():
    for k, side in enumerate(SHOE_SIDES):
        s = shoe(side)
        x, y, yaw = IN_BOX[k]
        for dx, dy, turn in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
            at = (x + dx * BOX_SLOT_RANGE[0], y + dy * BOX_SLOT_RANGE[1], yaw + turn * BOX_SLOT_YAW)
            assert (np.abs(_corners(*at, s)) < np.array(INNER_HALF) - 0.005).all(), "5 mm clear of the walls"
            grasp_y = at[1] + s.grasp[1]
            assert abs(grasp_y) + HAND_HALF_LENGTH < INNER_HALF[1] - 0.005, "the hand fits between the side walls"
        inner_finger = abs(y + s.grasp[1]) - GRIPPER_OPEN - FINGER  # the open finger nearer the centre line
        other_edge = abs(IN_BOX[1 - k][1]) - shoe(SHOE_SIDES[1 - k]).bounds[1, 1]
        assert inner_finger + other_edge - 2 * BOX_SLOT_RANGE[1] > 0.005, "the open finger clears the other shoe"
        com = np.array([x, y, FLOOR_TOP + s.center_of_mass[2]])
        assert (np.abs(com[:2]) < INNER_HALF).all() and com[2] < BOX_HEIGHT
        tx, ty, tyaw = ON_TABLE[k]
        assert OUT_X[0] + 0.05 < tx < OUT_X[1] - 0.05 and OUT_Y[0] + 0.05 < abs(ty) < OUT_Y[1] - 0.05
        assert s.center_of_mass[2] < OUT_TOP
        for turn in (-TABLE_YAW_RANGE, TABLE_YAW_RANGE):
            near = np.abs(_corners(tx, ty, tyaw + turn, s)[:, 1]).min() - TABLE_XY_RANGE[1]
            assert near - BOX_WIDTH / 2 > 0.005, "a shoe on the table keeps clear of the box"
    assert OUT_Y[0] > BOX_WIDTH / 2, "the out-of-box volume starts beyond the box's side walls"
    assert TAB_RADIUS > LID_DEPTH


def test_the_success_volumes_ride_with_the_box(env):
    u = env.unwrapped
    env.reset(seed=0)
    for k, (x, y, yaw) in enumerate(IN_BOX):
        u._put_shoe(k, x, y, FLOOR_TOP, yaw)
    assert u.shoes_in_box().all() and not u.shoes_out_of_box().any()
    moved = u.box.pose.raw_pose.clone()
    moved[:, 0] += 0.3  # the box 30 cm further off; the shoes stay where they were
    u.box.set_pose(Pose.create(moved))
    assert not u.shoes_in_box().any() and not u.shoes_out_of_box().any(), "the volumes moved with the box"
    for k, (x, y, yaw) in enumerate(ON_TABLE):
        u._put_shoe(k, x, y, 0.0, yaw)
    assert u.shoes_out_of_box().all() and not u.shoes_in_box().any()
