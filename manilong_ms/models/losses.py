"""Training losses: focal + Dice for invariant regions, focal losses on correspondences and on state routing."""

from __future__ import annotations

import torch
import torch.nn.functional as F

# keeps log(p) and log(1 - p) finite for probabilities that saturate at exactly 0 or 1
_PROB_EPS = 1e-6


def sigmoid_focal_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    alpha: float = 0.25,
    gamma: float = 2.0,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """Focal loss (torchvision's formula) on logits against float {0, 1} targets; the mean over points, weighted by
    `weight` (e.g. a validity mask) when given. alpha < 0 disables the class balancing."""
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    loss = ce * (1 - p_t) ** gamma
    if alpha >= 0:
        loss = loss * (alpha * target + (1 - alpha) * (1 - target))
    if weight is None:
        return loss.mean()
    return (loss * weight).sum() / weight.sum().clamp_min(1e-12)


def dice_loss(
    logits: torch.Tensor, target: torch.Tensor, batch: torch.Tensor | None = None, eps: float = 1.0
) -> torch.Tensor:
    """Soft Dice loss 1 - (2 |P.T| + eps) / (|P| + |T| + eps) on sigmoid(logits) (N,).

    With `batch` (N,) int64 cloud indices of a flat variable-size batch, Dice is computed per cloud and averaged over
    the clouds that have points, so a small cloud weighs as much as a large one.
    """
    p = torch.sigmoid(logits)
    if batch is None:
        return 1 - (2 * (p * target).sum() + eps) / (p.sum() + target.sum() + eps)
    n_clouds = int(batch.max()) + 1
    zeros = p.new_zeros(n_clouds)
    inter = zeros.index_add(0, batch, p * target)
    total = zeros.index_add(0, batch, p + target)
    present = torch.bincount(batch, minlength=n_clouds) > 0
    return (1 - (2 * inter + eps) / (total + eps))[present].mean()


def region_loss(stage_logits: list[torch.Tensor], target: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
    """Deep supervision: sum over decoder stages of focal + Dice, each stage's logits (N,) over the same points."""
    if not stage_logits:
        raise ValueError("region_loss: need at least one stage")
    return sum(sigmoid_focal_loss(logits, target) + dice_loss(logits, target, batch) for logits in stage_logits)


def correspondence_loss(
    corr: torch.Tensor, pairs: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0
) -> torch.Tensor:
    """Focal loss on a dual-softmax matrix corr (M, N) of probabilities, Lepard-style.

    pairs (K, 2) long ground-truth (m, n) pairs are the positives; every other entry of a row that has a GT pair is a
    negative (rows without one, e.g. occluded points, are left out). Returns mean positive + mean negative loss, so
    the ~N times more negatives do not drown the positives; zero (still in the graph) when there are no pairs.
    """
    if pairs.numel() == 0:
        return corr.sum() * 0
    positive = torch.zeros_like(corr, dtype=torch.bool)
    positive[pairs[:, 0], pairs[:, 1]] = True
    has_pair = torch.zeros(corr.shape[0], dtype=torch.bool, device=corr.device)
    has_pair[pairs[:, 0]] = True
    negative = has_pair[:, None] & ~positive
    p = corr.clamp(_PROB_EPS, 1 - _PROB_EPS)
    pos_loss = -alpha * (1 - p) ** gamma * torch.log(p)
    neg_loss = -(1 - alpha) * p**gamma * torch.log(1 - p)
    return (pos_loss * positive).sum() / positive.sum() + (neg_loss * negative).sum() / negative.sum().clamp_min(1)


def routing_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    """Multi-class focal loss: logits (B, K) over demo steps, target (B,) the same-step index."""
    logp = torch.log_softmax(logits, -1).gather(1, target[:, None]).squeeze(1)
    return (-((1 - logp.exp()) ** gamma) * logp).mean()
