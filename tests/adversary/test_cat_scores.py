"""CAT's score against hand-computed values (Algorithm 1, P^Coll = alpha ** (t / 0.5 s), the release's 0.99 ** k)."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary.candidates import opponent_probs
from catbench.adversary.cat import cat_scores, collision_likelihood, ego_weights, first_collision_sample
from catbench.adversary.collision import first_overlap_checks
from catbench.constants import N_FUTURE

TF = np.arange(1, N_FUTURE + 1) * 0.1  # time after frame 10 of frames 11..90
CAR = ((4.0, 2.0), (4.0, 2.0))


def straight(x0: float, vx: float, y: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """[80, 3] poses of a box moving along x."""
    return np.stack([x0 + vx * TF, np.full(N_FUTURE, y), np.full(N_FUTURE, yaw)], axis=-1).astype(np.float32)


def edges_intersect(a_corners: np.ndarray, b_corners: np.ndarray) -> bool:
    """Any edge of one rectangle properly crosses an edge of the other (the release's kind of test)."""

    def cross(o, p, q):
        return (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])

    for i in range(4):
        p1, p2 = a_corners[i], a_corners[(i + 1) % 4]
        for j in range(4):
            q1, q2 = b_corners[j], b_corners[(j + 1) % 4]
            if cross(p1, p2, q1) * cross(p1, p2, q2) < 0 and cross(q1, q2, p1) * cross(q1, q2, p2) < 0:
                return True
    return False


def test_parallel_separated_scores_zero():
    ego = straight(0.0, 10.0, y=0.0)[None]
    cand = np.stack([straight(0.0, 10.0, y=3.0), straight(-10.0, 12.0, y=-2.5)])  # 1 m and 0.5 m gaps
    scores = cat_scores(cand, np.array([0.5, 0.5]), ego, np.ones(1), CAR, 0.99, 1).score
    np.testing.assert_array_equal(scores, [0.0, 0.0])


def test_head_on_first_overlap_time():
    # Centres close at 20 m/s from 101 m: boxes (4 m long) overlap once the gap is under 4 m, i.e. t > 4.85 s.
    ego = straight(0.0, 10.0)[None]
    cand = straight(101.0, -10.0, yaw=np.pi)[None]
    assert first_overlap_checks(cand, np.array(CAR[0]), ego, np.ones((1, 80), bool), np.array(CAR[1]))[0, 0] == 49
    score = cat_scores(cand, np.array([0.7]), ego, np.ones(1), CAR, 0.99, 1).score
    assert score[0] == pytest.approx(0.7 * 0.99 ** (4.9 / 0.5), rel=1e-12)
    # check_every=5 (the release): checks at t = 0.1, 0.6, ..., 4.6 (gap 9 m), 5.1 s (gap -1 m) -> check k = 11.
    score5 = cat_scores(cand, np.array([0.7]), ego, np.ones(1), CAR, 0.99, 5).score
    assert score5[0] == pytest.approx(0.7 * 0.99**11, rel=1e-12)
    # The same poses read as frames 0.2 s apart: the first overlap (check 49) comes 9.8 s after frame 10.
    slow = cat_scores(cand, np.array([0.7]), ego, np.ones(1), CAR, 0.99, 1, dt=0.2)
    np.testing.assert_array_equal(slow.first_check, [[49]])
    assert slow.score[0] == pytest.approx(0.7 * 0.99 ** (9.8 / 0.5), rel=1e-12)


def test_first_collision_sample_ignores_rollouts_of_zero_weight():
    # First checks of 3 candidates against 2 rollouts; check k tests future sample (k - 1) * check_every.
    first = np.array([[0, 3], [2, 5], [0, 0]])
    np.testing.assert_array_equal(first_collision_sample(first, np.array([0.5, 0.5]), 5), [10, 5, N_FUTURE])
    np.testing.assert_array_equal(first_collision_sample(first, np.array([0.0, 1.0]), 5), [10, 20, N_FUTURE])


