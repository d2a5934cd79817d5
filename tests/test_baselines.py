"""The baselines: the privileged oracle (the execution pipeline's ceiling) and IMOP's keyframes and in-order steps."""

import dataclasses

import numpy as np
import pytest
import torch
from signals import synthetic

from manilong_ms.datasets import env_and_planner
from manilong_ms.decompose import keyframes
from manilong_ms.demos import DemoError, load_demo
from manilong_ms.eval.protocol import Protocol
from manilong_ms.eval.rollout import gripper_command, run_episode
from manilong_ms.geometry import HALF_TURN, axis_turn, pose_array_matrix, pose_gap, pose_matrix, yaw_shift
from manilong_ms.labels import held_objects
from manilong_ms.observation import Observation, Segmentation
from manilong_ms.policy import policy_factory
from manilong_ms.policy.imop import ImopPolicy, keyframe_decisions
from manilong_ms.policy.oracle import MIN_PAIRS, OraclePolicy, symmetric_equivalent
from manilong_ms.policy.replay import ReplayPolicy
from manilong_ms.tasks import TASKS

STACK, DRAWER = "ManiLong-StackBlocks-v1", "ManiLong-PutItemInDrawer-v1"


@pytest.fixture(scope="module")
def demos(oneshot_data):
    return {task: oneshot_data(task) / task / "oneshot" / "episode_000000.h5" for task in (STACK, DRAWER)}


def test_keyframes_are_gripper_changes_stops_and_the_end():
    command, _, qvel, events = synthetic([(20, 6, 15), (20, 6, 15)])
    found = keyframes(command, qvel)
    is_open = np.concatenate([[True], command >= 0])
    changes = [t for t in range(1, len(is_open)) if is_open[t] != is_open[t - 1]]
    assert len(changes) == 4 and set(changes) <= set(found), "every gripper change is a keyframe"
    assert found[-1] == len(command), "the last frame is a keyframe"
    stops = [t for t in found if t not in changes and t != len(command)]
    assert stops and all(np.allclose(qvel[t], 0, atol=0.1) for t in stops), "the others are where the arm stops"
    moving = np.full((len(command) + 1, 7), 0.5)
    assert keyframes(np.ones(len(command)), moving) == [len(command)], "a steady motion has only its end"
    with pytest.raises(ValueError, match="signals disagree"):
        keyframes(command, qvel[:-3])


def test_policies_are_known_by_name_and_unknown_ones_are_rejected():
    assert policy_factory("oracle") is OraclePolicy and OraclePolicy.privileged
    assert not ImopPolicy.privileged and not ImopPolicy.routes
    with pytest.raises(ValueError, match="unknown policy 'perfect'"):
        policy_factory("perfect")


def test_the_registry_is_the_one_list_of_policies():
    from manilong_ms.policy import POLICIES, PRIVILEGED, PolicyOptions, register_policy
    from manilong_ms.policy.base import POLICY_CLASSES

    assert POLICIES == tuple(POLICY_CLASSES) and set(POLICIES) >= {"manilong", "imop", "replay", "oracle"}
    assert PRIVILEGED == ("oracle",)
    with pytest.raises(ValueError, match="'replay' is already registered"):
        register_policy(type("Again", (ReplayPolicy,), {"name": "replay"}))
    make = policy_factory("manilong", PolicyOptions(positioning=False, estimator="learned"))
    assert make.keywords == dict(
        positioning=False, decompose="rules", estimator="learned", relative_moves=True, regions="contact"
    )
    assert PolicyOptions().estimator == "registration", "ManiLong-Shot registers its regions unless told otherwise"
    with pytest.raises(TypeError, match="privileged"):
        OraclePolicy().act(None)


@pytest.mark.slow
def test_demos_record_their_variation_and_evaluation_layouts_keep_it(demos):
    demo = load_demo(demos[DRAWER])
    assert set(demo.reset_options) == {"variation"}
    assert all("poses" in f and "item" in f["poses"] for f in demo.decisions)
    env, planner = env_and_planner(DRAWER, video=False)
    for trial in range(3):
        run_episode(env, planner, policy_factory("replay")(), demo, DRAWER, 0, trial, Protocol(1, 3, budget=1))
        assert int(env.unwrapped.variation[0]) == demo.reset_options["variation"]


@pytest.mark.slow
def test_the_oracle_regions_are_the_objects_each_motion_works_on(demos):
    oracle = OraclePolicy()
    demo = load_demo(demos[STACK])
    oracle.reset(demo)
    labels = [f["label"] for f in demo.decisions]
    names = set(demo.decisions[0]["poses"])
    for k in range(4):
        assert oracle.region(labels.index(f"above_cube_{k}"), names) == f"target_cube_{k}"
        expected = "target_pad" if k == 0 else f"target_cube_{k - 1}"
        assert oracle.region(labels.index(f"above_pad_{k}"), names) == expected


