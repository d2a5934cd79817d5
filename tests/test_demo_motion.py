"""What ManiLong-Shot reads from the demo's own motion: how each routed action is carried (``policy.base.carried_by``:
gripper-only frames hold the live TCP, uncollision-checked motions repeat the demo's motion from the live gripper,
planned motions go by the region; the oracle follows the same rule) and, with ``--regions contact``, each region
(``registration.contact_region``)."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from manilong_ms.demos import load_demo
from manilong_ms.geometry import HALF_TURN, axis_turn, pose_matrix, yaw_about
from manilong_ms.labels import held_objects
from manilong_ms.observation import Observation
from manilong_ms.policy.base import (
    SYMMETRY_TURNS,
    Action,
    HandTurn,
    carried_by,
    demo_table,
    relative_pose,
    turned_about_object,
)
from manilong_ms.policy.oracle import OraclePolicy

TASK = "ManiLong-CloseJar-v1"


def _table(rows: list[tuple[np.ndarray, bool]]) -> TensorDict:
    """A demo table of frames whose TCP is the identity, each with its action pose and collision flag."""
    actions = torch.from_numpy(np.stack([a for a, _ in rows])).float()
    return TensorDict(
        dict(action=actions, tcp=torch.eye(4).repeat(len(rows), 1, 1), collision=torch.tensor([c for _, c in rows])),
        batch_size=[len(rows)],
    )


def test_the_carry_rule_reads_the_demos_motion():
    shifted = np.eye(4)
    shifted[2, 3] = -0.05
    turned = yaw_about(np.pi / 2, np.zeros(3), np.zeros(3))
    table = _table([(np.eye(4), True), (shifted, False), (shifted, True), (turned, True)])
    assert carried_by(table) == ["hold", "gripper", "region", "gripper"], "a turn in place goes with the gripper"
    with pytest.raises(ValueError, match="region"):
        relative_pose("region", np.eye(4), np.eye(4), shifted)


def test_a_relative_move_from_a_half_turned_hand_goes_the_demos_way():
    """An open gripper's goal may be reached half a turn about the approach axis; the swing of a door held by its
    handle must then still go down along the door's arc, not the mirrored way."""
    demo_tcp = yaw_about(0.3, np.zeros(3), np.zeros(3))
    demo_tcp[:3, 3] = [0.4, 0.1, 0.5]
    swing = yaw_about(0.2, np.zeros(3), np.zeros(3))
    swing[:3, 3] = [0.02, -0.03, -0.04]  # down and across the hand: not along its approach axis
    action = demo_tcp @ swing
    live_tcp = demo_tcp @ HALF_TURN
    np.testing.assert_allclose(relative_pose("gripper", live_tcp, demo_tcp, action, HALF_TURN), action @ HALF_TURN)
    mirrored = relative_pose("gripper", live_tcp, demo_tcp, action)
    assert np.linalg.norm(mirrored[:3, 3] - action[:3, 3]) > 0.05
    np.testing.assert_allclose(relative_pose("gripper", demo_tcp, demo_tcp, action, np.eye(4)), action)


def _turned(hand: HandTurn) -> bool:
    return bool(np.allclose(hand.offset, HALF_TURN, atol=1e-9))


def test_the_half_turn_is_read_from_where_each_executed_pose_was_reached():
    asked = yaw_about(0.5, np.zeros(3), np.zeros(3))
    hand = HandTurn()

    def executed(pose: np.ndarray) -> None:
        hand.executed(Action(pose=pose, gripper_open=True, collision=True))

    hand.observe(asked @ HALF_TURN)  # nothing executed yet: nothing to compare with
    np.testing.assert_allclose(hand.offset, np.eye(4))
    executed(asked)
    hand.observe(asked @ HALF_TURN)
    assert _turned(hand)
    np.testing.assert_allclose(hand.live(asked), asked @ HALF_TURN)
    executed(asked @ HALF_TURN)  # a pose asked in the live hand's form and reached so: still turned
    hand.observe(asked @ HALF_TURN)
    assert _turned(hand)
    executed(asked @ HALF_TURN)
    hand.observe(asked)  # reached as the other form: back to the demo's
    np.testing.assert_allclose(hand.offset, np.eye(4), atol=1e-9)


