import pytest
import roma
import torch

from manilong_ms.eval.model_bench import synthetic_scene as scene
from manilong_ms.geometry import pose_from_correspondence
from manilong_ms.models.losses import routing_loss
from manilong_ms.models.matching import MatchingConfig, RegionMatchingNet, dual_softmax
from manilong_ms.models.ptv3 import PointBatch
from manilong_ms.models.region import RegionConfig, RegionPredictionNet
from manilong_ms.models.routing import ROBOT_STATE_DIM, StateRoutingNet, robot_state


def _without_grad(net: torch.nn.Module) -> list[str]:
    return [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]


def _rigid(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    T = torch.eye(4, dtype=torch.float64)
    quat = torch.nn.functional.normalize(torch.randn(4, generator=g, dtype=torch.float64), dim=0)
    T[:3, :3] = roma.unitquat_to_rotmat(quat)
    T[:3, 3] = torch.rand(3, generator=g, dtype=torch.float64) - 0.5
    return T


def _move(T: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
    return xyz @ T[:3, :3].T.to(xyz.dtype) + T[:3, 3].to(xyz.dtype)


def _pair_batch(seed: int) -> tuple[PointBatch, PointBatch]:
    cur = PointBatch.from_list([scene(1200, seed), scene(900, seed + 1)])
    nxt = PointBatch.from_list([scene(1100, seed + 2), scene(1000, seed + 3)])
    return cur, nxt


@pytest.mark.parametrize("positioning", [True, False])
def test_region_net_gives_per_point_probabilities_and_gradients_reach_every_parameter(positioning):
    torch.manual_seed(0)
    net = RegionPredictionNet(RegionConfig(stages=2, positioning=positioning))
    assert hasattr(net, "positioning") == positioning
    cur, nxt = _pair_batch(0)
    out = net(cur, nxt, torch.tensor([False, True]))
    p = out.probabilities()
    assert p.shape == (len(cur.coord),) and bool(((p >= 0) & (p <= 1)).all())
    assert len(out.stage_logits) == 2 and len(out.coarse_batch) == len(out.stage_logits[0])
    out.loss((cur.coord[:, 0] < 0.3).float()).backward()
    assert _without_grad(net) == []


def test_positioning_only_changes_the_post_contact_pairs():
    torch.manual_seed(0)
    net = RegionPredictionNet(RegionConfig(stages=2)).eval()
    cur, nxt = _pair_batch(10)
    with torch.no_grad():
        a = net(cur, nxt, torch.tensor([False, False])).logits
        b = net(cur, nxt, torch.tensor([False, True])).logits
    first = cur.batch == 0
    assert torch.equal(a[first], b[first])
    assert not torch.allclose(a[~first], b[~first])


@pytest.mark.slow
def test_region_net_learns_a_planted_region():
    torch.manual_seed(0)
    xyz, feat = scene(1500, 20)
    target = torch.zeros(1500)
    target[: 1500 // 8] = 1.0  # the first box
    feat[:, 3:6] = 0.2
    feat[target.bool(), 3] = 1.0  # the box is red: learnable from the input
    cur = PointBatch.from_list([(xyz, feat)])
    nxt = PointBatch.from_list([scene(1200, 21)])
    net = RegionPredictionNet(RegionConfig(stages=1))
    opt = torch.optim.AdamW(net.parameters(), lr=2e-3)
    losses = []
    for _ in range(25):
        loss = net(cur, nxt, torch.tensor([False])).loss(target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    with torch.no_grad():
        p = net(cur, nxt, torch.tensor([False])).probabilities()
    assert p[target.bool()].mean() > p[~target.bool()].mean() + 0.3


def test_dual_softmax_recovers_a_planted_one_to_one_match_and_zeroes_padding():
    torch.manual_seed(0)
    m, n = 6, 9
    perm = torch.randperm(n)[:m]
    fb = torch.nn.functional.normalize(torch.randn(1, n, 16), dim=-1)
    fa = fb[:, perm]
    mask_a, mask_b = torch.ones(1, m, dtype=torch.bool), torch.ones(1, n, dtype=torch.bool)
    corr = dual_softmax(fa, fb, mask_a, mask_b, temperature=0.05)
    assert torch.equal(corr[0].argmax(1), perm)
    assert bool((corr.sum(2) <= 1 + 1e-6).all()) and bool((corr.sum(1) <= 1 + 1e-6).all())
    # padding: an extra masked row and column get exactly 0 and do not change the rest
    fa_pad, fb_pad = torch.cat([fa, torch.randn(1, 1, 16)], 1), torch.cat([fb, torch.randn(1, 1, 16)], 1)
    padded = dual_softmax(
        fa_pad,
        fb_pad,
        torch.cat([mask_a, torch.zeros(1, 1, dtype=torch.bool)], 1),
        torch.cat([mask_b, torch.zeros(1, 1, dtype=torch.bool)], 1),
        temperature=0.05,
    )
    assert padded[0, -1].abs().sum() == 0 and padded[0, :, -1].abs().sum() == 0
    torch.testing.assert_close(padded[:, :m, :n], corr)


def test_pose_pipeline_from_planted_features_is_equivariant_to_moving_the_live_scene():
    torch.manual_seed(0)
    region, _ = scene(200, 30)
    region = region.double() + torch.tensor([0.0, 0.0, 0.05], dtype=torch.float64) * torch.rand(200, 1)
    T_demo = _rigid(1)
    live = _move(_rigid(2), region)
    perm = torch.randperm(200)
    live = live[perm]
    features = torch.nn.functional.normalize(torch.randn(200, 32), dim=-1)
    fa, fb = features[None], features[perm][None]  # the features follow the points, not their coordinates
    ones = torch.ones(1, 200, dtype=torch.bool)
    corr = dual_softmax(fa, fb, ones, ones, temperature=0.05).double()
    pose = pose_from_correspondence(region[None], live[None], corr, T_demo[None])
    torch.testing.assert_close(pose.transform[0], _rigid(2) @ T_demo, atol=1e-4, rtol=0)
    T = _rigid(3)
    moved = pose_from_correspondence(region[None], _move(T, live)[None], corr, T_demo[None])
    torch.testing.assert_close(moved.transform[0], T @ pose.transform[0], atol=1e-4, rtol=0)


@pytest.mark.parametrize("reregister", [False, True])
def test_matching_net_gradients_reach_every_parameter(reregister):
    torch.manual_seed(0)
    net = RegionMatchingNet(MatchingConfig(stages=2, reregister=reregister))
    region = PointBatch.from_list([scene(400, 40), scene(300, 41)])
    live = PointBatch.from_list([scene(1500, 42), scene(1200, 43)])
    out = net(region, live)
    assert out.corr.shape == (2, out.region_mask.shape[1], out.live_mask.shape[1])
    assert out.region_mask.sum(1).tolist() == [int(m) for m in (out.corr.sum(2) > 0).sum(1)]
    pairs = torch.stack([torch.arange(0, 700, 5), torch.cat([torch.arange(0, 400, 5), torch.arange(1500, 1800, 5)])], 1)
    out.loss(pairs).backward()
    assert _without_grad(net) == []


def test_matching_columns_point_at_the_voxel_holding_each_input_point():
    torch.manual_seed(0)
    net = RegionMatchingNet(MatchingConfig(stages=1)).eval()
    region = PointBatch.from_list([scene(300, 50), scene(200, 51)])
    live = PointBatch.from_list([scene(800, 52), scene(700, 53)])
    with torch.no_grad():
        out = net(region, live)
    grid = net.backbone.cfg.grid_size * 2**net.cfg.level  # voxel edge at the matching level
    rb, lb = region.batch, live.batch
    assert (out.region_coord[rb, out.region_column] - region.coord).norm(dim=1).max() < grid * 3**0.5
    assert (out.live_coord[lb, out.live_column] - live.coord).norm(dim=1).max() < grid * 3**0.5
    assert out.region_mask[rb, out.region_column].all() and out.live_mask[lb, out.live_column].all()


@pytest.mark.parametrize("reregister", [False, True])
def test_untrained_matcher_on_a_moved_copy_of_the_region_gives_a_finite_pose(reregister):
    torch.manual_seed(0)
    net = RegionMatchingNet(MatchingConfig(reregister=reregister)).eval()
    xyz, feat = scene(600, 60)
    T = _rigid(4).float()
    region = PointBatch.from_list([(xyz, feat)])
    live = PointBatch.from_list([(_move(T, xyz), feat)])
    with torch.no_grad():
        pose = net(region, live).pose(torch.eye(4)[None])
    assert bool(torch.isfinite(pose.transform).all()) and pose.ok.item()
    R = pose.transform[0, :3, :3]
    torch.testing.assert_close(R @ R.T, torch.eye(4)[:3, :3], atol=1e-4, rtol=0)
    assert torch.linalg.det(R) > 0


def _routing_inputs(k: int, b: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    demo = PointBatch.from_list([scene(600, seed + i) for i in range(k)])
    live = PointBatch.from_list([scene(600, seed + 100 + i) for i in range(b)])
    demo_state = robot_state(torch.randn(k, 9, generator=g), torch.arange(k))
    live_state = robot_state(torch.randn(b, 9, generator=g), torch.tensor([1, 3][:b]))
    return demo, demo_state, live, live_state


def test_routing_is_equivariant_to_the_order_of_demo_steps_and_trains():
    torch.manual_seed(0)
    net = StateRoutingNet()
    demo, demo_state, live, live_state = _routing_inputs(5, 2, 70)
    logits = net(demo, demo_state, live, live_state)
    assert logits.shape == (2, 5)
    perm = torch.tensor([3, 0, 4, 1, 2])
    clouds = [(demo.coord[demo.batch == i], demo.feat[demo.batch == i]) for i in perm.tolist()]
    permuted = net(PointBatch.from_list(clouds), demo_state[perm], live, live_state)
    torch.testing.assert_close(permuted, logits[:, perm], atol=1e-5, rtol=1e-5)
    routing_loss(logits, torch.tensor([1, 3])).backward()
    assert _without_grad(net) == []


def test_routing_scores_a_live_cloud_alone_as_in_a_batch_and_from_cached_demo_steps():
    """The policy encodes the demo once (``demo_steps``) and scores one live cloud per decision: that is the
    same only if no cloud's features leak into another's in the backbone."""
    torch.manual_seed(0)
    net = StateRoutingNet().eval()
    demo, demo_state, live, live_state = _routing_inputs(4, 2, 60)
    batched = net(demo, demo_state, live, live_state)
    steps = net.demo_steps(demo, demo_state)
    for i in range(2):
        alone = PointBatch.from_list([(live.coord[live.batch == i], live.feat[live.batch == i])])
        torch.testing.assert_close(net.score(steps, alone, live_state[i : i + 1])[0], batched[i], atol=1e-5, rtol=1e-5)


def test_routing_loss_is_lower_for_the_right_step():
    logits = torch.tensor([[4.0, 0.0, 0.0], [0.0, 0.0, 4.0]])
    assert routing_loss(logits, torch.tensor([0, 2])) < 0.01 < routing_loss(logits, torch.tensor([1, 0]))


def test_network_inputs_are_checked():
    net = StateRoutingNet()
    demo, demo_state, live, live_state = _routing_inputs(3, 2, 80)
    with pytest.raises(ValueError, match="states must be"):
        net(demo, demo_state[:, :5], live, live_state)
    with pytest.raises(ValueError, match="joints"):
        robot_state(torch.zeros(7), 0)
    cur, nxt = _pair_batch(90)
    with pytest.raises(ValueError, match="post_contact"):
        RegionPredictionNet(RegionConfig(stages=1))(cur, nxt, torch.tensor([True]))
    with pytest.raises(ValueError, match="live clouds"):
        RegionMatchingNet(MatchingConfig(stages=1))(cur, PointBatch.from_list([scene(300, 1)]))
    assert ROBOT_STATE_DIM == 10
