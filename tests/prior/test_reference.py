"""Reference predictors against analytic kinematics on the hand-made straight road."""

from __future__ import annotations

import numpy as np
from prior_scenes import scene, two_car_scene

from catbench.prior.reference import KINEMATIC6, constant_velocity, kinematic6, lane_following

T = np.arange(1, 81) * 0.1


def test_constant_velocity_is_a_straight_line():
    s = scene([(3.0, -2.0, 0.4, 7.0), (50.0, 2.0, np.pi, 5.0)])
    traj, probs = constant_velocity(s, 0)
    assert traj.shape == (1, 80, 3) and probs.tolist() == [1.0]
    expected = np.array([3.0, -2.0]) + T[:, None] * 7.0 * np.array([np.cos(0.4), np.sin(0.4)])
    np.testing.assert_allclose(traj[0, :, :2], expected, atol=1e-4)
    np.testing.assert_allclose(traj[0, :, 2], 0.4, atol=1e-5)


def test_kinematic_modes_have_the_documented_speeds_and_curvatures():
    s = scene([(0.0, -2.0, 0.0, 10.0), (50.0, 2.0, np.pi, 5.0)])
    traj, probs = kinematic6(s, 0)
    assert traj.shape == (6, 80, 3)
    np.testing.assert_allclose(probs, 1 / 6)
    for mode, (factor, rate) in zip(traj, KINEMATIC6, strict=True):
        step = np.linalg.norm(np.diff(mode[:, :2], axis=0), axis=1)
        np.testing.assert_allclose(step, factor * 10.0 * 0.1, atol=1e-5)
        if rate != 0.0:
            # On a circle of radius v / w about (0, v / w) (left turn) or (0, -v / w) (right turn).
            r = factor * 10.0 / rate
            np.testing.assert_allclose(np.hypot(mode[:, 0], mode[:, 1] + 2.0 - r), abs(r), atol=1e-4)
            np.testing.assert_allclose(mode[40:-3, 2], rate * T[40:-3], atol=2e-3)
    assert np.allclose(traj[0, :, :2], [0.0, -2.0])  # the "straight at 0 x speed" mode stays put


def test_lane_following_tracks_the_lane_at_constant_speed():
    s = scene([(0.0, -1.0, 0.0, 10.0), (50.0, 2.0, np.pi, 5.0)])  # 1 m left of the eastbound centreline
    traj, probs = lane_following(s, 0)
    assert len(traj) == 1 and probs.tolist() == [1.0]  # a single lane without exits: one path
    np.testing.assert_allclose(traj[0, :, 0], 10.0 * T, atol=1e-3)
    np.testing.assert_allclose(traj[0, -1, 1], -2.0, atol=1e-4)  # offset faded out
    np.testing.assert_allclose(traj[0, 4, 1], -2.0 + (1 - 0.5 / 3.0), atol=1e-4)  # linear fade over 3 s


def test_lane_following_falls_back_to_constant_velocity_off_the_lanes():
    s = two_car_scene()
    off = scene([(0.0, 30.0, 1.0, 5.0), (50.0, 2.0, np.pi, 5.0)])
    np.testing.assert_allclose(lane_following(off, 0)[0], constant_velocity(off, 0)[0])
    # Heading against the lane direction: the westbound lane is taken, not the eastbound one.
    traj, _ = lane_following(s, 1)
    assert np.all(np.diff(traj[0, :, 0]) < 0) and np.allclose(traj[0, -1, 1], 2.0, atol=1e-4)
