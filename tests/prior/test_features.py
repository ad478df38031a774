"""Feature building on hand-made scenes: frame transforms, map chunks, masks of missing history, goal candidates."""

from __future__ import annotations

import numpy as np
import pytest
from prior_scenes import scene, two_car_scene

from catbench.constants import CURRENT_INDEX, N_FRAMES
from catbench.prior.config import PriorConfig
from catbench.prior.features import (
    HISTORY,
    STEP_FEATURES,
    kinematic_goals,
    map_chunks,
    target_features,
    to_local,
    to_scene,
)

CFG = PriorConfig()


def test_frame_round_trip_and_rotation():
    origin = np.array([10.0, 5.0])
    heading = np.pi / 2
    # A point 3 m ahead of a north-facing agent is at +x in its frame; one 2 m to its left (west) at +y.
    pts = np.array([[10.0, 8.0], [8.0, 5.0]])
    np.testing.assert_allclose(to_local(pts, origin, heading), [[3.0, 0.0], [0.0, 2.0]], atol=1e-12)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(7, 2)) * 50
    np.testing.assert_allclose(to_scene(to_local(q, origin, 1.3), origin, 1.3), q, atol=1e-9)


def test_map_chunks_resample_at_spacing_and_share_end_points():
    s = two_car_scene()
    chunks = map_chunks(s.road_map, CFG)
    lane = chunks.points[chunks.is_lane]
    mask = chunks.mask[chunks.is_lane]
    gaps = np.linalg.norm(np.diff(lane, axis=1), axis=-1)[mask[:, 1:]]
    np.testing.assert_allclose(gaps, CFG.point_spacing, atol=1e-4)
    # 400 m lanes: 201 samples each, cut into chunks of 10 points that share their end points.
    assert chunks.is_lane.sum() == 2 * int(np.ceil(200 / 9))
    east = lane[np.all(np.abs(lane[..., 1] + 2.0) < 1e-4, axis=1)]
    np.testing.assert_allclose(east[0, -1], east[1, 0], atol=1e-5)
    d = chunks.direction[chunks.is_lane][mask]
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-5)
    assert set(chunks.type_id[chunks.is_lane]) == {1} and set(chunks.type_id[~chunks.is_lane]) == {4}


def test_target_features_are_in_the_target_frame():
    s = two_car_scene()
    chunks = map_chunks(s.road_map, CFG)
    f = target_features(s, 1, chunks, CFG)  # the westbound adversary at (60, 2), heading pi
    steps = f["agent"][: HISTORY * STEP_FEATURES].reshape(HISTORY, STEP_FEATURES)
    np.testing.assert_allclose(steps[-1, :4], [0, 0, 1, 0], atol=1e-5)  # at the origin, facing +x
    np.testing.assert_allclose(steps[-1, 4:6], [8.0, 0.0], atol=1e-4)  # 8 m/s forwards
    np.testing.assert_allclose(steps[0, :2], [-8.0, 0.0], atol=1e-4)  # 1 s earlier it was 8 m behind
    # Neighbours within 60 m: the parked car at (20, -2), 40 m ahead and 4 m to the left in the target frame
    # (the SDC, 60.1 m away, is outside the radius).
    assert f["nbr_mask"].sum() == 1
    nb = f["nbr"][0][: HISTORY * STEP_FEATURES].reshape(HISTORY, STEP_FEATURES)
    np.testing.assert_allclose(nb[-1, :2], [40.0, 4.0], atol=1e-4)
    # Its own lane (y = +2 in the scene, travelling -x) runs along +x in its frame with tangent (1, 0).
    lane, mask = f["lane"], f["lane_mask"]
    own = mask & (np.abs(lane[..., 1]) < 1e-3)
    assert own.sum() > 20
    np.testing.assert_allclose(lane[own][:, 2:], np.tile([1.0, 0.0], (own.sum(), 1)), atol=1e-5)
    np.testing.assert_allclose(f["future"][-1], [64.0, 0.0], atol=1e-3)
    assert f["future_mask"].all() and not f["infl_mask"]


def test_missing_history_is_masked_and_zeroed():
    valid = np.ones((2, N_FRAMES), bool)
    valid[0, :4] = False
    s = scene([(0.0, -2.0, 0.0, 5.0), (30.0, 2.0, np.pi, 5.0)], valid=valid)
    f = target_features(s, 0, map_chunks(s.road_map, CFG), CFG)
    steps = f["agent"][: HISTORY * STEP_FEATURES].reshape(HISTORY, STEP_FEATURES)
    assert np.all(steps[:4] == 0.0) and np.all(steps[4:, -1] == 1.0)
    assert not np.any(f["lane"][~f["lane_mask"]])


def test_influencer_input_uses_the_given_future():
    s = two_car_scene()
    fut = np.full((80, 2), np.nan)
    fut[4] = [0.0, -2.0]  # frame 15: at the SDC's start
    f = target_features(s, 0, map_chunks(s.road_map, CFG), CFG, influencer=1, influencer_future=fut)
    assert f["infl_mask"] and f["infl"][0, 2] == 1.0 and f["infl"][1:, 2].sum() == 0
    np.testing.assert_allclose(f["infl"][0, :2], [0.0, 0.0], atol=1e-5)
    with pytest.raises(ValueError, match="influencer future"):
        target_features(s, 0, map_chunks(s.road_map, CFG), CFG, influencer=1, influencer_future=fut[:10])


def test_kinematic_goals_match_integrated_arcs():
    goals, mask = kinematic_goals(10.0, CFG)
    assert goals.shape == (CFG.n_kin, 4) and mask[-1] and np.all(goals[-1] == [0, 0, 1, 0])
    speeds = np.concatenate([np.array(CFG.kin_speed_factors) * 10.0, CFG.kin_abs_speeds])
    for k, (u, w) in enumerate((u, w) for u in speeds for w in CFG.kin_yaw_rates):
        t = np.linspace(0.0, 8.0, 80001)
        h = w * t
        x = np.trapezoid(u * np.cos(h), t)
        y = np.trapezoid(u * np.sin(h), t)
        np.testing.assert_allclose(goals[k, :2], [x, y], atol=1e-3)
        np.testing.assert_allclose(goals[k, 2:], [np.cos(8 * w), np.sin(8 * w)], atol=1e-6)
    # A stopped car: relative speeds collapse onto the stopping point and are masked; absolute ones stay.
    _, mask0 = kinematic_goals(0.0, CFG)
    assert mask0.sum() == len(CFG.kin_abs_speeds) * len(CFG.kin_yaw_rates) + 1
    assert CURRENT_INDEX == 10
