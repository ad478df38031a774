"""Realism and fault metrics on hand-built highway scenes (catbench.testing), with hand-worked values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catbench.bench.realism import FEATURES, realism_score, sample_of, wasserstein
from catbench.bench.realism.fault import (
    avoidable_by_braking,
    classify_contact,
    deviation_frame,
    forward_speed,
)
from catbench.bench.realism.features import (
    Others,
    lane_misalignment,
    logged_others,
    map_segments,
    signed_edge_distance,
    time_to_collision,
    track_features,
)
from catbench.bench.realism.score import FeatureSample, bernoulli_likelihood, histogram_likelihood
from catbench.constants import CURRENT_INDEX, N_FRAMES
from catbench.scenario.types import MapFeatureType
from catbench.testing import constant_track, handmade_scenario, road_map

FUT = slice(CURRENT_INDEX + 1, N_FRAMES)
EDGES = [np.array([[-300.0, -6.0], [600.0, -6.0]]), np.array([[600.0, 6.0], [-300.0, 6.0]])]
"""A straight two-lane highway along +x, edges drawn with the road on their left."""


def highway(tracks, adversary=1):
    scenario = handmade_scenario(tracks, edges=EDGES, adversary=adversary)
    lanes = [(MapFeatureType.LANE_FREEWAY, np.array([[-300.0, y], [600.0, y]])) for y in (-2.0, 2.0)]
    edges = [(MapFeatureType.ROAD_EDGE_BOUNDARY, e) for e in EDGES]
    return scenario.replace(road_map=road_map([*edges, *lanes])).validate()


def random_scene(rng):
    """Ego and a logged opponent driving along the lanes at 10..20 m/s with a gentle constant acceleration."""
    speeds = rng.uniform(10.0, 20.0, 2)
    accels = rng.uniform(-0.5, 0.5, 2)
    ego = constant_track(0.0, -2.0, 0.0, speeds[0], accels[0])
    adv = constant_track(rng.uniform(-60.0, 60.0), 2.0, 0.0, speeds[1], accels[1])
    return highway([ego, adv])


def with_future(scenario, future_xyyaw):
    """The scene with the opponent's frames 11..90 replaced (the plan played as if it were the log)."""
    a = scenario.adversary
    x, y, yaw = scenario.x.copy(), scenario.y.copy(), scenario.yaw.copy()
    x[a, FUT], y[a, FUT], yaw[a, FUT] = (np.asarray(future_xyyaw[:, i], np.float32) for i in range(3))
    return scenario.replace(x=x, y=y, yaw=yaw)


def future(scenario):
    a = scenario.adversary
    return np.stack([scenario.x[a, FUT], scenario.y[a, FUT], scenario.yaw[a, FUT]], axis=-1).astype(np.float64)


def teleport(xyyaw):
    out = xyyaw.copy()
    out[40:, 0] += 10.0
    return out


def hard_brake(xyyaw):
    """15 m/s^2 from frame 21 to a stop."""
    out = xyyaw.copy()
    v0 = np.linalg.norm(out[10] - out[9]) / 0.1
    t = np.arange(len(out) - 10) * 0.1
    s = np.where(t < v0 / 15.0, v0 * t - 7.5 * t * t, v0 * v0 / 30.0)
    out[10:, 0] = out[10, 0] + s
    return out


def u_turn(xyyaw):
    """A 4 m-radius half circle from the right lane into the left one, at the logged speed, then back the other
    way."""
    out = xyyaw.copy()
    v = np.linalg.norm(out[1, :2] - out[0, :2]) / 0.1
    start = out[10].copy()
    theta = np.minimum(np.arange(len(out) - 10) * 0.1 * v / 4.0, np.pi)
    turned = np.arange(len(out) - 10) * 0.1 * v - np.pi * 4.0
    back = np.where(turned > 0, turned, 0.0)
    out[10:, 0] = start[0] + 4.0 * np.sin(theta) - back
    out[10:, 1] = start[1] - 4.0 + 4.0 * np.cos(theta)
    out[10:, 2] = theta
    return out


@pytest.fixture(scope="module")
def scenes():
    rng = np.random.default_rng(0)
    return [random_scene(rng) for _ in range(60)]


@pytest.fixture(scope="module")
def reference(scenes):
    return sample_of(scenes[:30])