@pytest.mark.slow
def _moved_scene(demo, oracle: OraclePolicy, k: int, T: np.ndarray, keep=None) -> tuple[Observation, Segmentation]:
    """Demo frame ``k`` with the whole scene moved by ``T``, as a live observation; ``keep``: which points stay."""
    frame = demo.decisions[k]
    xyz = frame["xyz"].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    keep = np.ones(len(xyz), dtype=bool) if keep is None else keep
    poses = {}
    for name, p in frame["poses"].items():
        moved = T @ pose_matrix(torch.from_numpy(p)).numpy()
        w, x, y, z = _quat(moved[:3, :3])
        poses[name] = np.array([*moved[:3, 3], w, x, y, z])
    tcp = T @ oracle.table["tcp"][k].double().numpy()
    obs = Observation(xyz[keep].astype(np.float32), frame["rgb"][keep], np.zeros(9), tcp, 0.08)
    return obs, Segmentation(frame["seg"][keep], demo.id_map, poses)


def test_the_oracle_pose_follows_a_rigid_motion_of_the_scene(demos):
    """Move the whole demo scene by a known yaw and shift: the oracle's action moves with it (equivariance)."""
    oracle = OraclePolicy()
    demo = load_demo(demos[STACK])
    oracle.reset(demo)
    k = [f["label"] for f in demo.decisions].index("above_cube_1")
    T = yaw_shift(torch.tensor([0.6], dtype=torch.float64), torch.tensor([[0.05, -0.03]], dtype=torch.float64))[0]
    T = T.numpy()
    oracle.decision = k
    action = oracle.act(*_moved_scene(demo, oracle, k, T))
    expected = T @ oracle.table["action"][k].double().numpy()
    assert oracle.references[-1] == "target_cube_1:pairs"
    assert np.abs(action.pose[:3, 3] - expected[:3, 3]).max() < 2e-3
    assert np.allclose(action.pose[:3, :3], expected[:3, :3], atol=5e-3)
    # where the live cloud shows only a strip of the cube, its pairs cannot fix the rotation: the true motion serves
    frame = demo.decisions[k]
    xyz = frame["xyz"].astype(np.float64)
    cube = np.isin(frame["seg"], [i for i, (n, _) in demo.id_map.items() if n == "target_cube_1"])
    band = (np.abs(xyz[:, 0] - np.median(xyz[cube, 0])) < 0.008) & (np.abs(xyz[:, 2] - xyz[cube, 2].max()) < 0.004)
    strip = ~cube | band  # a band 1.6 cm wide across the cube's top face: rank 2, spread across it under 1 cm
    assert 2 * MIN_PAIRS <= (cube & strip).sum() < cube.sum() / 4
    oracle.decision = k
    action = oracle.act(*_moved_scene(demo, oracle, k, T, strip))
    assert oracle.references[-1] == "target_cube_1:pose"
    np.testing.assert_allclose(action.pose, expected, atol=1e-6)
    # a demo recorded without the object poses cannot drive the oracle
    frames = [{key: v for key, v in f.items() if key != "poses"} for f in demo.decisions]
    stripped = dataclasses.replace(demo, decisions=frames)
    with pytest.raises(DemoError, match="object poses"):
        OraclePolicy().reset(stripped)


@pytest.mark.slow
def test_a_symmetric_region_keeps_its_true_turn_where_the_layout_sets_it(demos, monkeypatch):
    """Turn the scene by 0.6 rad plus a quarter turn: the cube the open hand goes to looks as it did turned by 0.6
    rad, so the oracle's hand turns by 0.6 rad over it; where the task says the layout sets the cubes' turn with
    the scene (``layout_spins``: a chess piece beside its home square), the hand turns with the whole scene."""
    demo = load_demo(demos[STACK])
    k = [f["label"] for f in demo.decisions].index("above_cube_1")
    T = yaw_shift(
        torch.tensor([0.6 + np.pi / 2], dtype=torch.float64), torch.tensor([[0.05, -0.03]], dtype=torch.float64)
    )
    T = T[0].numpy()
    oracle = OraclePolicy()
    oracle.reset(demo)
    demo_action = oracle.table["action"][k].double().numpy()
    poses = {}
    for spins in ((), ("target_cube_*",)):
        monkeypatch.setattr(TASKS[STACK], "layout_spins", spins)
        oracle.reset(demo)
        oracle.decision = k
        poses[spins] = oracle.act(*_moved_scene(demo, oracle, k, T)).pose
    quarter = np.eye(4)
    quarter[:2, :2] = [[0.0, 1.0], [-1.0, 0.0]]  # a quarter turn back about the vertical
    for spins, turn in (((), quarter @ T), (("target_cube_*",), T)):
        expected = turn @ demo_action
        assert np.abs(poses[spins][:3, 3] - (T @ demo_action)[:3, 3]).max() < 2e-3, "over the cube either way"
        assert np.allclose(poses[spins][:3, :3], expected[:3, :3], atol=0.02), spins  # a quarter turn: 1


