"""Goal selection: deterministic greedy NMS with a radius that halves, never random filling."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.prior.nms import select_goals


def test_keeps_best_and_suppresses_neighbours():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [5.5, 0.0], [10.0, 0.0]])
    scores = np.array([5.0, 4.0, 3.0, 2.0, 1.0])
    np.testing.assert_array_equal(select_goals(scores, pts, 3, radius=2.0), [0, 2, 4])


def test_fills_by_halving_the_radius_then_by_score():
    pts = np.array([[0.0, 0.0], [1.5, 0.0], [0.2, 0.0], [0.1, 0.0]])
    scores = np.array([4.0, 3.0, 2.0, 1.0])
    # radius 4: only 0; radius 2 and 1: 1 (1.5 m away); 0.5: nothing new; 0.25: nothing; radius 0: best rest = 2.
    np.testing.assert_array_equal(select_goals(scores, pts, 3, radius=4.0), [0, 1, 2])


def test_ties_break_by_index_and_masked_are_skipped():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]])
    scores = np.array([1.0, -np.inf, 1.0, 1.0])
    np.testing.assert_array_equal(select_goals(scores, pts, 3, radius=1.0), [0, 2, 3])
    with pytest.raises(ValueError, match="only 3 are valid"):
        select_goals(scores, pts, 4, radius=1.0)


def test_deterministic_on_random_input():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-50, 50, size=(1500, 2))
    scores = rng.normal(size=1500)
    a = select_goals(scores, pts, 32, radius=6.0)
    b = select_goals(scores.copy(), pts.copy(), 32, radius=6.0)
    np.testing.assert_array_equal(a, b)
    assert len(set(a.tolist())) == 32
    d = np.linalg.norm(pts[a][:, None] - pts[a][None], axis=-1) + np.eye(32) * 1e9
    assert d.min() >= 6.0 / 2**3 - 1e-12
