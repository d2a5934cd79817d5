"""ManiLong-Shot's routing follows the demonstration: the router's scores combined with the demo's order and the
gripper's state (``ManiLongShotPolicy.route_prior``)."""

import numpy as np
import pytest
import torch

from manilong_ms.demos import load_demo
from manilong_ms.geometry import pose_matrix
from manilong_ms.observation import Observation
from manilong_ms.policy.base import Action
from manilong_ms.policy.manilong import EMPTY_GRASP_BELOW

TASK = "ManiLong-CloseJar-v1"


@pytest.fixture(scope="module")
def policy(oneshot_data):
    from manilong_ms.policy.manilong import ManiLongShotPolicy

    demo = load_demo(oneshot_data(TASK) / TASK / "oneshot" / "episode_000000.h5")
    policy = ManiLongShotPolicy()
    policy.reset(demo)
    policy.demo_record = demo
    return policy


def _observation(demo, k: int, opening: float) -> Observation:
    frame, step = demo.decisions[k], demo.decisions[k]["step"]
    return Observation(
        xyz=frame["xyz"],
        rgb=frame["rgb"],
        qpos=demo.robot["qpos"][step],
        tcp_pose=pose_matrix(torch.from_numpy(demo.robot["tcp_pose"][step]).double()).numpy(),
        gripper_opening=opening,
    )


def _executed(policy, k: int, gripper_open: bool) -> None:
    policy.follow(
        Action(np.eye(4), gripper_open=gripper_open, collision=bool(policy.demo["collision"][k]), demo_step=k)
    )


def _closing_frame(policy) -> int:
    table = policy.demo
    return next(j for j in range(len(table)) if table["gripper_open"][j] > 0.5 > table["action_gripper_open"][j])


@torch.no_grad()
def test_routing_walks_through_the_demonstration_in_order(policy):
    demo = policy.demo_record
    policy.reset(demo)
    routed = []
    for k in range(policy.steps - 1):
        routed.append(
            policy.route(_observation(demo, k, float(demo.robot["gripper_opening"][demo.decisions[k]["step"]])))
        )
        _executed(policy, k, bool(policy.demo["action_gripper_open"][k] > 0.5))
    assert routed == list(range(policy.steps - 1))


def test_a_confident_router_does_not_override_the_order_but_chooses_where_the_gripper_rules_it_out(policy, monkeypatch):
    demo = policy.demo_record
    policy.reset(demo)
    monkeypatch.setattr(policy.router_net, "score", lambda *a: torch.arange(policy.steps)[None].float() * 100.0)
    obs = _observation(demo, 0, 0.08)
    assert policy.route(obs) == 0, "hundreds of nats for a later frame do not outweigh the order"
    closing = _closing_frame(policy)
    _executed(policy, closing, gripper_open=True)  # the grasp's frame executed, the gripper open again
    allowed = torch.isfinite(policy.route_prior(0.08))
    assert not bool(allowed[closing + 1])
    assert policy.route(obs) == int(torch.nonzero(allowed).max()), "the router's choice among the allowed frames"


def test_an_open_gripper_is_never_routed_to_a_frame_that_carries(policy):
    policy.reset(policy.demo_record)
    closing = _closing_frame(policy)
    # the gripper closed at the demo's grasp, then (say) the object slipped and the gripper was opened again
    _executed(policy, closing, gripper_open=True)
    prior = policy.route_prior(0.08)
    allowed = torch.isfinite(prior)
    assert allowed.any()
    assert bool((policy.demo["gripper_open"][: policy.steps - 1][allowed] > 0.5).all())
    assert not bool(allowed[closing + 1]), "the frame after the grasp carries the lid: not with an open gripper"


