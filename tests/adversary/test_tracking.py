"""The kinematic tracker: exact on drivable paths, within its limits on any path, never reversing, and on WOMD."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary.kinematics import logged_context
from catbench.adversary.plausibility import THRESHOLDS, kinematic_peaks
from catbench.adversary.tracking import TrackingConfig, track_candidates, track_paths

DT = 0.1
F = 80
T = np.arange(1, F + 1) * DT


def chord_kinematics(start: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame chord speeds [M, F], chord-direction changes [M, F - 1] and chord lengths [M, F] of paths [M, F, 2].

    For exact arcs the chord of frame k points along the mean heading of that frame, so consecutive chords turn by
    (turn_k + turn_k+1) / 2 <= max_yaw_rate * dt, and a chord's length is the distance driven (up to a sinc factor).
    """
    pts = np.concatenate([np.broadcast_to(start, (xy.shape[0], 1, 2)), xy], axis=1)
    step = np.diff(pts, axis=1)
    length = np.hypot(step[..., 0], step[..., 1])
    heading = np.unwrap(np.arctan2(step[..., 1], step[..., 0]), axis=1)
    return length / DT, np.diff(heading, axis=1), length


def test_a_drivable_straight_path_is_reproduced_exactly():
    # 12 m/s along a heading of 30 degrees from (3, -4): the tracker starts on it and has nothing to correct.
    yaw = np.radians(30.0)
    ref = np.array([3.0, -4.0]) + 12.0 * T[:, None] * np.array([np.cos(yaw), np.sin(yaw)])
    out = track_paths(ref[None], np.array([3.0, -4.0]), yaw, 12.0, DT)
    np.testing.assert_allclose(out[0], ref, atol=1e-9)


def test_a_gentle_circle_is_followed_closely():
    # Radius 25 m at 10 m/s: yaw rate 0.4 rad/s and curvature 0.04 1/m, inside the limits. Pure pursuit cuts the
    # corner slightly (a chord to a point 8 m ahead); the tracked car stays within 0.3 m of the circle.
    r, v = 25.0, 10.0
    ang = v * T / r
    ref = np.stack([r * np.sin(ang), r * (1.0 - np.cos(ang))], -1)
    out = track_paths(ref[None], np.zeros(2), 0.0, v, DT)[0]
    radius = np.hypot(out[:, 0], out[:, 1] - r)
    assert np.abs(radius - r).max() < 0.3
    assert np.hypot(*(out[-1] - ref[-1])) < 1.5


def test_limits_hold_on_hostile_paths():
    # Jittery random walks, a sideways jump at rest, a U-turn at walking pace and a 50 m teleport.
    rng = np.random.default_rng(0)
    walks = np.cumsum(rng.normal(0.0, 1.0, (20, F, 2)), axis=1)
    sideways = np.tile([0.0, 5.0], (F, 1))
    u_turn = np.stack([1.0 * np.sin(np.pi * T / 8.0) * 4.0, 2.0 - 2.0 * np.cos(np.pi * T / 8.0)], -1)
    teleport = np.tile([50.0, -50.0], (F, 1))
    ref = np.concatenate([walks, np.stack([sideways, u_turn, teleport])])
    cfg = TrackingConfig()
    out = track_paths(ref, np.zeros(2), 0.0, 0.0, DT, cfg)
    speed, turn, length = chord_kinematics(np.zeros(2), out)
    # Chords are shorter than arcs by at most 1 - sinc(max_yaw_rate * dt / 2) ~ 2e-4 of the speed (<= 0.01 m/s).
    assert np.all(np.abs(np.diff(speed, axis=1)) <= cfg.max_accel * DT + 0.01)
    moving = (length[:, 1:] > 1e-6) & (length[:, :-1] > 1e-6)
    assert np.all(np.abs(turn[moving]) <= cfg.max_yaw_rate * DT + 1e-9)
    # Curvature: the chords of two frames turn by at most max_curvature times the mean arc length they cover (chords
    # are shorter than their arcs by a factor sinc >= 1 - 1e-3 here).
    mean_len = 0.5 * (length[:, 1:] + length[:, :-1])
    assert np.all(np.abs(turn[moving]) <= cfg.max_curvature * mean_len[moving] * (1 + 1e-3) + 1e-9)


def test_a_car_at_rest_does_not_reverse_or_turn_on_the_spot():
    # The candidate lies 3 m behind and 3 m to the side; a car at rest cannot turn without moving, nor back up.
    ref = np.tile([-3.0, 3.0], (F, 1))[None]
    out = track_paths(ref, np.zeros(2), 0.0, 0.0, DT)
    np.testing.assert_allclose(out, np.zeros_like(out), atol=1e-12)


def test_config_is_validated():
    with pytest.raises(ValueError, match="max_yaw_rate"):
        TrackingConfig(max_yaw_rate=0.0).validate()
    with pytest.raises(ValueError, match="lookahead"):
        TrackingConfig(lookahead=0).validate()
    with pytest.raises(ValueError, match="reference"):
        track_paths(np.full((1, F, 2), np.nan), np.zeros(2), 0.0, 0.0, DT)


@pytest.mark.womd
def test_tracked_prior_candidates_are_feasible_on_womd(womd_bank):
    """Every tracked candidate of the shipped prior passes the log-calibrated thresholds (issue 5: CAT's plans must be
    feasible about as often as the logs), while staying near what the prior proposed."""
    from catbench.prior.predictor import load_default_prior

    prior = load_default_prior()
    feasible, raw_feasible, distance = [], [], []
    for sid in womd_bank.ids("test")[:25]:
        s = womd_bank.load(sid)
        a = s.adversary
        traj, _ = prior.predict(s, a, 32)
        tracked = track_candidates(s, a, traj[..., :2])
        context_xy, context_yaw = logged_context(s, a)
        for xy, out in ((tracked, feasible), (traj[..., :2], raw_feasible)):
            acc, yaw_rate, curv = kinematic_peaks(context_xy, context_yaw, xy, s.dt)
            out.append((acc <= THRESHOLDS.accel) & (yaw_rate <= THRESHOLDS.yaw_rate) & (curv <= THRESHOLDS.curvature))
        distance.append(np.hypot(*(tracked - traj[..., :2]).transpose(2, 0, 1)).mean(axis=1))
    assert np.concatenate(feasible).mean() >= 0.99 > np.concatenate(raw_feasible).mean()
    assert np.median(np.concatenate(distance)) < 1.5