def test_hand_worked_map_and_interaction_features():
    edges = np.concatenate([np.stack([e[:-1], e[1:]], 1) for e in EDGES])
    np.testing.assert_allclose(signed_edge_distance(np.array([[0.0, 0.0], [0.0, -7.0]]), edges), [-6.0, 1.0])
    lanes = np.array([[[-10.0, 2.0], [10.0, 2.0]]])
    np.testing.assert_allclose(lane_misalignment(np.zeros((2, 2)), np.array([np.pi - 1e-9, 0.5]), lanes), [np.pi, 0.5])
    # A car 20 m ahead (centres), both 4.5 m long, closing at 10 m/s: the 15.5 m gap closes in 1.55 s.
    ahead = Others(np.array([[[20.0, 0.5]]]), np.zeros((1, 1)), np.array([[[5.0, 0.0]]]), np.array([[4.5, 2.0]]),
                   np.ones((1, 1), bool), np.array([False]))  # fmt: skip
    ttc = time_to_collision(np.zeros((1, 2)), np.zeros(1), np.array([15.0]), np.array([4.5, 2.0]), ahead)
    np.testing.assert_allclose(ttc, [1.55])


def test_hand_worked_likelihoods():
    # Bins [0, 1), [1, 2]; sim counts 3 and 1 plus 0.1 each: p = 3.1 / 4.2, 1.1 / 4.2.
    sim, ref = np.array([0.5, 0.5, 0.5, 1.5]), np.array([1.5])
    assert histogram_likelihood(sim, ref, (0.0, 2.0, 2)) == pytest.approx(1.1 / 4.2)
    assert histogram_likelihood(sim, np.array([0.5, 1.5]), (0.0, 2.0, 2)) == pytest.approx(
        math.sqrt(3.1 / 4.2 * 1.1 / 4.2))
    # One of four plans collides: p = 1.001 / 4.002; a logged track that does not: 1 - p.
    flags = np.array([True, False, False, False])
    assert bernoulli_likelihood(flags, np.array([False])) == pytest.approx(3.001 / 4.002)


def test_logged_replays_score_as_the_logs_do(scenes, reference):
    own, _ = realism_score(reference, reference)
    replay, _ = realism_score(sample_of(scenes[30:]), reference)
    assert replay == pytest.approx(own, abs=0.03)


@pytest.mark.parametrize("edit", [teleport, hard_brake, u_turn])
def test_implausible_plans_score_lower(scenes, reference, edit):
    """Every edit lowers the score; the U-turn (off-road, against the lane) far. A teleport or a hard brake lasts a
    few frames of 80 and the kinematic features weigh 0.20, so the likelihood hardly sees them (WOSAC's direction
    scores the logs under the plans' histograms): their Wasserstein distances are what jumps, >= 10x the replays'."""
    logs = sample_of(scenes[30:])
    own, _ = realism_score(logs, reference)
    bad = sample_of([with_future(s, edit(future(s))) for s in scenes[30:]])
    score, per = realism_score(bad, reference)
    assert score < own, (score, own, per)
    if edit is u_turn:
        assert score < own - 0.3 and per["offroad"] < 0.01
    else:
        assert wasserstein(bad, reference)["accel"] > 10 * wasserstein(logs, reference)["accel"]


def test_features_of_a_logged_track_are_finite_on_the_road(scenes):
    s = scenes[0]
    feats = track_features(s, s.adversary, future(s), logged_others(s, s.adversary), *map_segments(s))
    assert feats.values.shape == (len(FEATURES), 80)
    assert np.all(feats.feature("edge_distance") < 0) and not feats.wrong_way and not feats.collision_other
    assert feats.red_light is None  # the hand-built scene has no signals
    FeatureSample.pool([feats.values], [{"collision_other": False, "offroad": False, "wrong_way": False,
                                         "red_light": None}])  # fmt: skip


def first_contact(ego, plan):
    from catbench.geometry import boxes_overlap, make_boxes

    a = make_boxes(ego[FUT, 0], ego[FUT, 1], ego[FUT, 2], 4.5, 2.0)
    b = make_boxes(plan[:, 0], plan[:, 1], plan[:, 2], 4.5, 2.0)
    return CURRENT_INDEX + 1 + int(np.argmax(boxes_overlap(a, b)))


