"""Metric functions on hand-made arrays and the straight road."""

from __future__ import annotations

import numpy as np
from prior_scenes import two_car_scene

from catbench.prior.metrics import beyond_edge, displacement, is_miss, min_ade, min_fde


def test_min_ade_fde_and_miss():
    gt = np.stack([np.arange(80) * 1.0, np.zeros(80)], -1)
    pred = np.stack([gt + [0.0, 1.0], gt + [0.0, 3.0], gt * 0.5], 0)
    np.testing.assert_allclose(displacement(pred, gt)[0], 1.0)
    assert min_ade(pred, gt, 3) == 1.0 and min_fde(pred, gt, 3) == 1.0
    assert min_ade(pred[1:], gt, 2) == 3.0
    assert min_fde(pred[2:], gt, 1) == 79.0 * 0.5
    np.testing.assert_allclose(min_ade(pred[2:], gt, 1), np.mean(np.arange(80) * 0.5))
    assert not is_miss(pred, gt, k=6) and is_miss(pred[1:], gt, k=6)
    assert min_fde(pred, gt, 1) == 1.0  # only the first (most probable) mode counts at K = 1
    mask = np.zeros(80, bool)
    mask[:10] = True
    np.testing.assert_allclose(min_ade(pred[2:], gt, 1, mask), np.mean(np.arange(10) * 0.5))


def test_beyond_edge_against_the_straight_road():
    segments = two_car_scene().road_map.edge_segments()
    pts = np.array([[0.0, 0.0], [10.0, 3.9], [10.0, -3.9], [10.0, 4.2], [5.0, -6.0], [100.0, 50.0]])
    np.testing.assert_array_equal(beyond_edge(pts, segments), [False, False, False, True, True, True])
    assert not beyond_edge(pts, np.zeros((0, 2, 2))).any()


def test_beyond_edge_at_a_shared_vertex():
    # An L-shaped edge (road inside the corner, on the left of the drawing direction): (0,0) -> (10,0) -> (10,10).
    seg = np.array([[[0.0, 0.0], [10.0, 0.0]], [[10.0, 0.0], [10.0, 10.0]]])
    inside = np.array([[9.0, 1.0], [5.0, 5.0]])
    outside = np.array([[11.0, -1.0], [12.0, -0.5], [10.5, -2.0]])  # nearest point is the corner vertex
    assert not beyond_edge(inside, seg).any()
    assert beyond_edge(outside, seg).all()


def test_road_side_answers_as_the_exhaustive_rule():
    from catbench.prior.metrics import RoadSide

    segments = two_car_scene().road_map.edge_segments()
    pts = np.array([[0.0, 0.0], [10.0, 3.9], [10.0, -3.9], [10.0, 4.2], [5.0, -6.0], [100.0, 50.0]])
    np.testing.assert_array_equal(RoadSide(segments).beyond_edge(pts), beyond_edge(pts, segments))
    corner = np.array([[[0.0, 0.0], [10.0, 0.0]], [[10.0, 0.0], [10.0, 10.0]]])
    near_corner = np.array([[9.0, 1.0], [5.0, 5.0], [11.0, -1.0], [12.0, -0.5], [10.5, -2.0]])
    np.testing.assert_array_equal(RoadSide(corner).beyond_edge(near_corner), [False, False, True, True, True])
    # Random wiggly chains of long and short segments, and points all around them.
    rng = np.random.default_rng(0)
    chains = []
    for _ in range(6):
        vertices = np.cumsum(rng.normal(0.0, 6.0, (12, 2)), axis=0) + rng.uniform(-40, 40, 2)
        chains.append(np.stack([vertices[:-1], vertices[1:]], axis=1))
    segments = np.concatenate(chains)
    pts = rng.uniform(-80, 80, (3000, 2))
    np.testing.assert_array_equal(RoadSide(segments).beyond_edge(pts), beyond_edge(pts, segments))
    assert not RoadSide(np.zeros((0, 2, 2))).beyond_edge(pts).any()
