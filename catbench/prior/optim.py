"""What the two learned models' trainers share (`catbench.prior.train` for the prior, `catbench.prior.cvae_train`
for STRIVE's CVAE): the Laplace negative log-likelihood of trajectories and the learning-rate schedule."""

from __future__ import annotations

import math

import torch


def laplace_nll(
    mean: torch.Tensor, scale: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Negative log density of targets [..., T, 2] under independent Laplace axes (location `mean` [..., T, 2],
    scale [..., T] or [T]): per frame [..., T], or summed over the frames where `mask` [..., T] holds."""
    b = scale[..., None] if scale.dim() < mean.dim() else scale
    per = (torch.log(2 * b) + (target - mean).abs() / b).sum(-1)
    return per if mask is None else (per * mask.float()).sum(-1)


def warmup_cosine(step: int, total: int, final: float, warmup: int) -> float:
    """Learning-rate factor: linear warm-up over `warmup` steps (>= 1), then a cosine from 1 down to `final`."""
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return final + (1 - final) * 0.5 * (1 + math.cos(math.pi * progress))
