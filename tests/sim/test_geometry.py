"""The separating-axis check and the geometry helpers against hand-computed cases."""

import math

import numpy as np
import pytest

from catbench.geometry import (
    box_corners,
    boxes_overlap,
    douglas_peucker,
    make_boxes,
    min_distance_to_points,
    point_segment_distance,
    resample_segments,
    segments_to_boxes,
)


def box(x, y, yaw, length=4.0, width=2.0):
    return make_boxes(x, y, yaw, length, width)


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (box(0, 0, 0), box(10, 0, 0), False),  # far apart
        (box(0, 0, 0), box(4, 0, 0), False),  # end faces touch: not a penetration
        (box(0, 0, 0), box(3.99, 0, 0), True),  # 1 cm overlap
        (box(0, 0, 0), box(0, 2, 0), False),  # long sides touch
        (box(0, 0, 0), box(4, 2, 0), False),  # corners touch
        (box(0, 0, 0), box(0, 1.98, 0), True),
        (box(0, 0, 0, 10, 6), box(1, 1, 0.7, 2, 1), True),  # small box inside a big one
        (box(1, 1, 0.7, 2, 1), box(0, 0, 0, 10, 6), True),  # and the other way round
        (box(0, 0, 0), box(0, 0, math.pi), True),  # identical footprint
    ],
)
def test_hand_cases(a, b, expected):
    assert bool(boxes_overlap(a, b)) is expected


def test_rotated_45_degrees():
    # A square of side 2 rotated by 45 degrees reaches sqrt(2) from its centre along x; another axis-aligned
    # square of side 2 reaches 1: the centres may come to 1 + sqrt(2) before they overlap.
    reach = 1.0 + math.sqrt(2.0)
    a = box(0, 0, 0, 2, 2)
    assert not boxes_overlap(a, box(reach + 1e-3, 0, math.pi / 4, 2, 2))
    assert boxes_overlap(a, box(reach - 1e-3, 0, math.pi / 4, 2, 2))
    # Along the diagonal both squares reach sqrt(2) (the rotated one with a flat side): the diamond's face,
    # at distance 1 from its centre along the diagonal, meets the corner of the square at sqrt(2).
    d = 1.0 + math.sqrt(2.0)
    u = np.array([1.0, 1.0]) / math.sqrt(2.0)
    assert not boxes_overlap(a, box(*(u * (d + 1e-3)), math.pi / 4, 2, 2))
    assert boxes_overlap(a, box(*(u * (d - 1e-3)), math.pi / 4, 2, 2))


def test_t_bone():
    # Car A heading east; car B heading north, its front 0.3 m into A's right side.
    a = box(0, 0, 0, 4.5, 2.0)
    b_centre_y = -1.0 - 2.25 + 0.3
    assert boxes_overlap(a, box(0.5, b_centre_y, math.pi / 2, 4.5, 2.0))
    assert not boxes_overlap(a, box(0.5, b_centre_y - 0.31, math.pi / 2, 4.5, 2.0))
    # Beyond A's rear end the nose misses even though it is level with A's side.
    assert not boxes_overlap(a, box(-2.25 - 1.01, b_centre_y, math.pi / 2, 4.5, 2.0))


def test_sat_is_not_an_edge_test():
    # No edge of either box crosses an edge of the other, but one contains the other: an edge-intersection test
    # (the CAT release's) misses it; the separating-axis test does not.
    assert boxes_overlap(box(0, 0, 0.3, 1.0, 0.5), box(0, 0, 0, 20.0, 5.0))


def test_broadcasting_shapes_and_symmetry():
    rng = np.random.default_rng(0)
    a = make_boxes(
        rng.normal(0, 3, (32, 1, 80)), rng.normal(0, 3, (32, 1, 80)), rng.uniform(-3, 3, (32, 1, 80)), 4.5, 2.0
    )
    b = make_boxes(rng.normal(0, 3, (1, 5, 80)), rng.normal(0, 3, (1, 5, 80)), rng.uniform(-3, 3, (1, 5, 80)), 5.0, 2.2)
    ab = boxes_overlap(a, b)
    assert ab.shape == (32, 5, 80) and ab.dtype == bool
    np.testing.assert_array_equal(ab, boxes_overlap(b, a))
    assert 0 < ab.mean() < 1


def test_box_corners():
    corners = box_corners(box(1, 2, math.pi / 2, 4, 2))
    np.testing.assert_allclose(corners, [[0, 4], [0, 0], [2, 0], [2, 4]], atol=1e-6)


def test_point_segment_distance():
    d, t = point_segment_distance(
        np.array([[0.0, 1.0], [-2.0, 0.0], [5.0, 4.0]]), np.array([0.0, 0.0]), np.array([2.0, 0.0])
    )
    np.testing.assert_allclose(d, [1.0, 2.0, 5.0])
    np.testing.assert_allclose(t, [0.0, 0.0, 1.0])
    d, t = point_segment_distance(np.array([1.0, 1.0]), np.array([3.0, 3.0]), np.array([3.0, 3.0]))
    assert d == pytest.approx(math.sqrt(8.0)) and t == 0.0


def test_douglas_peucker_bound_and_ends():
    x = np.linspace(0, 50, 201)
    line = np.stack([x, 0.05 * np.sin(x)], axis=1)  # wiggles of 5 cm: all within a 0.1 m tolerance
    simple = douglas_peucker(line, 0.1)
    np.testing.assert_array_equal(simple, line[[0, -1]])
    corner = np.concatenate(
        [
            np.stack([np.linspace(0, 10, 21), np.zeros(21)], 1),
            np.stack([np.full(20, 10.0), np.linspace(0.5, 10, 20)], 1),
        ]
    )
    simple = douglas_peucker(corner, 0.1)
    np.testing.assert_array_equal(simple, [[0, 0], [10, 0], [10, 10]])
    # Every dropped point lies within the tolerance of the simplified line.
    rng = np.random.default_rng(1)
    walk = np.cumsum(rng.normal(size=(300, 2)), axis=0)
    simple = douglas_peucker(walk, 0.5)
    segs = np.stack([simple[:-1], simple[1:]], axis=1)
    d, _ = point_segment_distance(walk[:, None], segs[None, :, 0], segs[None, :, 1])
    assert d.min(axis=1).max() <= 0.5 + 1e-9


def test_segments_to_boxes_and_resampling():
    boxes = segments_to_boxes(np.array([[[0.0, 0.0], [0.0, 10.0]]]), 0.2)
    np.testing.assert_allclose(boxes[0], [0.0, 5.0, math.pi / 2, 10.0, 0.2], atol=1e-6)
    pts, owner = resample_segments(np.array([[[0.0, 0.0], [5.0, 0.0]], [[0.0, 0.0], [0.0, 0.5]]]), 2.0)
    assert owner.tolist() == [0, 0, 0, 0, 1, 1]
    assert np.max(np.diff(pts[:4, 0])) <= 2.0
    np.testing.assert_allclose(
        min_distance_to_points(np.array([[3.0, 4.0]]), np.array([[0.0, 0.0], [10.0, 0.0]])), [5.0]
    )
