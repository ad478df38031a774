"""`near_pairs` / `first_of_groups`: the k-d tree pre-selection gives exactly the exhaustive nearest segment."""

from __future__ import annotations

import numpy as np

from catbench.geometry import first_of_groups, near_pairs, point_segment_distance
from catbench.prior.metrics import beyond_edge


def _exhaustive(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d, _ = point_segment_distance(points[:, None], segments[None, :, 0], segments[None, :, 1])
    i = np.argmin(d, axis=1)
    return d[np.arange(len(points)), i], i


def _nearest(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p_i, s_i = near_pairs(points, segments)
    d, _ = point_segment_distance(points[p_i], segments[s_i, 0], segments[s_i, 1])
    best = first_of_groups(p_i, d, s_i, len(points))
    return d[best], s_i[best]


def test_hand_worked_square_and_a_tie():
    # A 10 m square drawn counter-clockwise (the road inside, on the left of each edge).
    corners = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    square = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    points = np.array([[5.0, 1.0], [5.0, -3.0], [13.0, 14.0], [5.0, 5.0]])
    d, i = _nearest(points, square)
    # (5, 1): 1 m above the bottom edge; (5, -3): 3 m below it; (13, 14): 5 m from the corner (10, 10) shared by
    # edges 1 and 2 (3-4-5 triangle), the tie going to the lower index; (5, 5): 5 m from all four, edge 0.
    np.testing.assert_allclose(d, [1.0, 3.0, 5.0, 5.0])
    assert i.tolist() == [0, 0, 1, 0]
    assert beyond_edge(points, square).tolist() == [False, True, True, False]


def test_random_maps_match_the_exhaustive_search():
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(1, 60))
        a = rng.uniform(-80, 80, size=(n, 2))
        segments = np.stack([a, a + rng.normal(0, 15, size=(n, 2))], axis=1)
        points = np.concatenate([rng.uniform(-120, 120, size=(200, 2)), segments[:, 0], segments.mean(axis=1)])
        got, want = _nearest(points, segments), _exhaustive(points, segments)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
