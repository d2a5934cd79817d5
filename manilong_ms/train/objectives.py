"""What training means for each network: how a batch is assembled from the tables, its loss, its validation metrics.

Batches are built from rows of ``pairs`` (see ``manilong_ms.train.data``). Augmentation as IMOP: every demo of a
batch gets its own random yaw (about the world z axis) and xy shift, applied to its points and to its poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from manilong_ms.checkpoint import NETWORKS
from manilong_ms.decompose import STAGES
from manilong_ms.frames import frame_clouds, previous_collision
from manilong_ms.geometry import transform_points, yaw_shift
from manilong_ms.models.losses import routing_loss
from manilong_ms.models.routing import robot_state
from manilong_ms.train.data import TrainingData

MATCH_RADIUS = 0.03
"""a predicted correspondence is correct when its live point lies within this distance (m) of where the demo
point lands under the ground-truth relative motion of the two demos' action poses"""
MATCH_THRESHOLD = 0.2
"""Lepard: entries of the correspondence matrix above this, mutual nearest neighbours, are matches"""


@dataclass(frozen=True)
class AugmentConfig:
    enabled: bool = True
    """IMOP's augmentation: one random rigid motion per demo, applied to its points and poses together"""
    yaw_deg: float = 15.0
    """degrees, uniform in [-yaw_deg, yaw_deg] about the vertical"""
    shift: float = 0.125
    """metres, uniform in [-shift, shift] on x and y"""


def augmentation(cfg: AugmentConfig, n: int, generator: torch.Generator | None) -> torch.Tensor:
    """(n, 4, 4) float64 random rigid motions, identity when disabled or without a generator (validation)."""
    if not cfg.enabled or generator is None:
        return torch.eye(4, dtype=torch.float64).repeat(n, 1, 1)
    yaw = (torch.rand(n, generator=generator, dtype=torch.float64) * 2 - 1) * math.radians(cfg.yaw_deg)
    shift = (torch.rand(n, 2, generator=generator, dtype=torch.float64) * 2 - 1) * cfg.shift
    return yaw_shift(yaw, shift)


class Objective:
    """One network's model, batches, loss and validation metrics."""

    name: str
    primary: str
    """the validation metric that picks the best checkpoint"""
    higher_is_better: bool = True

    def __init__(self, config, augment: AugmentConfig, points: int):
        self.config, self.augment, self.points = config, augment, points

    def build(self) -> nn.Module:
        return NETWORKS[self.name][0](self.config)

    def batch(self, data: TrainingData, pairs: torch.Tensor, generator: torch.Generator | None, device) -> dict:
        raise NotImplementedError

    def loss(self, model: nn.Module, batch: dict) -> torch.Tensor:
        raise NotImplementedError

    def metrics(self, model: nn.Module, batch: dict) -> dict[str, list[float]]:
        """Per-example values of every metric for one batch (no gradients)."""
        raise NotImplementedError


class RegionObjective(Objective):
    name, primary = "region", "iou"

    def batch(self, data, pairs, generator, device):
        rows = data.pairs[pairs]
        a = rows["frame_a"]
        motion = augmentation(self.augment, len(a), generator)
        cur = frame_clouds(data.frames[a], previous_collision(data.frames, a), motion, self.points, device)
        nxt = frame_clouds(data.frames[a + 1], previous_collision(data.frames, a + 1), motion, self.points, device)
        phase = data.frames["phase"][a]
        target = rows["region_a"][:, : self.points].reshape(-1).float().to(device)
        return dict(
            cur=cur.points,
            nxt=nxt.points,
            post=(phase == STAGES.index("post-contact")).to(device),
            target=target,
            phase=phase,
        )

    def loss(self, model, batch):
        return model(batch["cur"], batch["nxt"], batch["post"]).loss(batch["target"])

    def metrics(self, model, batch):
        pred = model(batch["cur"], batch["nxt"], batch["post"]).probabilities() > 0.5
        target = batch["target"] > 0.5
        out: dict[str, list[float]] = {}
        for b, phase in enumerate(batch["phase"].tolist()):
            sel = batch["cur"].batch == b
            p, t = pred[sel], target[sel]
            inter, union = float((p & t).sum()), float((p | t).sum())
            iou = inter / union if union else 1.0
            f1 = 2 * inter / (float(p.sum()) + float(t.sum())) if union else 1.0
            for key, value in (("iou", iou), ("f1", f1), (f"iou_{STAGES[phase]}", iou), (f"f1_{STAGES[phase]}", f1)):
                out.setdefault(key, []).append(value)
        return out