def test_check_every_5_reproduces_release_weights():
    # Boxes 3 m long standing at x_i = 10 + 5 i; the ego (3 m) from x = 0 at 10 m/s. They overlap once the ego's
    # centre passes x_i - 3; check k tests t = 0.1 + 0.5 (k - 1) s, so the first hit is k = 3 + i (ego at 11 + 5 i).
    ego = straight(0.0, 10.0)[None]
    cand = np.stack([straight(10.0 + 5.0 * i, 0.0) for i in range(6)])
    probs = np.full(6, 1 / 6)
    sizes = ((3.0, 1.0), (3.0, 1.0))
    scores = cat_scores(cand, probs, ego, np.ones(1), sizes, 0.99, 5).score
    np.testing.assert_allclose(scores, [0.99 ** (3 + i) / 6 for i in range(6)], rtol=1e-12)
    # The exponent of check k is k, exactly as the release's `uncertainty *= alpha` per check.
    np.testing.assert_allclose(collision_likelihood(np.arange(1, 17), 0.99, 5), 0.99 ** np.arange(1, 17), rtol=1e-12)
    # check_every = 1: exponent t / 0.5 s; no overlap -> 0.
    np.testing.assert_allclose(collision_likelihood(np.array([5, 10, 0]), 0.99, 1), [0.99, 0.99**2, 0.0])


def test_box_inside_another_counts_as_overlap():
    # The ego (2 x 1 m) sits inside the opponent's 10 x 4 m box from frame 31 on; before that it is far away.
    ego = straight(0.0, 0.0, y=50.0)
    ego[20:, 1] = 0.0
    cand = straight(0.0, 0.0)[None]
    sizes = ((10.0, 4.0), (2.0, 1.0))
    from catbench.geometry import box_corners, make_boxes

    big, small = box_corners(make_boxes(0, 0, 0, 10, 4)), box_corners(make_boxes(0, 0, 0, 2, 1))
    assert not edges_intersect(big, small)  # an edge-crossing test misses containment
    scores = cat_scores(cand, np.array([1.0]), ego[None], np.ones(1), sizes, 0.99, 1).score
    assert scores[0] == pytest.approx(0.99 ** (2.1 / 0.5), rel=1e-12)


def test_ended_rollout_checked_over_its_own_frames():
    ego = straight(0.0, 10.0)
    ego[40:] = np.nan  # ended after 40 frames (4 s), before the head-on meeting at 4.9 s
    cand = straight(101.0, -10.0, yaw=np.pi)[None]
    assert cat_scores(cand, np.ones(1), ego[None], np.ones(1), CAR, 0.99, 1).score[0] == 0.0


def test_clamp_modes_by_rank_then_normalise():
    p = np.array([0.02, 0.3, 0.04, 0.2, 0.15, 0.1, 0.08, 0.06, 0.03, 0.02])
    clamped = opponent_probs(p, clamp_modes=True)
    raw = np.array([0.04, 0.3, 0.04, 0.2, 0.15, 0.1, 0.08, 0.06, 0.04, 0.04])  # ranks 7..10 -> 0.04 (7th)
    np.testing.assert_allclose(clamped, raw / raw.sum(), rtol=1e-12)
    np.testing.assert_allclose(opponent_probs(p, clamp_modes=False), p / p.sum(), rtol=1e-12)


def test_policy_weighting_in_log_space():
    ll = np.array([-1000.0, -1001.0, -1003.0])  # exp() of these underflows to 0 in float64
    w = ego_weights(ll, "policy")
    z = np.array([1.0, np.exp(-1.0), np.exp(-3.0)])
    np.testing.assert_allclose(w, z / z.sum(), rtol=1e-12)
    np.testing.assert_allclose(ego_weights(ll, "uniform"), np.full(3, 1 / 3))
    np.testing.assert_allclose(ego_weights(np.array([-5.0, np.nan]), "policy"), [0.5, 0.5])  # no likelihood
    # Only the second rollout collides: score = P^Op * w_2 * P^Coll.
    egos = np.stack([straight(0.0, 10.0, y=10.0), straight(0.0, 10.0), straight(0.0, 10.0, y=-10.0)])
    cand = straight(101.0, -10.0, yaw=np.pi)[None]
    s = cat_scores(cand, np.array([0.5]), egos, w, CAR, 0.99, 1).score
    assert s[0] == pytest.approx(0.5 * w[1] * 0.99 ** (4.9 / 0.5), rel=1e-12)
