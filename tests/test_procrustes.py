import pytest
import roma
import torch

from manilong_ms.geometry import pose_from_correspondence, weighted_procrustes


def _random_se3(b: int, g: torch.Generator, dtype=torch.float64) -> torch.Tensor:
    q = torch.randn(b, 4, generator=g, dtype=torch.float64)
    R = roma.unitquat_to_rotmat(q / q.norm(dim=-1, keepdim=True))
    return roma.Rigid(R, torch.randn(b, 3, generator=g, dtype=torch.float64)).to_homogeneous().to(dtype)


def _apply(T: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    return p @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


def _err(A: torch.Tensor, B: torch.Tensor) -> float:
    return float((A - B).abs().max())


@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-6), (torch.float32, 1e-4)])
@pytest.mark.parametrize("weighted", [False, True])
def test_recovers_random_se3_batched(dtype, tol, weighted):
    g = torch.Generator().manual_seed(0)
    T = _random_se3(8, g)
    src = torch.randn(8, 40, 3, generator=g, dtype=torch.float64)
    dst = _apply(T, src)
    weights = torch.rand(8, 40, generator=g, dtype=torch.float64).to(dtype) if weighted else None
    reg = weighted_procrustes(src.to(dtype), dst.to(dtype), weights)
    assert reg.transform.dtype == dtype and reg.transform.shape == (8, 4, 4)
    assert reg.ok.all() and reg.reason == [""] * 8
    assert _err(reg.transform.double(), T) < tol


def test_weights_decide_whether_outliers_matter():
    g = torch.Generator().manual_seed(1)
    T = _random_se3(8, g)
    src = torch.randn(8, 100, 3, generator=g, dtype=torch.float64)
    dst = _apply(T, src)
    outlier = torch.zeros(8, 100, dtype=torch.bool)
    outlier[:, :30] = True
    dst[outlier] = 3 * torch.randn(8 * 30, 3, generator=g, dtype=torch.float64)

    ignored = weighted_procrustes(src, dst, (~outlier).double())
    uniform = weighted_procrustes(src, dst, torch.ones(8, 100, dtype=torch.float64))
    damped = weighted_procrustes(src, dst, torch.where(outlier, 0.01, 1.0).double())
    assert _err(ignored.transform, T) < 1e-6
    assert _err(uniform.transform, T) > 0.2
    assert _err(damped.transform, T) < 0.05