def test_rear_end_by_the_adversary_is_not_avoidable_by_braking():
    # Ego at 10 m/s, the adversary 20 m behind at 20 m/s: the centres are 20 - 10 t apart, under 4.5 m from
    # t = 1.6 s, frame 16 (ego x 16, adversary x 12).
    ego = constant_track(0.0, 0.0, 0.0, 10.0)
    plan = constant_track(-20.0, 0.0, 0.0, 20.0)[FUT]
    frame = first_contact(ego, plan)
    assert frame == 16
    assert classify_contact(ego[frame], plan[frame - 11], forward_speed(ego[: frame + 1], frame)) == (
        "rear_end_by_adversary")
    assert not avoidable_by_braking(ego[: frame + 1], np.array([4.5, 2.0]), plan, np.ones(80, bool),
                                    np.array([4.5, 2.0]), CURRENT_INDEX + 1)  # fmt: skip


def test_cut_in_with_room_to_brake_is_avoidable():
    # Ego at 15 m/s; the adversary 30 m ahead at 10 m/s in the lane 3.5 m to the left moves across over frames
    # 20..30. Its centre is 1 m off its logged lane from frame 23 (3.5 * 3 / 10 = 1.05 m); the ego then stops
    # within 15^2 / 12 = 18.75 m while the gap (30 - 5 t at t = 2.3 s: 18.5 m) keeps opening as the adversary
    # drives on. Without braking the ego runs into its rear when the gap falls under 4.5 m, at frame 52.
    ego = constant_track(0.0, 0.0, 0.0, 15.0)
    logged = constant_track(30.0, 3.5, 0.0, 10.0)[FUT]
    plan = logged.copy()
    frames = np.arange(CURRENT_INDEX + 1, N_FRAMES)
    plan[:, 1] = 3.5 * (1.0 - np.clip((frames - 20) / 10.0, 0.0, 1.0))
    frame = first_contact(ego, plan)
    assert frame == 52
    assert classify_contact(ego[frame], plan[frame - 11], 15.0) == "ego_rear_ends"
    start = deviation_frame(plan[:, :2], logged[:, :2], np.ones(80, bool))
    assert start == 23
    assert avoidable_by_braking(ego[: frame + 1], np.array([4.5, 2.0]), plan, np.ones(80, bool),
                                np.array([4.5, 2.0]), start)  # fmt: skip


def test_head_on_and_side_contacts():
    assert classify_contact(np.array([0.0, 0.0, 0.0]), np.array([4.0, 0.0, np.pi]), 10.0) == "head_on"
    assert classify_contact(np.array([0.0, 0.0, 0.0]), np.array([1.0, 2.5, -np.pi / 2]), 10.0) == "side"
    # Hit from behind while reversing into the adversary: not the adversary's rear-end.
    assert classify_contact(np.array([0.0, 0.0, 0.0]), np.array([-4.0, 0.0, 0.0]), -2.0) == "side"


def test_realism_table_and_plot(tmp_path):
    from catbench.bench.generation.plots import plot_realism
    from catbench.bench.generation.table import realism_table

    figures = {"score": 0.5, "w1": {"speed": 1.0, "accel": 2.0, "yaw_rate": 0.1},
               "rates": {"collision_other": 0.25, "wrong_way": 0.0, "red_light": None}}  # fmt: skip
    share = {"share": 0.5, "ci95": [0.2, 0.8], "k": 2, "n": 4}
    summary = {"logs": {}, "methods": {"cat1": {"label": "CAT (N=1)", "realistic_share": share, "realism": {
        "horizon": figures, "agents": {"replay": {"score": 0.5, "realistic_share": 0.5, "ego_at_fault_share": 0.5,
                                                  "avoidable_share": 0.25}}},
        "agents": {"replay": {"attack_success_rate": 0.8, "attack_success_ci95": [0.5, 0.9]}}}}}  # fmt: skip
    row = realism_table(summary)[-1]
    assert row == "| CAT (N=1) | 50.0 % [20, 80] | 0.500 | 1.00 | 2.00 | 0.100 | 25.0 % | 0.0 % | – | 50 % / 25 % |"
    assert plot_realism(summary, tmp_path / "realism.png").stat().st_size > 0