@pytest.mark.slow
def test_a_symmetric_object_is_put_down_with_the_hand_standing_as_the_demos(demos):
    """The hand carrying a cube to the stack is turned about the vertical, the cube with it, the stack as in the
    demo: the quarter-turn symmetric cube goes down turned so that the hand stands over the stack as the demo's does,
    or half turned (the fingers open along the same line), whichever is the lesser turn: turned by 80 degrees, the
    hand turns back to the demo's stance, not 10 degrees short of it (BlockPyramid's fingers, opened along the row,
    pushed the cubes placed before apart); turned by 100, on to the half turn."""
    demo = load_demo(demos[STACK])
    k = [f["label"] for f in demo.decisions].index("above_pad_1")
    oracle = OraclePolicy()
    oracle.reset(demo)
    assert "target_cube_1" in held_objects(demo, demo.decisions[k]["step"])
    tcp = oracle.table["tcp"][k].double().numpy()
    demo_place = oracle.table["action"][k].double().numpy()
    held = pose_array_matrix(demo.decisions[k]["poses"]["target_cube_1"])
    for spin, stance in ((0.0, 0.0), (80.0, 0.0), (100.0, 180.0), (-100.0, 180.0)):
        about = np.eye(4)
        about[:3, 3] = tcp[:3, 3]
        T = about @ axis_turn(np.radians(spin)) @ np.linalg.inv(about)  # the hand and the cube turned about the TCP
        oracle.reset(demo)
        oracle.decision = k
        obs, seg = _moved_scene(demo, oracle, k, np.eye(4))
        w, x, y, z = _quat((T @ held)[:3, :3])
        poses = {**seg.poses, "target_cube_1": np.array([*(T @ held)[:3, 3], w, x, y, z])}
        action = oracle.act(dataclasses.replace(obs, tcp_pose=T @ tcp), Segmentation(seg.ids, seg.id_map, poses))
        metres, degrees = pose_gap(action.pose, demo_place)
        assert metres < 0.002 and abs(degrees - stance) < 2, (spin, metres, degrees)


def test_the_oracle_forgets_the_hands_offset_only_where_a_new_grasp_starts(demos):
    """The hand's offset from the demo's form (here half a turn, as after a handle gripped turned) starts afresh at
    a region move with the gripper open, a new grasp planned from the demo's form; it stays at one with the gripper
    closed, where the planner is offered the one form the hand is in, even with nothing held (the closed hand that
    pushes an oven door down: here the cube carried to the stack, its pose left out of the live scene)."""
    demo = load_demo(demos[STACK])
    oracle = OraclePolicy()
    oracle.reset(demo)
    region = [k for k, carry in enumerate(oracle.carry) if carry == "region"]
    opened = next(k for k in region if oracle.table["gripper_open"][k] > 0.5)
    closed = next(k for k in region if oracle.table["gripper_open"][k] < 0.5)
    for k, offset in ((closed, HALF_TURN), (opened, np.eye(4))):
        oracle.reset(demo)
        oracle.hand_turn.offset = HALF_TURN.copy()
        oracle.decision = k
        obs, seg = _moved_scene(demo, oracle, k, np.eye(4))
        held = held_objects(demo, demo.decisions[k]["step"])
        oracle.act(obs, Segmentation(seg.ids, seg.id_map, {n: p for n, p in seg.poses.items() if n not in held}))
        np.testing.assert_allclose(oracle.hand_turn.offset, offset)