def test_a_plate_gripped_further_round_its_rim_is_still_lifted_straight_up():
    """The demo grips a standing plate's top rim and lifts it 7 cm straight up. The live plate stands where no hand
    reaches its top, so the hand reaches an equivalent gripping it 30 degrees further round (about the plate's face
    normal, its x axis); the tracker reads that turn from the reached TCP, and the lift made from it goes straight up
    with the hand keeping its grip, where the lift made in the turned hand's own frame would go 30 degrees askew."""
    plate = np.array([[0.0, 0.0, 1.0, 0.3], [1.0, 0.0, 0.0, 0.1], [0.0, 1.0, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0]])
    in_tcp = np.eye(4)
    in_tcp[:3, 3] = [0.0, 0.0, 0.06]  # the plate's centre 6 cm along the approach axis: the TCP is on its rim
    in_tcp[:3, :3] = plate[:3, :3]
    grip = plate @ np.linalg.inv(in_tcp)
    goals = turned_about_object(grip, in_tcp, (0, "x"))
    reached = goals[SYMMETRY_TURNS.index(np.radians(30))]
    np.testing.assert_allclose(reached @ in_tcp[:, 3], plate[:, 3], atol=1e-9)  # the plate stays where it is
    hand = HandTurn()
    hand.executed(Action(pose=grip, gripper_open=True, collision=True, equivalents=goals))
    hand.observe(reached)
    np.testing.assert_allclose(grip @ hand.offset, reached, atol=1e-9)
    lift = grip.copy()
    lift[2, 3] += 0.07
    lifted = relative_pose("gripper", reached, grip, lift, hand.offset)
    np.testing.assert_allclose(lifted[:3, 3] - reached[:3, 3], [0.0, 0.0, 0.07], atol=1e-9)
    np.testing.assert_allclose(lifted[:3, :3], reached[:3, :3], atol=1e-9)
    askew = relative_pose("gripper", reached, grip, lift)
    assert abs(askew[2, 3] - reached[2, 3] - 0.07) > 0.005
    hand.reset()
    np.testing.assert_allclose(hand.live(grip), grip)


def test_a_held_cups_equivalent_goals_turn_it_about_its_own_axis_where_it_is():
    """The other goals offered for a held cup keep the cup where the action puts it, its axis where it was, and
    turn it about that axis by each of the listed turns; the hand moves round it."""
    level = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    pose = yaw_about(0.7, np.zeros(3), np.array([0.3, -0.1, 0.4])) @ level  # a level hand, pointing turned
    grasp = np.linalg.inv(level) @ yaw_about(1.1, np.zeros(3), np.array([0.0, 0.0, -0.05]))  # the cup, upright
    grasp[:3, 3] = [0.01, -0.004, 0.036]  # its base's centre a little off the TCP's axis
    cup = pose @ grasp
    goals = turned_about_object(pose, grasp, (0, "z"))
    assert len(goals) == len(SYMMETRY_TURNS)
    for goal, turn in zip(goals, SYMMETRY_TURNS, strict=True):
        moved = goal @ grasp
        np.testing.assert_allclose(moved[:3, 3], cup[:3, 3], atol=1e-9)
        np.testing.assert_allclose(moved[:3, 2], cup[:3, 2], atol=1e-9)
        relative = cup[:3, :3].T @ moved[:3, :3]
        assert np.arctan2(relative[1, 0], relative[0, 0]) == pytest.approx(turn)
        assert np.linalg.norm(goal[:3, 3] - pose[:3, 3]) > 1e-3, "the hand goes round the cup"
    quarter = turned_about_object(pose, grasp, (4, "z"))  # a block: its quarter turns only
    np.testing.assert_allclose(np.stack(quarter), np.stack(goals[-2:]), atol=1e-12)
    assert turned_about_object(pose, grasp, None) == () and turned_about_object(pose, grasp, (2, "z")) == ()
    about_x = turned_about_object(pose, grasp, (0, "x"))[0]  # a disc turned about its face normal
    np.testing.assert_allclose(about_x @ grasp, cup @ axis_turn(SYMMETRY_TURNS[0], "x"), atol=1e-9)


