"""Per-plan realism and the traffic-rule flags: hand-worked measures on hand-built scenes, and the WOMD train logs'
model judging hand-built unrealistic plans, logged plans of five kinds and three unrealistic plug-in generators."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from catbench.bench.realism.episode import plan_features
from catbench.bench.realism.features import logged_others, map_segments, track_features
from catbench.bench.realism.flags import longest_run, red_light_run, wrong_way
from catbench.bench.realism.gate import raw_measures
from catbench.bench.realism.model import fit_density, fit_model, frame_loglik, summaries
from catbench.bench.realism.reference import logged_features
from catbench.constants import CURRENT_INDEX, DT, N_FRAMES
from catbench.scenario.types import LaneState, MapFeatureType, TrafficLights
from catbench.testing import constant_track, handmade_scenario, road_map

EDGES = [np.array([[-300.0, -6.0], [600.0, -6.0]]), np.array([[600.0, 6.0], [-300.0, 6.0]])]
"""A straight two-way road along x: its lanes are y = -2 (towards +x) and y = +2 (towards -x)."""
FUT = slice(CURRENT_INDEX + 1, N_FRAMES)


def two_way(tracks, lanes=None, exits=None):
    scenario = handmade_scenario(tracks, edges=EDGES)
    lanes = lanes or [np.array([[-300.0, -2.0], [600.0, -2.0]]), np.array([[600.0, 2.0], [-300.0, 2.0]])]
    features = [(MapFeatureType.ROAD_EDGE_BOUNDARY, e) for e in EDGES]
    features += [(MapFeatureType.LANE_SURFACE_STREET, lane) for lane in lanes]
    return scenario.replace(road_map=road_map(features, exits=exits)).validate()


def xy_of(scenario, agent=1):
    return np.stack([scenario.x[agent, FUT], scenario.y[agent, FUT]], axis=-1).astype(np.float64)


def test_raw_measures_of_a_one_frame_jump_and_of_reversing():
    context = np.array([[0.0, 0.0], [1.0, 0.0]])  # 10 m/s along x into frame 10
    future = np.stack([np.arange(2.0, 8.0), np.zeros(6)], axis=-1)
    future[2, 1] = 8.0  # frame 13 jumps 8 m sideways and back
    m = raw_measures(context, future, np.zeros(6), DT)
    # Velocities (10, 0), (10, 0), (10, 80), (10, -80), (10, 0): the largest change is 160 m/s in one frame.
    assert m["jump"] == pytest.approx(1600.0) and m["lateral"] == pytest.approx(80.0) and m["reverse"] == 0.0
    backwards = raw_measures(context, -future[:, :1] * [1.0, 0.0], np.zeros(6), DT)
    assert backwards["reverse"] == pytest.approx(30.0)  # from x = 1 to x = -2 in the first frame


def test_longest_run():
    assert longest_run(np.array([0, 1, 1, 0, 1, 1, 1], bool)) == 3 and longest_run(np.zeros(4, bool)) == 0


def test_wrong_way_is_against_the_lane_for_one_second():
    ego = constant_track(0.0, 2.0, np.pi, 10.0)
    for y, yaw, expected in ((-2.0, np.pi, True), (-2.0, 0.0, False), (2.0, np.pi, False), (-30.0, np.pi, False)):
        s = two_way([ego, constant_track(100.0, y, yaw, 10.0)])
        assert wrong_way(s, xy_of(s)) is expected, (y, yaw)
    s = two_way([ego, constant_track(100.0, -2.0, np.pi, 10.0)])
    assert not wrong_way(s, xy_of(s)[:9]) and wrong_way(s, xy_of(s)[:10])  # 9 frames, then 10 (1 s)
    # Over the centre line (y = -0.5): the opposing lane 1.5 m away, its own 2.5 m (under `ALIGNED_REACH`).
    assert not wrong_way(s, xy_of(s) + [0.0, 1.5])


def test_no_wrong_way_on_a_junction_connector():
    """Lane 0 ends at x = 0 and branches into 1 (straight on) and 2 (a turn): both are connectors."""
    lanes = [np.array([[-300.0, -2.0], [0.0, -2.0]]), np.array([[0.0, -2.0], [300.0, -2.0]]),
             np.array([[0.0, -2.0], [20.0, -20.0]]), np.array([[300.0, 2.0], [-300.0, 2.0]])]  # fmt: skip
    s = two_way([constant_track(0.0, 2.0, np.pi, 10.0), constant_track(250.0, -2.0, np.pi, 10.0)], lanes,
                exits={2: [3, 4]})  # fmt: skip (features 0, 1 are the edges)
    assert not wrong_way(s, xy_of(s)[:40])  # x from 249 down to 210, along connector 3


def lit(scenario, state: LaneState):
    """The scene with one signal on lane 0 (feature 2), its stop line at x = 0, in `state` throughout."""
    lights = TrafficLights(np.array([2]), np.array([[0.0, -2.0]], np.float32),
                           np.full((1, N_FRAMES), int(state), np.int8))  # fmt: skip
    return scenario.replace(traffic_lights=lights).validate()


def turning(x0: float, turn: float) -> np.ndarray:
    """[T, 3] at 10 m/s along y = -2 from x0 (frame 0), turning by `turn` rad over 3 s once past x = 5."""
    track = constant_track(x0, -2.0, 0.0, 10.0)
    yaw = np.clip((track[:, 0] - 5.0) / 30.0, 0.0, 1.0) * turn
    step = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1) * 10.0 * DT
    xy = track[0, :2] + np.concatenate([[[0.0, 0.0]], np.cumsum(step[:-1], axis=0)])
    return np.concatenate([xy, yaw[:, None]], axis=-1)


@pytest.mark.parametrize("x0, turn, state, expected", [
    (-25.0, 0.0, LaneState.STOP, True),  # straight on through red (the front crosses 1.3 s after frame 10)
    (-25.0, math.pi / 2, LaneState.STOP, True),  # a left turn on red
    (-25.0, -math.pi / 2, LaneState.STOP, False),  # right on red is permitted
    (-25.0, 0.0, LaneState.GO, False),
    (-12.0, 0.0, LaneState.STOP, False),  # its front (2.25 m ahead of the centre) is past the line at frame 10
    (-13.0, 0.0, LaneState.STOP, False),  # 0.75 m before it: at the line (the stop points' precision)
])  # fmt: skip
def test_red_light_rule(x0, turn, state, expected):
    track = turning(x0, turn)
    s = lit(two_way([constant_track(0.0, 2.0, np.pi, 10.0), track]), state)
    now = slice(CURRENT_INDEX, N_FRAMES)
    assert red_light_run(s, track[now, :2], track[now, 2], 4.5) is expected


def test_red_light_needs_signal_states():
    s = two_way([constant_track(0.0, 2.0, np.pi, 10.0), constant_track(-30.0, -2.0, 0.0, 10.0)])
    assert red_light_run(s, xy_of(s), np.zeros(80), 4.5) is None


def test_hand_worked_density_and_summaries():
    """20 frames at 10 m/s, every kinematic feature 0: each density is (20 + 0.5) / (20 + 0.5 bins) / bin width."""
    values = np.zeros((9, 20))
    values[0] = 10.0
    density = fit_density([values])
    expected = sum(math.log(20.5 / (20 + 0.5 * b) / w) for b, w in ((60, 0.5), (60, 2.0), (48, 0.05), (60, 0.2),
                                                                    (48, 0.5)))  # fmt: skip
    np.testing.assert_allclose(frame_loglik(density, values), expected)
    assert summaries(np.array([0.0] * 10 + [-10.0] * 5)) == pytest.approx((-10.0 / 3.0, -10.0))
    assert summaries(np.array([-1.0, -3.0])) == pytest.approx((-2.0, -2.0))


def test_model_percentile_and_gate_by_hand():
    values = np.zeros((9, 20))
    values[0] = 10.0
    gate = {"jump": 1.0, "lateral": 0.1, "reverse": 0.0, "accel": 1.0, "yaw_rate": 0.1, "offroad": -1.0,
            "spawn_overlap": False, "wrong_way": False}  # fmt: skip
    model = fit_model([(values, gate)] * 10)
    assert model.judge(values, gate).realistic and model.judge(values, gate).percentile == 1.0
    jolt = values.copy()
    jolt[1, 5] = 9.0  # one frame at 9 m/s^2, never seen in the logs
    assert model.judge(jolt, gate).percentile == 0.0 and not model.judge(jolt, gate).realistic
    verdict = model.judge(values, {**gate, "jump": 2.0, "wrong_way": True})
    assert not verdict.realistic and verdict.gate_failures == ("jump", "wrong_way")
    with pytest.raises(ValueError, match="at least 5"):
        fit_model([(values, gate)] * 4)


# ---------------------------------------------------------------------------------------------------------------
# The WOMD train logs' model


@pytest.fixture(scope="module")
def model(womd_bank):
    from catbench.bench.realism import reference_model

    return reference_model(womd_bank)


def verdict_of(model, scenario, future_xyyaw):
    a = scenario.adversary
    feats = track_features(scenario, a, future_xyyaw, logged_others(scenario, a), *map_segments(scenario))
    return model.judge(feats.values, feats.gate)


def hand_built(edit=None):
    """The opponent driving along its lane at 10 m/s, its frames 11..90 changed by `edit` ([80, 3] -> [80, 3])."""
    track = constant_track(-50.0, -2.0, 0.0, 10.0)
    s = two_way([constant_track(100.0, 2.0, np.pi, 10.0), track])
    return s, track[FUT] if edit is None else edit(track[FUT].copy())


def teleport(f):
    f[29, 1] += 8.0
    return f


def hard_brake(f):
    t = np.arange(1, 81) * DT
    f[:, 0] = -50.0 + 10.0 * CURRENT_INDEX * DT + np.where(t < 10.0 / 15.0, 10.0 * t - 7.5 * t * t, 10.0 / 3.0)
    return f


def off_road(f):
    """A smooth 30 m drift to the right over 8 s: 22 m beyond the road edge at the end."""
    f[:, 1] += -30.0 * (1.0 - np.cos(np.linspace(0.0, np.pi, 80))) / 2.0
    f[:, 2] = np.arctan2(np.gradient(f[:, 1]), np.gradient(f[:, 0]))
    return f


@pytest.mark.parametrize("edit, failure", [(teleport, "jump"), (hard_brake, "accel"), (off_road, "offroad")])
def test_hand_built_unrealistic_plans(model, edit, failure):
    s, straight = hand_built()
    assert verdict_of(model, s, straight).realistic
    verdict = verdict_of(model, *hand_built(edit))
    assert not verdict.realistic and failure in verdict.gate_failures, verdict


def test_a_nose_first_wrong_way_driver_is_unrealistic(model):
    """Driving -x in the +x lane (history too), heading and motion agreeing: only the wrong-way flag fails."""
    track = constant_track(150.0, -2.0, np.pi, 10.0)
    s = two_way([constant_track(-100.0, 2.0, 0.0, 10.0), track])
    verdict = verdict_of(model, s, track[FUT])
    assert not verdict.realistic and verdict.gate_failures == ("wrong_way",)


LOGGED_KINDS = {"straight": ("e982a5f3a174190d", -5, 5), "left turn": ("e48750b5053c8b0f", 60, 150),
                "right turn": ("82b1ab062e7abaf3", -120, -60), "U-turn": ("452c4c7f3644e271", 150, 210),
                "lane change": ("7c5a5b46c111a8ab", -5, 5)}  # fmt: skip
"""WOMD test scenes whose logged opponent is of each kind: its net heading change (deg) within the bounds."""


@pytest.mark.parametrize("kind", list(LOGGED_KINDS))
def test_logged_plans_of_each_kind_are_realistic(womd_bank, model, kind):
    sid, lo, hi = LOGGED_KINDS[kind]
    s = womd_bank.load(sid)
    a, n = s.adversary, int(s.valid[s.adversary, CURRENT_INDEX:].sum())
    turn = np.rad2deg(np.unwrap(s.yaw[a, CURRENT_INDEX : CURRENT_INDEX + n].astype(np.float64)))
    assert lo <= turn[-1] - turn[0] <= hi
    feats, _ = logged_features(s)
    assert model.judge(feats.values, feats.gate).realistic


def test_logged_flags(womd_bank):
    """Three logged right turns on red (creeping into the turn with the front already over the line) are not
    red-light runs, a logged left turn is not wrong-way, and the one logged opponent in the opposing lane is."""
    right_on_red = ("82b1ab062e7abaf3", "cec70b4f834af3f6", "f3fe300ab556ee9d")
    assert [logged_features(womd_bank.load(sid))[0].red_light for sid in right_on_red] == [False] * 3
    assert not logged_features(womd_bank.load("e48750b5053c8b0f"))[0].wrong_way
    assert logged_features(womd_bank.load("69837d1d065963c7"))[0].wrong_way


@pytest.fixture
def plugin(monkeypatch):
    """The plug-in file imported (its three generators registered) and unregistered afterwards."""
    from catbench.adversary import unregister_generator

    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    monkeypatch.delitem(sys.modules, "unrealistic_plugin", raising=False)
    import unrealistic_plugin

    yield unrealistic_plugin
    for kind in ("brake", "teleport", "reverse"):
        unregister_generator(f"unreal_{kind}")


def test_unrealistic_plugin_generators(womd_bank, model, plugin):
    """The three plug-in generators on the logged path of the first 30 test scenes: each under 20 % realistic."""
    from catbench.adversary import get_generator

    scenes = [womd_bank.load(sid) for sid in womd_bank.ids("test")[:30]]
    scenes = [s for s in scenes if logged_features(s) is not None]
    for kind in ("brake", "teleport", "reverse"):
        gen = get_generator(f"unreal_{kind}", base="raw")
        verdicts = []
        for s in scenes:
            plan = gen.generate(s, None, np.random.default_rng(0))
            feats = plan_features(s, plan, logged_others(s, plan.opponent), map_segments(s))
            verdicts.append(model.judge(feats.values, feats.gate).realistic)
        assert np.mean(verdicts) < 0.2, kind