def test_a_symmetric_objects_spin_is_no_part_of_the_oracles_ground_truth():
    """A cup (any turn) spun by 1 rad is the cup as the demo had it, where it stands now; a cube (quarter turns) spun
    by 100 degrees is a cube spun by 10; an object without symmetry keeps its pose."""

    def spun(angle: float, xyz) -> np.ndarray:
        pose = np.eye(4)
        pose[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
        pose[:3, 3] = xyz
        return pose

    demo = spun(0.3, [0.1, 0.2, 0.0])
    cup = symmetric_equivalent(spun(1.3, [0.3, -0.1, 0.0]), demo, (0, "z"))
    np.testing.assert_allclose(cup[:3, :3], demo[:3, :3], atol=1e-9)
    np.testing.assert_allclose(cup[:3, 3], [0.3, -0.1, 0.0])
    cube = symmetric_equivalent(spun(0.3 + np.radians(100), [0.0, 0.0, 0.0]), demo, (4, "z"))
    np.testing.assert_allclose(cube, spun(0.3 + np.radians(10), [0.0, 0.0, 0.0]), atol=1e-9)
    plain = spun(1.3, [0.3, -0.1, 0.0])
    assert symmetric_equivalent(plain, demo, None) is plain
    upright = np.array([[0.0, 0.0, 1.0, 0.2], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0]])
    plate = symmetric_equivalent(upright @ axis_turn(0.8, "x"), upright, (0, "x"))  # a disc about its face normal
    np.testing.assert_allclose(plate, upright, atol=1e-9)
    assert not np.allclose(symmetric_equivalent(upright @ axis_turn(0.8, "x"), upright, (0, "z")), upright)


def _quat(R: np.ndarray) -> tuple[float, float, float, float]:
    import roma

    x, y, z, w = roma.rotmat_to_unitquat(torch.from_numpy(R)).tolist()
    return w, x, y, z


@pytest.mark.slow
@pytest.mark.parametrize("task", [STACK])  # the drawer task: test_the_oracle_turns_the_hand_in_place_where_...
def test_the_oracle_solves_new_layouts(demos, task):
    """With perception replaced by ground truth, planning and execution must carry the demo to success."""
    env, planner = env_and_planner(task, video=False)
    demo = load_demo(demos[task])
    results = [run_episode(env, planner, OraclePolicy(), demo, task, 0, t, Protocol(1, 3)) for t in range(3)]
    # 2 of 3: the stored run's rate is 97 %, and the rare plans that fall back to RRT-Connect are not seeded
    assert sum(r.success for r in results) >= 2, [r.failure for r in results]


@pytest.mark.slow
def test_the_oracle_turns_the_hand_in_place_where_the_demo_did(oneshot_data):
    """The drawer solvers' ready move turns the hand at the rest position: carried by the chest it lands wherever
    the chest moved (out of reach for the bottom drawer on most layouts); relative to the gripper it stays put."""
    demo = load_demo(oneshot_data(DRAWER, "variations") / DRAWER / "variations" / "episode_000000.h5")
    assert demo.reset_options == {"variation": 0} and demo.decisions[0]["label"] == "ready"
    env, planner = env_and_planner(DRAWER, video=False)
    results, references = [], []
    for t in range(3):
        oracle = OraclePolicy()
        results.append(run_episode(env, planner, oracle, demo, DRAWER, 0, t, Protocol(1, 3)))
        references.append(oracle.references[0])
        rest = oracle.table["tcp"][0].double().numpy()[:3, 3]  # every layout resets the arm to the same rest pose
        assert np.allclose(np.array(results[-1].actions[0]["pose"])[:3, 3], rest, atol=0.005), "the hand turns in place"
    assert references == ["gripper"] * 3
    assert sum(r.success for r in results) >= 2, [r.failure for r in results]


@pytest.mark.slow
def test_imop_steps_through_the_keyframes_in_order_and_then_stops(demos):
    demo = load_demo(demos[DRAWER])
    frames = keyframe_decisions(demo)
    assert frames[0] == 0 and frames[-1] == len(demo.decisions) - 1 and frames == sorted(set(frames))
    env, planner = env_and_planner(DRAWER, video=False)
    imop = ImopPolicy()
    assert imop.name == "imop" and not hasattr(imop, "router_net") and not imop.positioning
    assert imop.estimator == "learned", "the IMOP recipe matches with the learned matcher"
    assert imop.region_source == "network", "and takes its regions from the region network"
    imop.reset(demo)
    env.reset(seed=5, options=demo.reset_options)
    obs, _ = env.unwrapped.observe()
    steps = [imop.act(obs).demo_step for _ in range(len(frames) - 1)]
    assert steps == list(range(len(frames) - 1))
    assert imop.act(obs) is None


def test_the_policies_send_the_demos_own_gripper_command(demos):
    """A demo that opens the fingers part way (SetupChess's 4 cm) is repeated with that opening, not a full one: the
    demo's open commands scaled to 0.2 reach the replay policy's actions and what the rollout sends."""
    demo = load_demo(demos[STACK])
    commands = demo.robot["gripper_command"]
    demo.robot["gripper_command"] = np.where(commands > 0, 0.2, commands).astype(commands.dtype)
    replay = ReplayPolicy()
    replay.reset(demo)
    sent = [gripper_command(a) for a in iter(lambda: replay.act(None), None)]
    assert set(np.round(sent, 3)) == {0.2, -1.0}
