"""The trainers' shared pieces against hand-worked values."""

from __future__ import annotations

import math

import pytest
import torch

from catbench.prior.optim import laplace_nll, warmup_cosine


def test_laplace_nll_per_frame_and_masked():
    mean = torch.zeros(1, 2, 2)
    target = torch.tensor([[[1.0, -2.0], [0.0, 0.5]]])
    scale = torch.tensor([1.0, 0.5])  # per frame, both axes
    per = laplace_nll(mean, scale, target)
    assert per[0].tolist() == pytest.approx([2 * math.log(2.0) + 3.0, 2 * math.log(1.0) + 1.0])
    masked = laplace_nll(mean, scale, target, torch.tensor([[True, False]]))
    assert float(masked[0]) == pytest.approx(2 * math.log(2.0) + 3.0)


def test_warmup_cosine_ramps_up_then_decays_to_the_final_fraction():
    values = [warmup_cosine(s, 110, 0.1, 10) for s in (0, 9, 10, 60, 110, 500)]
    assert values == pytest.approx([0.1, 1.0, 1.0, 0.55, 0.1, 0.1])
