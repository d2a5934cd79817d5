import pytest
import torch

from manilong_ms.models.serialization import ORDERS, decode, encode


def _full_grid(depth: int) -> torch.Tensor:
    side = torch.arange(1 << depth)
    return torch.cartesian_prod(side, side, side)


def _random(n: int, depth: int, max_batch: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    grid = torch.randint(0, 1 << depth, (n, 3), generator=gen)
    batch = torch.randint(0, max_batch + 1, (n,), generator=gen)
    return grid, batch


def _path_steps(order: str, depth: int) -> tuple[torch.Tensor, torch.Tensor]:
    grid = _full_grid(depth)
    code = encode(grid, torch.zeros(len(grid), dtype=torch.long), order, depth)
    return code, grid[code.argsort()].diff(dim=0).abs().sum(1)


@pytest.mark.parametrize("depth", [1, 2, 3, 4])
def test_hilbert_is_a_unit_step_path_through_every_cell(depth):
    code, steps = _path_steps("hilbert", depth)
    assert torch.equal(code.sort().values, torch.arange(8**depth))
    assert (steps == 1).all()


@pytest.mark.parametrize("depth", [1, 2, 3, 4])
def test_z_order_is_a_permutation_that_jumps(depth):
    code, steps = _path_steps("z", depth)
    assert torch.equal(code.sort().values, torch.arange(8**depth))
    assert (steps > 1).any()


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("depth", [2, 5, 11, 16])
def test_parent_code_is_child_code_shifted_by_three(order, depth):
    grid, batch = _random(2000, depth, 30, seed=depth)
    code = encode(grid, batch, order, depth)
    for k in range(1, depth):
        assert torch.equal(code >> (3 * k), encode(grid >> k, batch, order, depth - k)), k


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("depth", [1, 4, 16])
def test_decode_inverts_encode(order, depth):
    grid, batch = _random(5000, depth, 1000, seed=depth + 1)
    hi = (1 << depth) - 1
    corners = _full_grid(1) * hi
    grid = torch.cat([grid, corners])
    batch = torch.cat([batch, torch.tensor([0, 1000, 0, 1000, 0, 1000, 0, 1000])])
    code = encode(grid, batch, order, depth)
    assert code.dtype == torch.int64
    assert len(code.unique()) == len(torch.cat([grid, batch[:, None]], 1).unique(dim=0))
    out_grid, out_batch = decode(code, order, depth)
    assert torch.equal(out_grid, grid) and torch.equal(out_batch, batch)


@pytest.mark.parametrize("order", ORDERS)
def test_batches_occupy_disjoint_increasing_code_ranges(order):
    depth = 6
    grid, batch = _random(3000, depth, 4, seed=7)
    grid[:8] = _full_grid(1) * ((1 << depth) - 1)  # extremes of the curve in batch elements 0 and 1
    batch[:8] = torch.tensor([0, 1, 0, 1, 0, 1, 0, 1])
    code = encode(grid, batch, order, depth)
    for b in range(4):
        assert code[batch == b].max() < code[batch == b + 1].min()


@pytest.mark.parametrize("curve", ["z", "hilbert"])
def test_trans_order_swaps_x_and_y(curve):
    grid, batch = _random(1000, 8, 3, seed=3)
    trans = encode(grid, batch, f"{curve}-trans", 8)
    assert not torch.equal(trans, encode(grid, batch, curve, 8))
    assert torch.equal(trans, encode(grid[:, [1, 0, 2]], batch, curve, 8))


GRID = torch.tensor([[0, 1, 2], [3, 2, 1]])
BATCH = torch.tensor([0, 1])


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: encode(GRID, BATCH, "peano", 4), r"unknown order 'peano'.*'hilbert-trans'"),
        (lambda: decode(BATCH, "xyz", 4), "unknown order"),
        (lambda: encode(GRID, BATCH, "z", 0), "depth must be in 1..16"),
        (lambda: encode(GRID, BATCH, "hilbert", 17), "depth must be in 1..16"),
        (lambda: decode(BATCH, "z", 17), "depth must be in 1..16"),
        (lambda: encode(GRID, torch.tensor([0, 1 << 15]), "z", 16), "overflow int64"),
        (lambda: encode(GRID - 1, BATCH, "z", 4), r"grid coords must be in \[0, 2\*\*4\)"),
        (lambda: encode(torch.tensor([[0, 16, 0]]), BATCH[:1], "hilbert", 4), r"in \[0, 2\*\*4\), got .* \[0, 16\]"),
        (lambda: encode(GRID, -BATCH, "z", 4), "batch indices must be non-negative"),
        (lambda: encode(GRID[:, :2], BATCH, "z", 4), r"grid must have shape \(N, 3\)"),
        (lambda: encode(GRID, BATCH[:1], "z", 4), r"batch must have shape \(2,\)"),
        (lambda: encode(GRID, BATCH[None], "z", 4), r"batch must have shape \(2,\)"),
        (lambda: encode(GRID.float(), BATCH, "z", 4), "grid must have an integer dtype"),
        (lambda: encode(GRID, BATCH.float(), "z", 4), "batch must have an integer dtype"),
        (lambda: decode(BATCH.double(), "z", 4), "code must have an integer dtype"),
        (lambda: decode(GRID, "z", 4), r"code must have shape \(N,\)"),
        (lambda: decode(-BATCH, "z", 4), "codes must be non-negative"),
    ],
)
def test_bad_inputs_raise_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_largest_batch_that_fits_is_accepted():
    code = encode(GRID, torch.tensor([0, (1 << 15) - 1]), "hilbert", 16)
    assert decode(code, "hilbert", 16)[1].tolist() == [0, (1 << 15) - 1]


@pytest.mark.parametrize("dtype", [torch.uint8, torch.int16, torch.int32])
@pytest.mark.parametrize("order", ORDERS)
def test_any_integer_dtype_gives_int64_codes(order, dtype):
    grid, batch = _random(500, 7, 5, seed=11)
    code = encode(grid.to(dtype), batch.to(dtype), order, 7)
    assert code.dtype == torch.int64 and torch.equal(code, encode(grid, batch, order, 7))
    out_grid, out_batch = decode(code.to(torch.int32) if dtype == torch.int32 else code, order, 7)
    assert out_grid.dtype == out_batch.dtype == torch.int64


def test_empty_input():
    code = encode(torch.zeros(0, 3, dtype=torch.long), torch.zeros(0, dtype=torch.long), "hilbert", 5)
    grid, batch = decode(code, "hilbert", 5)
    assert code.shape == (0,) and grid.shape == (0, 3) and batch.shape == (0,)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("order", ORDERS)
def test_cuda_matches_cpu(order):
    grid, batch = _random(2000, 16, 100, seed=5)
    code = encode(grid.cuda(), batch.cuda(), order, 16)
    assert code.device.type == "cuda" and torch.equal(code.cpu(), encode(grid, batch, order, 16))
    out_grid, out_batch = decode(code, order, 16)
    assert torch.equal(out_grid.cpu(), grid) and torch.equal(out_batch.cpu(), batch)
