"""Yaw from smoothed positions, held below SLOW_SPEED."""

from __future__ import annotations

import numpy as np

from catbench.prior.kinematics import yaw_from_positions


def test_straight_line_heading():
    t = np.arange(1, 81) * 0.1
    d = np.array([np.cos(0.7), np.sin(0.7)])
    xy = t[:, None] * 5.0 * d
    np.testing.assert_allclose(yaw_from_positions(xy, np.zeros(2), 0.0), 0.7, atol=1e-9)


def test_held_below_slow_speed():
    xy = np.zeros((80, 2))
    xy[:, 0] = np.arange(1, 81) * 0.1 * 0.2  # 0.2 m/s: too slow for a direction
    np.testing.assert_allclose(yaw_from_positions(xy, np.zeros(2), 1.234), 1.234)
    # Moves east at 5 m/s for 4 s, then stops: heading east throughout the stop.
    t = np.arange(1, 81) * 0.1
    x = np.where(t <= 4.0, 5.0 * t, 20.0)
    yaw = yaw_from_positions(np.stack([x, np.zeros(80)], -1), np.zeros(2), 2.0)
    np.testing.assert_allclose(yaw, 0.0, atol=1e-9)


def test_circle_heading_is_tangent():
    w, v = 0.3, 8.0
    t = np.arange(0, 81) * 0.1
    xy = np.stack([v / w * np.sin(w * t), v / w * (1 - np.cos(w * t))], -1)
    yaw = yaw_from_positions(xy[1:], xy[0], 0.0)
    expected = (w * t[1:] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(yaw[5:-5], expected[5:-5], atol=2e-3)  # away from the edge-padded ends
