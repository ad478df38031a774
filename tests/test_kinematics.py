"""Yaw from smoothed positions, held below SLOW_SPEED."""

from __future__ import annotations

import numpy as np

from catbench.kinematics import moving_average_yaw


def test_straight_line_heading():
    t = np.arange(1, 81) * 0.1
    d = np.array([np.cos(0.7), np.sin(0.7)])
    xy = t[:, None] * 5.0 * d
    np.testing.assert_allclose(moving_average_yaw(xy, np.zeros(2), 0.0), 0.7, atol=1e-9)


def test_held_below_slow_speed():
    xy = np.zeros((80, 2))
    xy[:, 0] = np.arange(1, 81) * 0.1 * 0.2  # 0.2 m/s: too slow for a direction
    np.testing.assert_allclose(moving_average_yaw(xy, np.zeros(2), 1.234), 1.234)
    # Moves east at 5 m/s for 4 s, then stops: heading east throughout the stop.
    t = np.arange(1, 81) * 0.1
    x = np.where(t <= 4.0, 5.0 * t, 20.0)
    yaw = moving_average_yaw(np.stack([x, np.zeros(80)], -1), np.zeros(2), 2.0)
    np.testing.assert_allclose(yaw, 0.0, atol=1e-9)


def test_circle_heading_is_tangent():
    w, v = 0.3, 8.0
    t = np.arange(0, 81) * 0.1
    xy = np.stack([v / w * np.sin(w * t), v / w * (1 - np.cos(w * t))], -1)
    yaw = moving_average_yaw(xy[1:], xy[0], 0.0)
    expected = (w * t[1:] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(yaw[5:-5], expected[5:-5], atol=2e-3)  # away from the edge-padded ends


def test_held_heading_holds_the_last_moving_sample_and_starts_from_the_start():
    """Samples below SLOW_SPEED (0.5 m/s) take the heading of the latest faster sample, the start before any."""
    from catbench.kinematics import held_heading

    heading = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    speed = np.array([0.2, 1.0, 0.49, 0.5, 0.0])
    np.testing.assert_array_equal(held_heading(heading, speed, -1.0), [-1.0, 0.2, 0.2, 0.4, 0.4])


def test_finite_difference_velocity_uses_only_consecutive_valid_frames():
    """Central differences where both neighbours are valid, one-sided at a gap, zero for an isolated frame."""
    from catbench.kinematics import finite_difference_velocity

    pos = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [9.0, 9.0], [4.0, 2.0]])
    valid = np.array([True, True, True, False, True])
    vel = finite_difference_velocity(pos, valid, dt=0.1)
    np.testing.assert_allclose(vel[:, 0], [10.0, 15.0, 20.0, 0.0, 0.0])
    np.testing.assert_allclose(vel[:, 1], 0.0)
