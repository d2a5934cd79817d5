"""Network benchmarks: parameters and seconds per forward / forward+backward of every network, per backbone size,
on synthetic table-top clouds; plus the pure-torch kernels against naive references measured in the same run."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated

import torch
import torch.nn.functional as F

from manilong_ms.eval.bench import seconds_per_call
from manilong_ms.models.features import FEATURE_DIM
from manilong_ms.models.matching import MatchingConfig, RegionMatchingNet
from manilong_ms.models.ptv3 import BACKBONES, PointBatch, PTv3, SparseConv, grid_sample
from manilong_ms.models.region import RegionConfig, RegionPredictionNet
from manilong_ms.models.routing import ROBOT_STATE_DIM, RoutingConfig, StateRoutingNet
from manilong_ms.usage import AtLeast, UsageError


def synthetic_scene(n: int, seed: int, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """A table-top-like cloud of ``n`` points (a 0.8 m square table and three boxes) with random features."""
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(n, 3, generator=g) * torch.tensor([0.8, 0.8, 0.0])
    per_box = n // 8
    for i in range(3):
        size = 0.04 + 0.04 * torch.rand(1, generator=g)
        corner = torch.rand(3, generator=g) * torch.tensor([0.6, 0.6, 0.0])
        xyz[i * per_box : (i + 1) * per_box] = corner + torch.rand(per_box, 3, generator=g) * size
    return xyz.to(device), torch.randn(n, FEATURE_DIM, generator=g).to(device)


def _networks(size: str, points: int, device: torch.device) -> dict[str, tuple[torch.nn.Module, Callable]]:
    """Each network with a closure that runs it on two clouds of ``points`` points and returns a scalar."""
    a = PointBatch.from_list([synthetic_scene(points, 1, device)])
    b = PointBatch.from_list([synthetic_scene(points, 2, device)])
    both = a.cat(b)
    state = torch.zeros(1, ROBOT_STATE_DIM, device=device)
    backbone = PTv3(BACKBONES[size])
    region = RegionPredictionNet(RegionConfig(backbone=size))
    matching = RegionMatchingNet(MatchingConfig(backbone=size))
    routing = StateRoutingNet(RoutingConfig(backbone=size))
    return dict(
        backbone=(backbone, lambda: backbone(both)[0].square().mean()),
        region=(region, lambda: region(a, b, torch.tensor([True], device=device)).logits.mean()),
        matching=(matching, lambda: matching(a, b).corr.sum()),
        routing=(routing, lambda: routing(a, state, b, state).mean()),
    )


def _reference_kernels(points: int, device: torch.device, repeats: int) -> list[dict]:
    """Sparse conv against a dense ``conv3d`` over the bounding grid, patch attention against global attention."""
    cfg, cuda = BACKBONES["tiny"], device.type == "cuda"
    cloud = PointBatch.from_list([synthetic_scene(points, 3, device)])
    level, _, _ = grid_sample(cloud, cfg.grid_size, cfg.orders)
    channels = 32
    x = torch.randn(len(level.coord), channels, device=device)
    conv = SparseConv(channels, channels).to(device)
    neighbours = level.neighbours_for(3)
    side = [int(s) + 1 for s in level.grid.max(0).values]
    weight = conv.weight.view(3, 3, 3, channels, channels).permute(4, 3, 0, 1, 2).contiguous()
    g = level.grid

    def dense_conv():
        volume = x.new_zeros(1, channels, *side)
        volume[0, :, g[:, 0], g[:, 1], g[:, 2]] = x.T
        return F.conv3d(volume, weight, conv.bias, padding=1)[0][:, g[:, 0], g[:, 1], g[:, 2]].T

    heads, patch = 2, cfg.patch_size
    layout = level.layout(0, patch)
    qkv = torch.randn(len(level.coord), 3, heads, channels // heads, device=device)

    def patch_attention():
        q, k, v = qkv.index_select(0, layout.gather).view(-1, patch, 3, heads, channels // heads).permute(2, 0, 3, 1, 4)
        mask = layout.key_mask[:, None, None, :]
        return F.scaled_dot_product_attention(q, k, v, attn_mask=mask).transpose(1, 2).reshape(-1, channels)

    def global_attention():
        q, k, v = qkv.permute(1, 2, 0, 3)[:, None]
        return F.scaled_dot_product_attention(q, k, v)

    rows = []
    with torch.no_grad():
        for name, ours, naive, naive_name, same_output in (
            ("sparse_conv", lambda: conv(x, neighbours), dense_conv, "dense conv3d on the bounding voxel grid", True),
            ("patch_attention", patch_attention, global_attention, "global attention over the whole cloud", False),
        ):
            t_ours, t_naive = seconds_per_call(ours, repeats, cuda), seconds_per_call(naive, repeats, cuda)
            rows.append(
                dict(
                    kernel=name,
                    voxels=len(level.coord),
                    seconds=t_ours,
                    reference=naive_name,
                    reference_seconds=t_naive,
                    ratio_to_reference=t_ours / t_naive,
                    # the conv reference computes the same function; global attention is a different (larger) one
                    max_abs_difference=float((ours() - naive()).abs().max()) if same_output else None,
                )
            )
    return rows


@dataclass
class ModelsBench:
    """Parameter counts and forward / forward+backward seconds of the backbone, region prediction, region matching
    and state routing networks for each backbone size at 2 x POINTS points, on CPU and (when present) CUDA."""

    sizes: list[str] = field(default_factory=lambda: list(BACKBONES))
    """backbone sizes to measure"""
    points: Annotated[int, AtLeast(16)] = 4096
    """points per cloud"""
    repeats: Annotated[int, AtLeast(1)] = 3
    """timed calls per network (the median is reported)"""
    threads: Annotated[int, AtLeast(0)] = 0
    """CPU threads for torch (0: torch's default)"""
    json: bool = False
    """print the report as JSON"""

    def run(self) -> dict:
        if unknown := sorted(set(self.sizes) - set(BACKBONES)):
            raise UsageError(f"--sizes: unknown backbone size(s) {unknown}; known: {sorted(BACKBONES)}")
        if self.threads:
            torch.set_num_threads(self.threads)
        devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
        rows, kernels = [], []
        for device in devices:
            for size in self.sizes:
                torch.manual_seed(0)
                for name, (net, run) in _networks(size, self.points, device).items():
                    net.to(device)

                    def forward(net=net, run=run):
                        with torch.no_grad():
                            run()

                    def forward_backward(net=net, run=run):
                        net.zero_grad(set_to_none=True)
                        run().backward()

                    rows.append(
                        dict(
                            device=device.type,
                            size=size,
                            network=name,
                            parameters=sum(p.numel() for p in net.parameters()),
                            forward_seconds=seconds_per_call(forward, self.repeats, device.type == "cuda"),
                            forward_backward_seconds=seconds_per_call(
                                forward_backward, self.repeats, device.type == "cuda"
                            ),
                        )
                    )
            kernels += [dict(device=device.type, **k) for k in _reference_kernels(self.points, device, self.repeats)]
        report = dict(
            points_per_cloud=self.points,
            clouds=2,
            cpu_threads=torch.get_num_threads(),
            cuda_device=torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            networks=rows,
            kernels=kernels,
        )
        if self.json:
            print(json.dumps(report, indent=2))
        else:
            for r in rows:
                print(
                    f"{r['device']:4s} {r['size']:6s} {r['network']:9s} {r['parameters'] / 1e6:6.2f}M params"
                    f"  forward {r['forward_seconds']:.3f} s  forward+backward {r['forward_backward_seconds']:.3f} s"
                )
            for k in kernels:
                print(
                    f"{k['device']:4s} {k['kernel']:16s} {k['seconds'] * 1000:8.2f} ms vs {k['reference']} "
                    f"{k['reference_seconds'] * 1000:8.2f} ms (x{k['ratio_to_reference']:.3f})"
                )
        return report
