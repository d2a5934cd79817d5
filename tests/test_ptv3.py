import pytest
import torch
import torch.nn.functional as F

from manilong_ms.eval.model_bench import synthetic_scene as scene
from manilong_ms.models.attention import Dense
from manilong_ms.models.features import FEATURE_DIM
from manilong_ms.models.ptv3 import (
    BACKBONES,
    PointBatch,
    PTv3,
    SparseConv,
    grid_sample,
    kernel_offsets,
    patch_layout,
    voxel_neighbours,
)
from manilong_ms.models.serialization import encode


def test_sparse_conv_equals_dense_conv3d_on_the_occupied_voxels():
    torch.manual_seed(0)
    side, cin, cout = 6, 3, 4
    cells = torch.stack(torch.meshgrid(*[torch.arange(side)] * 3, indexing="ij"), -1).view(-1, 3)
    for kernel in (3, 5):
        occupied = cells[torch.rand(len(cells)) < 0.4]
        # two clouds on the same coordinates: a neighbour lookup that crossed clouds would mix them
        grid = torch.cat([occupied, occupied])
        batch = torch.cat([torch.zeros(len(occupied)), torch.ones(len(occupied))]).long()
        x = torch.randn(len(grid), cin, dtype=torch.float64)
        conv = SparseConv(cin, cout, kernel).double()
        out = conv(x, voxel_neighbours(grid, batch, kernel_offsets(kernel)))
        weight = conv.weight.view(kernel, kernel, kernel, cin, cout).permute(4, 3, 0, 1, 2)
        for b in range(2):
            volume = torch.zeros(1, cin, side, side, side, dtype=torch.float64)
            sel = batch == b
            volume[0, :, grid[sel, 0], grid[sel, 1], grid[sel, 2]] = x[sel].T
            dense = F.conv3d(volume, weight, conv.bias, padding=kernel // 2)[0]
            expected = dense[:, grid[sel, 0], grid[sel, 1], grid[sel, 2]].T
            torch.testing.assert_close(out[sel], expected)


def test_sparse_conv_passes_gradcheck_for_input_weight_and_bias():
    torch.manual_seed(1)
    grid = torch.tensor([[0, 0, 0], [1, 0, 0], [1, 1, 0], [3, 3, 3], [2, 3, 3]])
    neighbours = voxel_neighbours(grid, torch.zeros(5, dtype=torch.long), kernel_offsets(3))
    conv = SparseConv(2, 3).double()
    x = torch.randn(5, 2, dtype=torch.float64, requires_grad=True)
    w = conv.weight.detach().clone().requires_grad_()
    b = torch.randn(3, dtype=torch.float64, requires_grad=True)

    def run(x, w, b):
        return torch.func.functional_call(conv, dict(weight=w, bias=b), (x, neighbours))

    assert torch.autograd.gradcheck(run, (x, w, b))


def test_voxel_neighbours_finds_exactly_the_occupied_offsets():
    grid = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 0, 1], [5, 5, 5]])
    nbr = voxel_neighbours(grid, torch.zeros(4, dtype=torch.long), kernel_offsets(3))
    centre = 13  # offset (0, 0, 0)
    assert nbr[:, centre].tolist() == [0, 1, 2, 3]
    assert (nbr[3] != 4).sum() == 1  # the isolated voxel only sees itself
    assert sorted(nbr[0][nbr[0] != 4].tolist()) == [0, 1, 2]


def test_patch_layout_holds_every_point_once_and_never_mixes_clouds():
    torch.manual_seed(2)
    batch = torch.cat([torch.zeros(70), torch.ones(5), torch.full((130,), 2)]).long()
    grid = torch.randint(0, 64, (len(batch), 3))
    # random cells may repeat; tie-breaking by index keeps the codes unique and in curve order
    codes = encode(grid, batch, "hilbert", 6) * len(batch) + torch.arange(len(batch))
    layout = patch_layout(codes, batch, 3, patch=32)
    assert layout.key_mask.shape == (3 + 1 + 5, 32)  # 70, 5 and 130 points in patches of 32
    own = layout.key_mask.reshape(-1)
    assert torch.equal(layout.gather[layout.scatter], torch.arange(len(batch)))
    assert own[layout.scatter].all() and int(own.sum()) == len(batch)
    patch_cloud = batch[layout.gather].view(-1, 32)
    assert (patch_cloud == patch_cloud[:, :1]).all()
    # inside a cloud, slots follow the curve
    sorted_codes = codes[layout.gather][own]
    assert (sorted_codes[1:] > sorted_codes[:-1]).all()


