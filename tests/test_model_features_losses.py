import math

import pytest
import roma
import torch

from manilong_ms.models.features import FEATURE_DIM, point_features
from manilong_ms.models.losses import correspondence_loss, dice_loss, region_loss, sigmoid_focal_loss


def _random_se3(b: int, g: torch.Generator) -> torch.Tensor:
    q = torch.randn(b, 4, generator=g)
    R = roma.unitquat_to_rotmat(q / q.norm(dim=-1, keepdim=True))
    return roma.Rigid(R, torch.randn(b, 3, generator=g)).to_homogeneous()


def _scene(g: torch.Generator, n: int = 50):
    xyz = torch.randn(n, 3, generator=g)
    rgb = torch.randint(0, 256, (n, 3), generator=g, dtype=torch.uint8)
    return xyz, rgb, _random_se3(1, g)[0]


def test_point_features_channels():
    g = torch.Generator().manual_seed(0)
    xyz, rgb, tcp = _scene(g)
    xyz[0] = tcp[:3, 3]
    f = point_features(xyz, rgb, tcp, True, 0.0)
    assert f.shape == (50, FEATURE_DIM) and f.dtype == torch.float32
    assert torch.equal(f[:, :3], xyz)
    assert torch.allclose(f[:, 3:6], rgb.float() / 255)
    assert torch.allclose(f[0, 6:9], torch.zeros(3), atol=1e-6)
    R, t = tcp[:3, :3], tcp[:3, 3]
    assert torch.allclose(f[:, 6:9], (R.T @ (xyz - t).T).T, atol=1e-5)
    assert (f[:, 9] == 1).all() and (f[:, 10] == 0).all()


def test_gripper_frame_channels_ignore_a_common_rigid_motion():
    g = torch.Generator().manual_seed(1)
    xyz, rgb, tcp = _scene(g)
    motion = _random_se3(1, g)[0]
    moved = xyz @ motion[:3, :3].T + motion[:3, 3]
    before = point_features(xyz, rgb, tcp, torch.tensor(0.0), torch.tensor(1.0))
    after = point_features(moved, rgb, motion @ tcp, torch.tensor(0.0), torch.tensor(1.0))
    assert torch.allclose(before[:, 6:9], after[:, 6:9], atol=1e-5)
    assert not torch.allclose(before[:, :3], after[:, :3], atol=1e-2)


def test_point_features_batched_equals_per_item():
    g = torch.Generator().manual_seed(2)
    items = [_scene(g) for _ in range(3)]
    xyz, rgb, tcp = (torch.stack(parts) for parts in zip(*items, strict=True))
    rgb = rgb.float() / 255
    opened, collision = torch.tensor([1.0, 0.0, 1.0]), torch.tensor([False, True, False])
    batched = point_features(xyz, rgb, tcp, opened, collision)
    assert batched.shape == (3, 50, FEATURE_DIM)
    for b in range(3):
        assert torch.allclose(batched[b], point_features(xyz[b], rgb[b], tcp[b], opened[b], collision[b]))


@pytest.mark.parametrize(
    "change",
    [
        {"xyz": torch.zeros(50, 4)},
        {"xyz": torch.zeros(50, 3, dtype=torch.int64)},
        {"rgb": torch.zeros(49, 3, dtype=torch.uint8)},
        {"rgb": torch.full((50, 3), 255.0)},
        {"tcp_pose": torch.eye(4)[:3]},
        {"tcp_pose": torch.eye(4).expand(2, 4, 4)},
        {"gripper_open": torch.ones(2)},
    ],
)
def test_point_features_rejects_bad_input(change):
    g = torch.Generator().manual_seed(3)
    xyz, rgb, tcp = _scene(g)
    args = {"xyz": xyz, "rgb": rgb, "tcp_pose": tcp, "gripper_open": 1.0, "collision": 0.0} | change
    with pytest.raises(ValueError, match="point_features"):
        point_features(**args)


def test_focal_loss_values():
    target = torch.tensor([1.0, 0.0, 1.0, 0.0])
    perfect = torch.tensor([20.0, -20.0, 20.0, -20.0])
    assert sigmoid_focal_loss(perfect, target) < 1e-6
    assert sigmoid_focal_loss(-perfect, target) > 1.0
    # torchvision's formula at logit 0, target 1: alpha * (1 - 0.5)^gamma * log 2
    at_zero = float(sigmoid_focal_loss(torch.zeros(1), torch.ones(1)))
    assert math.isclose(at_zero, 0.25 * 0.25 * math.log(2), rel_tol=1e-6)
    # a zero weight removes a wrong point from the mean
    wrong_last = torch.tensor([20.0, -20.0, 20.0, 20.0])
    assert sigmoid_focal_loss(wrong_last, target, weight=torch.tensor([1.0, 1.0, 1.0, 0.0])) < 1e-6


def test_dice_per_cloud_is_mean_of_separate_clouds():
    g = torch.Generator().manual_seed(4)
    sizes = [5, 40, 13]
    batch = torch.repeat_interleave(torch.arange(3), torch.tensor(sizes))
    batch = batch[torch.randperm(len(batch), generator=g)]
    logits = torch.randn(len(batch), generator=g) * 3
    target = (torch.rand(len(batch), generator=g) > 0.5).float()
    separate = torch.stack([dice_loss(logits[batch == b], target[batch == b]) for b in range(3)]).mean()
    assert torch.allclose(dice_loss(logits, target, batch), separate)
    assert not torch.allclose(dice_loss(logits, target), separate)


def test_region_loss_gradient_reaches_every_stage():
    g = torch.Generator().manual_seed(5)
    batch = torch.tensor([0] * 10 + [1] * 6)
    target = (torch.rand(16, generator=g) > 0.5).float()
    stages = [torch.randn(16, generator=g).requires_grad_() for _ in range(3)]
    region_loss(stages, target, batch).backward()
    for logits in stages:
        assert logits.grad is not None and logits.grad.abs().sum() > 0


def _dual_softmax(logits: torch.Tensor) -> torch.Tensor:
    return logits.softmax(0) * logits.softmax(1)


def test_correspondence_loss_prefers_mass_on_ground_truth():
    M, N = 8, 10
    pairs = torch.stack([torch.arange(6), torch.tensor([3, 0, 9, 4, 1, 7])], 1)
    peaked = torch.zeros(M, N)
    peaked[pairs[:, 0], pairs[:, 1]] = 8.0
    good = correspondence_loss(_dual_softmax(peaked), pairs)
    uniform = correspondence_loss(_dual_softmax(torch.zeros(M, N)), pairs)
    assert torch.isfinite(good) and good < 0.1 * uniform


def test_correspondence_loss_ignores_rows_without_pairs():
    g = torch.Generator().manual_seed(6)
    corr = _dual_softmax(torch.randn(8, 10, generator=g))
    pairs = torch.tensor([[0, 2], [3, 5]])
    changed = corr.clone()
    changed[5] = 0.9
    assert torch.allclose(correspondence_loss(corr, pairs), correspondence_loss(changed, pairs))
    changed[3, 5] = 1.0  # a saturated probability must not give log(0)
    changed[0, 2] = 0.0
    loss = correspondence_loss(changed.requires_grad_(), pairs)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(changed.grad).all()