class MatcherObjective(Objective):
    name, primary = "matcher", "precision"

    def batch(self, data, pairs, generator, device):
        rows = data.pairs[pairs]
        a, b = rows["frame_a"], rows["frame_b"]
        motion = augmentation(self.augment, 2 * len(a), generator)
        region_mask = rows["region_a"][:, : self.points].clone()
        empty = region_mask.sum(1) == 0
        region_mask[empty, 0] = True  # a frame whose region lies beyond the first points: keep one point
        demo = frame_clouds(
            data.frames[a], previous_collision(data.frames, a), motion[: len(a)], self.points, device, region_mask
        )
        live = frame_clouds(data.frames[b], previous_collision(data.frames, b), motion[len(a) :], self.points, device)
        pairs_in = []
        region_start, live_start = 0, 0
        for i in range(len(a)):
            local = torch.cumsum(region_mask[i].long(), 0) - 1
            match = rows["match"][i, : self.points].long()
            ok = region_mask[i] & (match >= 0) & (match < self.points)
            src = torch.nonzero(ok).squeeze(1)
            pairs_in.append(torch.stack([local[src] + region_start, match[src] + live_start], 1))
            region_start += int(region_mask[i].sum())
            live_start += self.points
        return dict(
            region=demo.points,
            live=live.points,
            pairs=torch.cat(pairs_in).to(device),
            demo_pose=demo.action.float().to(device),
            target_pose=live.action.float().to(device),
        )

    def loss(self, model, batch):
        return model(batch["region"], batch["live"]).loss(batch["pairs"])

    def metrics(self, model, batch):
        out = model(batch["region"], batch["live"])
        relative = batch["target_pose"] @ torch.linalg.inv(batch["demo_pose"])
        corr = out.corr
        best_live = corr.argmax(2)
        best_region = corr.argmax(1)
        rows = torch.arange(corr.shape[1], device=corr.device)[None].expand(len(corr), -1)
        mutual = best_region.gather(1, best_live) == rows
        matched = mutual & (corr.max(2).values > MATCH_THRESHOLD) & out.region_mask
        expected = transform_points(relative, out.region_coord)
        found = out.live_coord.gather(1, best_live[..., None].expand(-1, -1, 3))
        correct = ((found - expected).norm(dim=-1) < MATCH_RADIUS) & matched
        pose = out.pose(batch["demo_pose"])
        err_t = (pose.transform[:, :3, 3] - batch["target_pose"][:, :3, 3]).norm(dim=-1) * 100
        r_rel = pose.transform[:, :3, :3].transpose(1, 2) @ batch["target_pose"][:, :3, :3]
        cos = ((r_rel.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
        n_matched = matched.sum(1).float()
        return dict(
            precision=(correct.sum(1).float() / n_matched.clamp(min=1)).tolist(),
            matches=n_matched.tolist(),
            translation_cm=err_t.tolist(),
            rotation_deg=torch.rad2deg(torch.acos(cos)).tolist(),
            degenerate=(~pose.ok).float().tolist(),
        )


class RouterObjective(Objective):
    name, primary = "router", "accuracy"

    def batch(self, data, pairs, generator, device):
        rows = data.pairs[pairs]
        items = []
        motion = augmentation(self.augment, 2 * len(rows), generator)
        for i, (a, b) in enumerate(zip(rows["frame_a"].tolist(), rows["frame_b"].tolist(), strict=True)):
            step, k = int(data.frames["step"][a]), int(data.frames["num_steps"][a])
            demo_idx = torch.arange(a - step, a - step + k)
            demo = frame_clouds(
                data.frames[demo_idx],
                previous_collision(data.frames, demo_idx),
                motion[i].expand(k, 4, 4),
                self.points,
                device,
            )
            live_idx = torch.tensor([b])
            live = frame_clouds(
                data.frames[live_idx],
                previous_collision(data.frames, live_idx),
                motion[len(rows) + i][None],
                self.points,
                device,
            )
            items.append(
                dict(
                    demo=demo.points,
                    demo_state=robot_state(data.frames["qpos"][demo_idx], data.frames["step"][demo_idx]).to(device),
                    live=live.points,
                    live_state=robot_state(data.frames["qpos"][live_idx], data.frames["step"][live_idx]).to(device),
                    target=torch.tensor([step], device=device),
                )
            )
        return dict(items=items)

    def _logits(self, model, item):
        return model(item["demo"], item["demo_state"], item["live"], item["live_state"])

    def loss(self, model, batch):
        return torch.stack([routing_loss(self._logits(model, it), it["target"]) for it in batch["items"]]).mean()

    def metrics(self, model, batch):
        hits = [float(self._logits(model, it).argmax(1).item() == it["target"].item()) for it in batch["items"]]
        return dict(accuracy=hits)


OBJECTIVES: dict[str, type[Objective]] = {o.name: o for o in (RegionObjective, MatcherObjective, RouterObjective)}