def test_grid_sampling_keeps_one_point_per_voxel_and_maps_every_input_point():
    xyz, feat = scene(3000, 0)
    points = PointBatch.from_list([(xyz, feat), (xyz + 0.003, feat)])
    level, vfeat, inverse = grid_sample(points, 0.02, ("z", "hilbert"))
    origin = torch.stack([xyz.amin(0), (xyz + 0.003).amin(0)])[points.batch]  # each cloud's grid starts at its own
    cells = torch.floor((points.coord - origin) / 0.02).long()
    assert torch.equal(level.grid[inverse], cells) and torch.equal(level.batch[inverse], points.batch)
    assert len(torch.unique(torch.cat([level.grid, level.batch[:, None]], 1), dim=0)) == len(level.grid)
    torch.testing.assert_close(vfeat[inverse[:1]], feat[inverse[:3000] == inverse[0]].mean(0, keepdim=True))


@pytest.mark.parametrize("name", ["tiny", "paper"])
def test_backbone_is_independent_of_input_order_and_deterministic(name):
    torch.manual_seed(0)
    net = PTv3(BACKBONES[name]).eval()
    clouds = [scene(2000, 1), scene(1500, 2)]
    points = PointBatch.from_list(clouds)
    perm = torch.randperm(len(points.coord))  # also interleaves the two clouds
    shuffled = PointBatch(points.coord[perm], points.feat[perm], points.batch[perm], 2)
    with torch.no_grad():
        out, hierarchy = net(points)
        again, _ = net(points)
        out_shuffled, hierarchy_shuffled = net(shuffled)
    assert torch.equal(out, again)
    torch.testing.assert_close(out_shuffled, out, atol=1e-4, rtol=1e-4)
    per_point = hierarchy.to_input(out, 0)
    torch.testing.assert_close(hierarchy_shuffled.to_input(out_shuffled, 0), per_point[perm], atol=1e-4, rtol=1e-4)
    assert out.shape == (len(hierarchy.levels[0].coord), net.out_channels)


def test_a_cloud_has_the_same_features_alone_and_batched_with_any_other_cloud():
    """Batch mates must not move a cloud's voxel grid or its curve depth: the policy encodes a demo once and
    the live cloud per decision, evaluation batches episodes."""
    torch.manual_seed(0)
    net = PTv3(BACKBONES["tiny"]).eval()
    xyz, feat = scene(1500, 5)
    far, far_feat = scene(2500, 6)
    with torch.no_grad():
        alone, _ = net(PointBatch.from_list([(xyz, feat)]))
        batched, hierarchy = net(PointBatch.from_list([(xyz, feat), (far * 3 - 2.0, far_feat)]))
    torch.testing.assert_close(batched[hierarchy.levels[0].batch == 0], alone, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="spans"):
        net(PointBatch.from_list([(xyz * 20, feat)]))


def test_pooling_follows_the_code_hierarchy_and_the_maps_between_levels_agree():
    torch.manual_seed(0)
    net = PTv3(BACKBONES["tiny"])
    points = PointBatch.from_list([scene(2000, 3), scene(1000, 4)])
    coarse, hierarchy = net.encode(points)
    assert coarse.shape == (len(hierarchy.levels[-1].coord), net.coarse_channels)
    for fine, parent, inverse in zip(hierarchy.levels, hierarchy.levels[1:], hierarchy.inverses, strict=False):
        assert torch.equal(parent.grid[inverse], fine.grid >> 1)
        assert torch.equal(parent.batch[inverse], fine.batch)
        assert torch.equal(parent.codes[:, inverse], fine.codes >> 3)
        assert len(parent.coord) < len(fine.coord)
    # a per-input value averaged into the coarse voxels and copied back is constant inside every voxel
    value = torch.randn(len(points.coord), 1)
    top = len(hierarchy.levels) - 1
    coarse_value = hierarchy.from_input(value, top)
    back = hierarchy.to_input(coarse_value, top)
    assert torch.allclose(hierarchy.from_input(back, top), coarse_value, atol=1e-6)
    ones = hierarchy.from_input(torch.ones(len(points.coord), 1), top)
    assert torch.allclose(ones, torch.ones_like(ones))


def test_dense_rows_round_trip_a_shuffled_flat_batch():
    torch.manual_seed(3)
    batch = torch.tensor([2, 0, 1, 0, 2, 2, 0])
    x = torch.randn(7, 4)
    dense = Dense.pack(x, torch.randn(7, 3), batch, 3)
    assert dense.mask.sum(1).tolist() == [3, 1, 3]
    assert torch.equal(dense.unpack(dense.x), x)
    cols = dense.columns()
    assert torch.equal(dense.x[batch, cols], x)


def test_backbone_gradients_reach_every_parameter():
    torch.manual_seed(0)
    for out_level in (0, 1, None):
        net = PTv3(BACKBONES["tiny"], out_level=out_level)
        out, _ = net(PointBatch.from_list([scene(1500, 5), scene(900, 6)]))
        (out**2).mean().backward()
        assert [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0] == []


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="must agree"):
        PointBatch(torch.zeros(5, 3), torch.zeros(4, FEATURE_DIM), torch.zeros(5, dtype=torch.long), 1)
    with pytest.raises(ValueError, match="out_level"):
        PTv3(BACKBONES["tiny"], out_level=3)