def test_never_a_reflection():
    g = torch.Generator().manual_seed(2)
    src = torch.randn(8, 20, 3, generator=g, dtype=torch.float64)
    dst = src * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    R = weighted_procrustes(src, dst).transform[:, :3, :3]
    assert torch.allclose(torch.linalg.det(R), torch.ones(8, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(3, dtype=torch.float64).expand(8, 3, 3), atol=1e-9)


def _degenerate_batch(g: torch.Generator):
    """Rows: 0 fine, 1 all-zero weights, 2 two weighted points, 3 collinear, 4 coincident."""
    T = _random_se3(5, g)
    src = torch.randn(5, 10, 3, generator=g, dtype=torch.float64)
    src[3] = torch.linspace(-1, 1, 10, dtype=torch.float64)[:, None] * torch.tensor([1.0, 2.0, -0.5]) + 0.3
    src[4] = torch.tensor([0.2, -0.1, 0.7])
    dst = _apply(T, src)
    weights = torch.rand(5, 10, generator=g, dtype=torch.float64) + 0.1
    weights[1] = 0
    weights[2, 2:] = 0
    return T, src, dst, weights


def test_degenerate_cases_are_flagged_and_get_identity():
    T, src, dst, weights = _degenerate_batch(torch.Generator().manual_seed(3))
    reg = weighted_procrustes(src, dst, weights)
    assert reg.ok.tolist() == [True, False, False, False, False]
    assert reg.reason[0] == ""
    assert "weights" in reg.reason[1]
    assert "fewer than 3" in reg.reason[2]
    assert "collinear" in reg.reason[3] and "collinear" in reg.reason[4]
    assert torch.isfinite(reg.transform).all()
    assert torch.equal(reg.transform[1:], torch.eye(4, dtype=torch.float64).expand(4, 4, 4))
    assert _err(reg.transform[0], T[0]) < 1e-6


def test_collinear_float32_points_are_flagged():
    line = torch.linspace(0, 1, 50)[:, None] * torch.tensor([0.3, -1.2, 0.8]) + torch.tensor([1.0, 2.0, 3.0])
    reg = weighted_procrustes(line[None], line[None] + 0.5)
    assert not reg.ok[0] and "collinear" in reg.reason[0]


def test_gradients_finite_including_degenerate_rows():
    T, src, dst, weights = _degenerate_batch(torch.Generator().manual_seed(4))
    src.requires_grad_()
    dst.requires_grad_()
    weights.requires_grad_()
    reg = weighted_procrustes(src, dst + 0.01 * torch.randn_like(dst), weights)
    (reg.transform * torch.arange(16, dtype=torch.float64).view(4, 4)).sum().backward()
    for grad in (src.grad, dst.grad, weights.grad):
        assert torch.isfinite(grad).all()
        assert grad[0].abs().sum() > 0
        assert torch.equal(grad[1:], torch.zeros_like(grad[1:]))


def test_gradcheck():
    g = torch.Generator().manual_seed(5)
    src = torch.randn(2, 6, 3, generator=g, dtype=torch.float64, requires_grad=True)
    dst = _apply(_random_se3(2, g), src.detach()) + 0.05 * torch.randn(2, 6, 3, generator=g, dtype=torch.float64)
    dst.requires_grad_()
    weights = (torch.rand(2, 6, generator=g, dtype=torch.float64) + 0.5).requires_grad_()
    assert torch.autograd.gradcheck(lambda s, d, w: weighted_procrustes(s, d, w).transform, (src, dst, weights))


def _injective_correspondence(g: torch.Generator, B: int = 4, M: int = 12, N: int = 20):
    """Live cloud of N points: the M demo points moved by T at random slots, the rest distractors."""
    T = _random_se3(B, g)
    demo = torch.randn(B, M, 3, generator=g, dtype=torch.float64)
    live = 2 * torch.randn(B, N, 3, generator=g, dtype=torch.float64)
    corr = torch.zeros(B, M, N, dtype=torch.float64)
    for b in range(B):
        slot = torch.randperm(N, generator=g)[:M]
        live[b, slot] = _apply(T[b], demo[b])
        corr[b, torch.arange(M), slot] = 1.0
    return T, demo, live, corr


def test_pose_from_ground_truth_correspondence():
    g = torch.Generator().manual_seed(6)
    T, demo, live, corr = _injective_correspondence(g)
    demo_pose = _random_se3(4, g)
    for top_k in (None, 5):
        reg = pose_from_correspondence(demo, live, corr, demo_pose, top_k=top_k)
        assert reg.ok.all()
        assert _err(reg.transform, T @ demo_pose) < 1e-6


def test_pose_from_correspondence_is_equivariant_to_live_motion():
    g = torch.Generator().manual_seed(7)
    demo = torch.randn(4, 12, 3, generator=g)
    live = torch.randn(4, 20, 3, generator=g)
    logits = torch.randn(4, 12, 20, generator=g)
    corr = logits.softmax(1) * logits.softmax(2)
    demo_pose = _random_se3(4, g, torch.float32)
    motion = _random_se3(4, g, torch.float32)
    before = pose_from_correspondence(demo, live, corr, demo_pose)
    after = pose_from_correspondence(demo, _apply(motion, live), corr, demo_pose)
    assert _err(after.transform, motion @ before.transform) < 1e-4


def test_pose_from_correspondence_gradient_reaches_corr():
    g = torch.Generator().manual_seed(8)
    _, demo, live, corr = _injective_correspondence(g)
    corr = (corr + 0.01 * torch.rand(corr.shape, generator=g, dtype=torch.float64)).requires_grad_()
    identity = torch.eye(4, dtype=torch.float64).expand(4, 4, 4)
    pose_from_correspondence(demo, live, corr, identity).transform.sum().backward()
    assert torch.isfinite(corr.grad).all() and corr.grad.abs().sum() > 0