@pytest.fixture(scope="module")
def demo(oneshot_data):
    return load_demo(oneshot_data(TASK) / TASK / "oneshot" / "episode_000000.h5")


def _moved_observation(demo, k: int, T: np.ndarray) -> Observation:
    """Demo frame ``k`` as a live observation of the scene and the arm moved by the rigid motion ``T``."""
    frame, step = demo.decisions[k], demo.decisions[k]["step"]
    tcp = pose_matrix(torch.from_numpy(demo.robot["tcp_pose"][step]).double()).numpy()
    xyz = (frame["xyz"].astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    return Observation(xyz, frame["rgb"], demo.robot["qpos"][step], T @ tcp, 0.08)


def _with_oracle(demo, **options):
    """ManiLong-Shot (with ``options``) and the oracle, both reset on ``demo``."""
    from manilong_ms.policy.manilong import ManiLongShotPolicy

    policy, oracle = ManiLongShotPolicy(**options), OraclePolicy()
    policy.reset(demo)
    oracle.reset(demo)
    return policy, oracle


@torch.no_grad()
def test_a_relative_move_repeats_the_demos_motion_from_the_live_gripper_without_perception(demo):
    policy, oracle = _with_oracle(demo)
    assert policy.carry == oracle.carry, "the method and the oracle carry the demo's frames alike"
    assert {"hold", "gripper", "region"} <= set(policy.carry)
    T = yaw_about(0.4, np.array([0.1, 0.0, 0.0]), np.array([0.13, -0.04, 0.0]))
    for carry in ("gripper", "hold"):
        k = policy.carry.index(carry)
        policy.route = lambda obs, k=k: k
        spent = {part: policy.perception[part] for part in ("matching", "registration")}
        action = policy.act(_moved_observation(demo, k, T))
        demo_pose = policy.demo["action" if carry == "gripper" else "tcp"][k].double().numpy()
        assert np.allclose(action.pose, T @ demo_pose, atol=1e-5), f"a {carry} frame moves with the gripper"
        assert action.gripper_open == bool(policy.demo["action_gripper_open"][k] > 0.5)
        assert {part: policy.perception[part] for part in spent} == spent, "no region was matched for it"


@torch.no_grad()
def test_without_relative_moves_every_action_is_carried_by_its_region(demo):
    from manilong_ms.policy.manilong import ManiLongShotPolicy

    policy = ManiLongShotPolicy(relative_moves=False)
    policy.reset(demo)
    assert policy.name == "manilong-no-relative-moves" and set(policy.carry) == {"region"}
    k = carried_by(policy.demo).index("gripper")
    policy.route = lambda obs: k
    policy.act(_moved_observation(demo, k, np.eye(4)))
    assert policy.perception["registration"] > 0.0, "the gripper frame's region was registered"


@torch.no_grad()
def test_the_contact_regions_are_the_objects_the_demos_motions_work_on(demo):
    """Read from the demo's cloud and motion alone, each region-carried frame's region is the object the
    simulator's segmentation names for it (the oracle's ground truth), whole."""
    policy, oracle = _with_oracle(demo, regions="contact")
    frames = [k for k in range(len(policy.regions)) if policy.carry[k] == "region"]
    assert frames
    for k in frames:
        frame = demo.decisions[k]
        name = oracle.region(k, set(frame["poses"]))
        ids = [i for i, (n, _) in demo.id_map.items() if n == name]
        truth = np.isin(frame["seg"][: policy.regions.shape[1]], ids)
        mask = policy.regions[k].numpy()
        assert (mask & truth).sum() / (mask | truth).sum() > 0.9, f"frame {k} ({frame['label']}): {name}"


@torch.no_grad()
def test_a_pick_is_told_where_the_demo_takes_what_it_picks(demo):
    """The lid's approach leads to the jar: registering the lid, the policy knows the jar is not it."""
    policy, oracle = _with_oracle(demo)
    picks = {k: j for k, j in enumerate(policy.destination) if j is not None}
    assert picks, "the lid is picked"
    for k, j in picks.items():
        assert policy.carry[k] == "region" and policy.demo["gripper_open"][k] > 0.5 > policy.demo["gripper_open"][j]
        names = [oracle.region(i, set(demo.decisions[i]["poses"])) for i in (k, j)]
        assert names[0] != names[1] and "jar" in names[1], names
    assert all(policy.destination[k] is None for k in range(len(policy.carry)) if policy.carry[k] != "region")


@torch.no_grad()
def test_positioning_brings_the_held_object_not_the_tcp_where_the_demos_went(demo):
    """A frame carried by its region while the hand holds the lid, which sits in the live hand 3.7 mm and 4.6 deg
    off the demo's: with positioning the action is the demo's corrected by that slip (``registration.grasp_offset``),
    so that the lid, not the TCP, goes where the demo's went; without, the TCP goes where the demo's went."""
    from manilong_ms.policy.manilong import ManiLongShotPolicy

    carry = carried_by(demo_table(demo))
    k = next(j for j, c in enumerate(carry) if c == "region" and held_objects(demo, demo.decisions[j]["step"]))
    obs = _moved_observation(demo, k, np.eye(4))
    (name,) = held_objects(demo, demo.decisions[k]["step"])
    held = np.isin(demo.decisions[k]["seg"], [i for i, (n, _) in demo.id_map.items() if n == name])
    slip = yaw_about(0.08, np.zeros(3), np.array([0.003, -0.002, 0.001]))
    moved = obs.tcp_pose @ slip @ np.linalg.inv(obs.tcp_pose)
    slipped = obs.xyz.astype(np.float64)
    slipped[held] = slipped[held] @ moved[:3, :3].T + moved[:3, 3]
    slipped_obs = Observation(slipped.astype(np.float32), obs.rgb, obs.qpos, obs.tcp_pose, 0.0)
    poses = {}
    for positioning in (True, False):
        policy = ManiLongShotPolicy(positioning=positioning)
        policy.reset(demo)
        policy.route = lambda obs: k
        for case, live in (("still", obs), ("slipped", slipped_obs)):
            policy.gripper_open = False
            poses[positioning, case] = policy.act(live).pose
    corrected = poses[False, "slipped"] @ np.linalg.inv(slip)
    assert np.abs(poses[True, "slipped"][:3, 3] - corrected[:3, 3]).max() < 1e-3, "the slip is taken out"
    assert np.abs(poses[True, "slipped"][:3, :3] - corrected[:3, :3]).max() < 0.01
    assert np.abs(poses[True, "still"][:3, 3] - poses[False, "still"][:3, 3]).max() < 1e-3, "no slip, no correction"


@torch.no_grad()
def test_the_oven_is_the_region_of_the_doors_push_and_of_the_trays_approach(oneshot_data):
    """PutTrayInOven's demo: the oven's body falls apart into fragments in the demo's 2048 points, and the tray (17
    of them, under the arm) is no segment. The region of the door's push (the hand closed on nothing beside the
    handle) and of the tray's approach is the oven, not a fragment of its floor 30-55 cm away."""
    from manilong_ms.policy.manilong import EMPTY_GRASP_BELOW, ManiLongShotPolicy

    task = "ManiLong-PutTrayInOven-v1"
    demo = load_demo(oneshot_data(task) / task / "oneshot" / "episode_000000.h5")
    policy = ManiLongShotPolicy(regions="contact")
    policy.reset(demo)
    oven = [i for i, (name, _) in demo.id_map.items() if name.startswith("oven_")]
    closed = policy.demo["gripper_open"] < 0.5
    pushing = closed & (policy.demo_opening < EMPTY_GRASP_BELOW)
    frames = [k for k in range(len(policy.regions)) if policy.carry[k] == "region" and k > 0]
    assert any(pushing[k] for k in frames) and any(not closed[k] for k in frames)
    for k in frames:
        seg = demo.decisions[k]["seg"][: policy.regions.shape[1]]
        mask = policy.regions[k].numpy()
        assert mask.sum() > 1000 and np.isin(seg[mask], oven).mean() > 0.95, f"frame {k}: {int(mask.sum())} points"


@torch.no_grad()
def test_a_lid_is_grasped_facing_the_robot_as_in_the_demo_however_it_turned(demo):
    """CloseJar's lid and jar are surfaces of revolution: how far one turned about its axis cannot be seen, so the
    grasp keeps the demo's bearing from the robot's base. Spun about its own axis, the lid is gripped as in the
    demo; the scene turned about the robot's base turns the grasp with it; the turned grasps offered where that one
    cannot be reached go round the lid's axis. Once gripped, the lid's axis is known in the hand."""
    from manilong_ms.policy.manilong import ManiLongShotPolicy
    from manilong_ms.tasks.base import ROBOT_BASE

    policy = ManiLongShotPolicy()
    policy.reset(demo)
    regions = [k for k in range(len(policy.axes)) if policy.carry[k] == "region"]
    assert regions and all(policy.axes[k] is not None for k in regions), "the lid's grasp and the jar's place"
    k = regions[0]
    closed = [i for i in range(len(policy.axes)) if policy.demo["gripper_open"][i] < 0.5]
    assert closed and all(policy.held_axes[i] is None for i in range(len(policy.axes)) if i not in closed)
    for i in closed:  # the lid, gripped from above at its centre: its axis is the TCP's approach line
        assert np.linalg.norm(policy.held_axes[i][:2, 3]) < 0.005, f"frame {i}: {policy.held_axes[i][:3, 3]}"
    lid = next(n for n in demo.decisions[k]["poses"] if n.startswith("jar_lid"))
    axis = policy.axes[k][:3, 3]
    assert np.linalg.norm(axis[:2] - demo.decisions[k]["poses"][lid][:2]) < 0.004, "the lid's axis"
    demo_action = policy.demo["action"][k].double().numpy()
    base = np.asarray(ROBOT_BASE.p, np.float64)
    policy.route = lambda obs: k
    for T, expected in (
        (yaw_about(1.2, axis, axis), demo_action),  # spun about the lid's own axis: nothing to see
        (yaw_about(0.5, base, base), yaw_about(0.5, base, base) @ demo_action),
    ):
        action = policy.act(_moved_observation(demo, k, T))
        assert np.linalg.norm(action.pose[:3, 3] - expected[:3, 3]) < 0.005
        assert np.degrees(np.arccos(np.clip((np.trace(expected[:3, :3].T @ action.pose[:3, :3]) - 1) / 2, -1, 1))) < 3
        live_axis = T[:3, :3] @ axis + T[:3, 3]
        for turned, turn in zip(action.equivalents, SYMMETRY_TURNS, strict=True):
            about_axis = yaw_about(turn, live_axis, live_axis)
            np.testing.assert_allclose(turned[:3, :3], about_axis[:3, :3] @ action.pose[:3, :3], atol=1e-9)
            np.testing.assert_allclose(turned[:3, 3], (about_axis @ action.pose)[:3, 3], atol=0.003)
        policy.reset(demo)
        policy.route = lambda obs: k
