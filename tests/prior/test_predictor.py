"""`predict`, batched and conditional prediction, and the mixture density, on an untrained tiny network."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from prior_scenes import two_car_scene
from scipy import stats

from catbench.kinematics import moving_average_yaw
from catbench.prior.model import PriorNet
from catbench.prior.predictor import Forecast, Request, TrafficPrior


@pytest.fixture
def prior(tiny_config) -> TrafficPrior:
    torch.manual_seed(0)
    return TrafficPrior(PriorNet(tiny_config))


def test_predict_shapes_probabilities_and_yaw_rule(prior):
    s = two_car_scene()
    traj, probs = prior.predict(s, 1, num_modes=32)
    assert traj.shape == (32, 80, 3) and probs.shape == (32,)
    assert np.all(np.isfinite(traj)) and abs(probs.sum() - 1.0) < 1e-9
    assert np.all(np.diff(probs) <= 1e-12)  # most probable first
    start = np.array([s.x[1, 10], s.y[1, 10]], np.float64)
    np.testing.assert_allclose(traj[..., 2], moving_average_yaw(traj[..., :2], start, float(s.yaw[1, 10])))
    assert len({tuple(np.round(t[-1, :2], 6)) for t in traj}) == 32  # distinct goals, no duplicates


def test_same_input_same_candidates_and_batched_agrees(prior):
    s = two_car_scene()
    a = prior.predict(s, 0)
    b = prior.predict(s, 0)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    batched = prior.predict_batch([(s, 0), (s, 1), Request(s, 2)], num_modes=8)
    assert [t.shape for t, _ in batched] == [(8, 80, 3)] * 3
    # A batched and a single call run other BLAS kernels (float32 sums in another order; on this Intel machine's
    # MKL, unlike the AMD one's, enough to move a goal score by ~1e-6): a near-tie in the goal selection can then
    # pick another goal for one mode. Every other mode must agree.
    single = prior.predict(s, 0, num_modes=8)[0]
    agree = np.abs(batched[0][0] - single).max(axis=(1, 2)) < 1e-3
    assert agree.sum() >= 7, agree


def test_conditional_input_changes_the_prediction(prior):
    s = two_car_scene()
    marginal = prior.predict(s, 0, 6)[0]
    fut = np.stack([np.linspace(0.0, 5.0, 80), np.full(80, -2.0)], -1)
    cond = prior.predict_conditional(s, 0, 1, fut, 6)[0]
    assert not np.allclose(marginal, cond)
    np.testing.assert_array_equal(cond, prior.predict_conditional(s, 0, 1, fut, 6)[0])


def _forecast(means, scales, probs) -> Forecast:
    m = len(probs)
    return Forecast(
        trajectories=np.zeros((m, 80, 3)),
        probs=np.asarray(probs, np.float64),
        mean_local=np.asarray(means, np.float64),
        scale=np.asarray(scales, np.float64),
        goals_local=np.zeros((m, 2)),
        origin=np.array([3.0, -1.0]),
        heading=0.5,
    )


def test_log_likelihood_is_the_laplace_mixture():
    rng = np.random.default_rng(0)
    means = rng.normal(size=(2, 80, 2)) * 3
    scales = rng.uniform(0.3, 2.0, size=(2, 80, 2))
    f = _forecast(means, scales, [0.3, 0.7])
    y_local = means[1] + rng.normal(size=(80, 2)) * 0.5
    c, s = np.cos(0.5), np.sin(0.5)
    y_scene = y_local @ np.array([[c, s], [-s, c]]) + f.origin
    per_mode = [stats.laplace.logpdf(y_local, means[m], scales[m]).sum() + np.log(f.probs[m]) for m in range(2)]
    np.testing.assert_allclose(f.log_likelihood(y_scene), np.logaddexp(*per_mode), rtol=1e-10)


def test_density_integrates_to_one_along_each_axis():
    """For one mode, integrating the density over one coordinate leaves the product of the others' densities."""
    means = np.zeros((1, 80, 2))
    scales = np.full((1, 80, 2), 0.7)
    scales[0, 79, 0] = 1.9
    f = _forecast(means, scales, [1.0])
    c, s = np.cos(0.5), np.sin(0.5)
    rot = np.array([[c, s], [-s, c]])
    u = np.linspace(-40.0, 40.0, 8001)
    values = []
    for v in u:
        y = means[0].copy()
        y[79, 0] = v
        values.append(np.exp(f.log_likelihood(y @ rot + f.origin)))
    integral = np.trapezoid(values, u)
    at_mean = np.exp(f.log_likelihood(means[0] @ rot + f.origin))
    np.testing.assert_allclose(integral, at_mean * 2 * 1.9, rtol=1e-4)


def test_prior_log_likelihood_prefers_its_own_modes(prior):
    s = two_car_scene()
    traj, _ = prior.predict(s, 0)
    far = traj[0].copy()
    far[:, 1] += 30.0
    assert prior.log_likelihood(s, 0, traj[0]) > prior.log_likelihood(s, 0, far)
    with pytest.raises(ValueError, match="trajectory must be"):
        prior.log_likelihood(s, 0, traj[0, :10])


def test_save_and_load_round_trip(prior, tmp_path):
    s = two_car_scene()
    path = prior.save(tmp_path / "p.pt", {"note": "test"})
    loaded = TrafficPrior.load(path)
    assert loaded.meta == {"note": "test"} and loaded.config == prior.config
    np.testing.assert_array_equal(loaded.predict(s, 0)[0], prior.predict(s, 0)[0])
    with pytest.raises(FileNotFoundError):
        TrafficPrior.load(tmp_path / "missing.pt")


def test_offroad_kinematic_goals_are_dropped_for_a_car_on_the_road():
    from catbench.prior.metrics import RoadSide

    side = RoadSide(two_car_scene().road_map.edge_segments())  # edges at y = +-4
    # Two lane goals (one off the road: lane goals are never dropped), then four kinematic goals in the target frame
    # of a car at (60, 2) heading west (local x points to -x of the scene).
    goals = np.array([[10.0, 0.0], [0.0, 9.0], [20.0, 0.0], [20.0, 4.0], [20.0, -5.0], [30.0, -1.0]])
    scores = np.array([0.0, 1.0, 2.0, 3.0, -np.inf, 4.0])
    on_road = (np.array([60.0, 2.0]), np.pi)
    masked = scores.copy()
    TrafficPrior.mask_offroad_goals(masked, goals, 2, *on_road, side, num=3)
    # Local (x, y) is scene (60 - x, 2 - y): the kinematic goals sit at (40, 2), (40, -2), (40, 7) (masked already)
    # and (30, 3); all valid ones are on the road, so nothing changes.
    np.testing.assert_array_equal(masked, scores)
    far = goals.copy()
    far[3] = [20.0, 7.0]  # scene (40, -5): beyond the southern edge
    masked = scores.copy()
    TrafficPrior.mask_offroad_goals(masked, far, 2, *on_road, side, num=3)
    np.testing.assert_array_equal(masked, [0.0, 1.0, 2.0, -np.inf, -np.inf, 4.0])
    # Nothing is dropped when too few candidates would remain, or for a car that starts off the road.
    kept = scores.copy()
    TrafficPrior.mask_offroad_goals(kept, far, 2, *on_road, side, num=5)
    np.testing.assert_array_equal(kept, scores)
    parked = (np.array([60.0, 9.0]), np.pi)
    kept = scores.copy()
    TrafficPrior.mask_offroad_goals(kept, far, 2, *parked, side, num=3)
    np.testing.assert_array_equal(kept, scores)
