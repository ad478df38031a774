"""The shared estimator on analytic trajectories, and the plausibility measures built on it."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary.plan import plan_from_positions
from catbench.adversary.plausibility import (
    Plausibility,
    Thresholds,
    calibrate_thresholds,
    logged_plausibility,
    plan_plausibility,
)
from catbench.kinematics import track_kinematics

T = np.arange(91) * 0.1  # time of frames 0..90 (s)


def test_constant_acceleration_is_exact():
    t = T[10:] - T[10]
    x = 3.0 * t + 0.5 * 1.5 * t**2
    kin = track_kinematics(x, np.full_like(x, 2.0), 0.0)
    np.testing.assert_allclose(kin.speed, 3.0 + 1.5 * t, atol=1e-9)
    np.testing.assert_allclose(kin.accel, 1.5, atol=1e-9)
    np.testing.assert_allclose(kin.yaw_rate, 0.0, atol=1e-12)


def test_circle_gives_yaw_rate_and_curvature(scene):
    radius, speed = 20.0, 8.0
    w = speed / radius
    s = scene([{"x": 0.0, "y": -30.0}, {"x": radius * np.cos(w * T), "y": radius * np.sin(w * T)}])
    p = logged_plausibility(s)
    assert p.peak_yaw_rate == pytest.approx(w, rel=0.01)
    assert p.peak_curvature == pytest.approx(1 / radius, rel=0.01)
    assert not p.offroad and p.n_frames == 80


def test_hold_below_slow_speed_and_reversal():
    x = np.concatenate([np.zeros(20), np.cumsum(np.full(61, 0.01))])  # parked, then creeping at 0.1 m/s
    kin = track_kinematics(x, np.zeros_like(x), 0.7)
    np.testing.assert_allclose(kin.yaw, 0.7, atol=1e-12)  # held at the logged heading throughout
    t = np.arange(81) * 0.1
    x = 10.0 * t - 2.0 * t**2  # forward, stops at t = 2.5 s, then backs up
    kin = track_kinematics(x, np.zeros_like(x), 0.0)
    np.testing.assert_allclose(kin.yaw, 0.0, atol=1e-9)  # keeps facing forward while reversing
    np.testing.assert_allclose(kin.accel, -4.0, atol=1e-6)


def test_plan_join_is_measured(scene):
    # The opponent drives at 10 m/s in the log; a plan that stands still from frame 11 brakes impossibly hard.
    s = scene([{"x": 0.0, "y": -30.0}, {"x": 10.0 * T, "y": 0.0}])
    still = plan_from_positions(s, 1, np.tile([[100.0, 0.0]], (80, 1)), method="test")
    smooth = plan_from_positions(s, 1, np.stack([10.0 * T[11:], np.zeros(80)], -1), method="test")
    assert plan_plausibility(s, still).peak_accel > 20.0
    assert plan_plausibility(s, smooth).peak_accel == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(smooth.speed, 10.0, atol=1e-5)
    np.testing.assert_allclose(smooth.yaw, 0.0, atol=1e-6)


def test_offroad_is_a_box_crossing_an_edge(scene):
    edge = np.array([[-50.0, 3.0], [200.0, 3.0]])
    s_in = scene([{"x": 0.0, "y": -30.0}, {"x": 10.0 * T, "y": 1.5}], edges=[edge])  # box edge at y = 2.5
    s_out = scene([{"x": 0.0, "y": -30.0}, {"x": 10.0 * T, "y": 1.5 + 0.02 * (T * 10)}], edges=[edge])
    assert not logged_plausibility(s_in).offroad
    assert logged_plausibility(s_out).offroad  # drifts 1.8 m left: crosses y = 3


def test_calibrated_thresholds_pass_the_target():
    rng = np.random.default_rng(0)
    recs = [Plausibility(*rng.gamma(2.0, 1.0, 3), False, 80) for _ in range(1000)]
    th, q, rate = calibrate_thresholds(recs, 0.99)
    assert rate >= 0.99 and q >= 0.99
    assert np.mean([r.feasible(th) for r in recs]) == pytest.approx(rate)
    assert not Plausibility(1.0, 1.0, 1.0, False, 80).feasible(Thresholds(2.0, 0.5, 2.0))