def test_a_grasp_that_closed_on_nothing_goes_back_to_the_approach(policy):
    policy.reset(policy.demo_record)
    closing = _closing_frame(policy)
    _executed(policy, closing, gripper_open=False)
    held = policy.route_prior(0.0018)  # the fingers on a cup's 1.8 mm wall
    assert int(held.argmax()) == closing + 1, "holding something, however thin: on to the next frame"
    missed = policy.route_prior(0.0)
    approach = policy.approach_before(closing)
    assert approach < closing and bool(policy.demo["collision"][approach])
    assert int(missed.argmax()) == approach and torch.isinf(missed).sum() == len(missed) - 1


def test_a_hand_closed_on_nothing_goes_on_where_the_demo_closed_on_nothing_too(policy):
    """A push with a closed hand (EmptyDishwasher presses its door flat so): the demo's fingers met as well, so
    the empty live hand is no missed grasp."""
    policy.reset(policy.demo_record)
    closing = _closing_frame(policy)
    _executed(policy, closing, gripper_open=False)
    assert policy.missed_grasp(0.0), "the demo's fingers held the lid after this frame"
    policy.demo_opening[closing + 1] = 0.0
    assert not policy.missed_grasp(0.0)
    assert int(policy.route_prior(0.0).argmax()) == closing + 1


def test_only_letting_go_of_what_the_demos_hand_held_is_a_put_down(policy):
    """The open approach a missed grasp goes back to opens the closed live hand too, but puts nothing down: were it
    a put-down, registration would rule the object out where the hand missed it."""
    policy.reset(policy.demo_record)
    closing = _closing_frame(policy)
    _executed(policy, closing, gripper_open=False)
    _executed(policy, policy.approach_before(closing), gripper_open=True)
    assert policy.put_down == []
    table = policy.demo
    release = next(
        j
        for j in range(len(table))
        if table["gripper_open"][j] < 0.5 < table["action_gripper_open"][j]
        and policy.demo_opening[j] >= EMPTY_GRASP_BELOW
    )
    _executed(policy, release - 1, gripper_open=False)
    _executed(policy, release, gripper_open=True)
    assert len(policy.put_down) == 1


def test_registration_carries_the_motion_on_only_within_one_interaction(policy):
    """The previous decision's motion is the registration's prior for the next demo frame, unless that frame
    starts a new interaction (pre-contact after post-contact) or is not the next one."""
    saved = policy.demo["phase"].clone()
    try:
        policy.demo["phase"][:4] = torch.tensor([0, 1, 2, 0])  # pre-contact, grasping, post-contact, pre-contact
        _executed(policy, 0, True)
        assert policy.continues(1) and not policy.continues(2) and not policy.continues(0)
        _executed(policy, 1, False)
        assert policy.continues(2)
        _executed(policy, 2, True)
        assert not policy.continues(3), "a new interaction starts"
    finally:
        policy.demo["phase"][:] = saved


@torch.no_grad()
def test_a_repeat_that_would_change_nothing_gives_way_to_the_next_frame(policy, monkeypatch):
    """Before contact the scene after an approach still looks like the frame before it (the cloud holds no robot):
    a router insisting on the executed frame must not stall the episode there (the order decides here; at the
    demo's last frame, which the order repeats, ``idle`` hands over to the runner-up)."""
    demo = policy.demo_record
    policy.reset(demo)
    first = _observation(demo, 0, float(demo.robot["gripper_opening"][demo.decisions[0]["step"]]))
    approach = policy.act(first)
    assert approach.demo_step == 0 and not np.allclose(approach.pose[:3, 3], first.tcp_pose[:3, 3], atol=0.01)

    def insists_on_the_first_frame(steps, live, state):
        logits = torch.zeros(1, policy.steps)
        logits[0, 0] = 50.0
        return logits

    monkeypatch.setattr(policy.router_net, "score", insists_on_the_first_frame)
    arrived = Observation(first.xyz, first.rgb, first.qpos, approach.pose, first.gripper_opening)
    assert policy.act(arrived).demo_step == 1, "the arm is where frame 0 sends it: on to frame 1"
    assert policy.idle(approach, arrived) and not policy.idle(approach, first), "a repeat that moves the arm stands"
