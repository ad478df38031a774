"""Route construction, projection and completion against hand-computed cases."""

import math

import numpy as np
import pytest

from catbench.sim.route import ARRIVAL_COMPLETION, build_route, logged_ego_poses
from catbench.testing import constant_track, handmade_scenario


def scenario_with_sdc(track, valid=None):
    other = constant_track(0.0, 50.0, 0.0, 0.0)
    return handmade_scenario([track, other], valid=None if valid is None else [valid, np.ones(len(track), bool)])


def test_straight_route_length_and_extension():
    route = build_route(scenario_with_sdc(constant_track(0.0, 0.0, 0.0, 10.0)))  # 9 s at 10 m/s: 90 m
    assert route.path_length == pytest.approx(90.0, abs=1e-3)
    assert route.s[-1] == pytest.approx(140.0, abs=1e-3)  # + 50 m straight
    np.testing.assert_allclose(route.points[-1], [140.0, 0.0], atol=1e-3)
    assert np.all(np.diff(route.s) > 0) and np.max(np.diff(route.s)) <= route.config.spacing + 1e-9


def test_projection_and_completion():
    route = build_route(scenario_with_sdc(constant_track(0.0, 0.0, 0.0, 10.0)))
    p = route.project(45.0, 2.0)
    assert (p.s, p.lateral, p.heading) == pytest.approx((45.0, 2.0, 0.0), abs=1e-6)
    assert route.project(45.0, -3.0, s_hint=44.0).lateral == pytest.approx(-3.0)
    # A hint far from the point: the point lies beyond the window, so the whole route is searched.
    assert route.project(80.0, 1.0, s_hint=10.0).s == pytest.approx(80.0)
    assert route.completion(45.0, 45.0, 2.0) == pytest.approx(0.5, abs=1e-4)
    assert route.completion(-5.0, -5.0, 0.0) == 0.0
    assert route.completion(120.0, 120.0, 0.0) == 1.0  # on the extension: clipped
    assert route.completion(0.95 * 90.0, 0.0, 0.0) >= ARRIVAL_COMPLETION
    # Behind the start the projection clamps to s = 0 and the offset is the distance to the start point.
    p = route.project(-3.0, 4.0)
    assert p.s == pytest.approx(0.0) and abs(p.lateral) == pytest.approx(5.0)


def test_quarter_circle_route():
    # A quarter circle of radius 20 m driven in 8 s, then standing still: path length pi * 10 m.
    t = np.clip(np.arange(91) / 80, 0, 1) * (math.pi / 2)
    track = np.stack([20 * np.sin(t), 20 - 20 * np.cos(t), t], axis=1)
    route = build_route(scenario_with_sdc(track))
    assert route.path_length == pytest.approx(10 * math.pi, rel=2e-3)  # chords of the logged positions
    p = route.project(20 * math.sin(0.5), 20 - 20 * math.cos(0.5))
    assert p.s == pytest.approx(20 * 0.5, rel=2e-3) and abs(p.lateral) < 0.02
    assert p.heading == pytest.approx(0.5, abs=0.03)
    # The extension continues north (the end heading).
    np.testing.assert_allclose(route.points[-1], [20, 20 + 50], atol=0.2)


def test_hint_keeps_the_right_leg_of_a_hairpin():
    # Out along y = 0 for 40 m, a tight U-turn, back along y = 6: a point at (20, 3.2) is nearer the return leg
    # (2.8 m) than the outbound one (3.2 m), but an ego that is on the outbound leg keeps it.
    t = np.linspace(0, 1, 91)
    out = np.stack([80 * t, np.zeros(91)], 1)[:46]
    turn = np.stack([40 + 3 * np.sin(np.linspace(0, np.pi, 10)), 3 - 3 * np.cos(np.linspace(0, np.pi, 10))], 1)
    back = np.stack([np.linspace(40, 0, 35), np.full(35, 6.0)], 1)
    xy = np.concatenate([out, turn, back])[:91]
    yaw = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0]))
    route = build_route(scenario_with_sdc(np.concatenate([xy, yaw[:, None]], 1)))
    assert route.project(20.0, 3.2).s > 50.0  # globally: the return leg
    p = route.project(20.0, 3.2, s_hint=19.0)
    assert p.s == pytest.approx(20.0, abs=0.01) and p.lateral == pytest.approx(3.2, abs=0.01)


def test_short_path_completion_by_end_distance():
    jitter = np.random.default_rng(0).normal(0, 0.03, (91, 2))  # a standing car's position noise
    track = np.concatenate([jitter + [5.0, 5.0], np.zeros((91, 1))], axis=1)
    route = build_route(scenario_with_sdc(track))
    assert route.is_short and route.path_length < 1.0  # jitter does not add up to metres of path
    assert route.completion(0.0, 5.5, 6.0) == 1.0  # within 2 m of the end
    assert route.completion(0.0, 8.0, 5.0) == 0.0
    # 4 m in 9 s: still a short path.
    route = build_route(scenario_with_sdc(constant_track(0.0, 0.0, 0.0, 4.0 / 9.0)))
    assert route.is_short and route.path_length == pytest.approx(4.0, abs=0.05)
    assert route.completion(4.0, 3.0, 1.5) == 1.0


def test_only_valid_frames_make_the_route():
    track = constant_track(0.0, 0.0, 0.0, 10.0)
    track[60:, 1] = 500.0  # garbage on invalid frames
    valid = np.arange(91) < 60
    route = build_route(scenario_with_sdc(track, valid))
    assert route.path_length == pytest.approx(59.0, abs=1e-3)
    x, y, yaw, speed = logged_ego_poses(scenario_with_sdc(track, valid), 5)
    assert x.shape == (451,) and np.all(y == 0.0)  # held after the last valid frame, never read from garbage
    assert x[300] == pytest.approx(59.0, abs=1e-3) and x[-1] == pytest.approx(59.0, abs=1e-3)
