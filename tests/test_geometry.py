import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from manilong_ms.geometry import _fps_torch, compact, farthest_point_sample, voxel_downsample_mask


def test_voxel_mask_keeps_one_point_per_occupied_voxel():
    xyz = torch.tensor([[[0.001, 0.001, 0.001], [0.002, 0.003, 0.004], [0.011, 0.0, 0.0], [0.5, 0.5, 0.5]]])
    valid = torch.tensor([[True, True, True, False]])
    keep = voxel_downsample_mask(xyz, valid, 0.01)
    assert keep.tolist() == [[True, False, True, False]]


def test_voxel_mask_is_per_env():
    xyz = torch.zeros(2, 3, 3)
    keep = voxel_downsample_mask(xyz, torch.ones(2, 3, dtype=torch.bool), 0.01)
    assert keep.sum(1).tolist() == [1, 1]


def test_compact_moves_valid_entries_first():
    valid = torch.tensor([[False, True, True], [True, False, False]])
    vals = torch.arange(6).view(2, 3, 1)
    v, out = compact(valid, vals)
    assert v.tolist() == [[True, True], [True, False]]
    assert out[0, :, 0].tolist() == [1, 2] and out[1, 0, 0] == 3


@settings(max_examples=20, deadline=None)
@given(m=st.integers(5, 400), n=st.integers(1, 300), seed=st.integers(0, 10_000))
def test_fps_cpu_and_torch_paths_agree_and_sample_valid_points(m, n, seed):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(2, m, 3, generator=g)
    valid = torch.rand(2, m, generator=g) > 0.3
    valid[:, 0] = True
    a = farthest_point_sample(xyz, valid, n)
    b = _fps_torch(xyz, valid, n)
    assert a.shape == (2, n)
    assert torch.equal(a, b)
    assert torch.gather(valid, 1, a).all()
    for row, count in zip(a, valid.sum(1), strict=True):
        assert len(set(row.tolist())) == min(n, int(count))


def test_fps_spreads_points_better_than_random():
    g = torch.Generator().manual_seed(0)
    xyz = torch.rand(1, 2000, 3, generator=g)
    idx = farthest_point_sample(xyz, torch.ones(1, 2000, dtype=torch.bool), 64)
    rand = torch.randperm(2000, generator=g)[:64]

    def min_gap(p):
        d = torch.cdist(p, p) + torch.eye(len(p)) * 10
        return d.min()

    assert min_gap(xyz[0, idx[0]]) > 2 * min_gap(xyz[0, rand])
