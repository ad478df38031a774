"""Planar geometry shared by every stage: oriented boxes, their overlap test, segments, polylines.

It sits below the scenario stage (it imports nothing from catbench), so that the synthetic bank, the simulator, the
prior and the adversaries all use one overlap test and one set of segment helpers.

Boxes are `[..., 5]` arrays `(x, y, yaw, length, width)`: centre, heading, full length along the heading and full
width across it. Every function broadcasts over leading dimensions, so that e.g. 32 candidates x 5 rollouts x 80
frames of box pairs are one call. The separating-axis check here is the project's one overlap test: the MuJoCo
contacts of the simulator are tested against it (`tests/sim/test_sat_vs_mujoco.py`), the adversary stage scores
candidates with it and the synthetic bank keeps its agents apart with it.
"""

from __future__ import annotations

import numpy as np

BOX_FIELDS = ("x", "y", "yaw", "length", "width")
"""Order of the last axis of a box array."""


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi); use it on every heading and every heading difference."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def make_boxes(x, y, yaw, length, width) -> np.ndarray:
    """Stack broadcastable components into a float32 `[..., 5]` box array."""
    parts = np.broadcast_arrays(*(np.asarray(v, np.float32) for v in (x, y, yaw, length, width)))
    return np.stack(parts, axis=-1)


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """[..., 4, 2] corners of `[..., 5]` boxes, counter-clockwise from front-left."""
    boxes = np.asarray(boxes, np.float32)
    x, y, yaw, length, width = np.moveaxis(boxes, -1, 0)
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = 0.5 * length, 0.5 * width
    signs_l = np.array([1.0, -1.0, -1.0, 1.0], np.float32)
    signs_w = np.array([1.0, 1.0, -1.0, -1.0], np.float32)
    lx = hl[..., None] * signs_l
    wy = hw[..., None] * signs_w
    cx = x[..., None] + c[..., None] * lx - s[..., None] * wy
    cy = y[..., None] + s[..., None] * lx + c[..., None] * wy
    return np.stack([cx, cy], axis=-1)


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Strict separating-axis overlap of oriented boxes: bool `[...]`, broadcasting `a [..., 5]` with `b [..., 5]`.

    Two rectangles are disjoint iff their projections are disjoint on one of the four edge normals. Projections
    that only touch (equal extents) count as separated, so boxes that share an edge or a corner do not overlap;
    one box inside another does. Trigonometry is evaluated on the un-broadcast inputs and the broadcast part runs
    in place, so [32, 5, 80] pairs take ~0.2 ms.
    """
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    ax, ay, ayaw, al, aw = (np.ascontiguousarray(a[..., i]) for i in range(5))
    bx, by, byaw, bl, bw = (np.ascontiguousarray(b[..., i]) for i in range(5))
    ca, sa = np.cos(ayaw), np.sin(ayaw)
    cb, sb = np.cos(byaw), np.sin(byaw)
    hal, haw, hbl, hbw = 0.5 * al, 0.5 * aw, 0.5 * bl, 0.5 * bw
    dx = bx - ax
    dy = by - ay
    cos_rel = ca * cb
    cos_rel += sa * sb
    np.abs(cos_rel, out=cos_rel)
    sin_rel = sa * cb
    sin_rel -= ca * sb
    np.abs(sin_rel, out=sin_rel)
    overlap = _axis_overlap(dx, dy, ca, sa, hal, hbl, cos_rel, hbw, sin_rel)
    overlap &= _axis_overlap(dy, dx, ca, -sa, haw, hbl, sin_rel, hbw, cos_rel)
    overlap &= _axis_overlap(dx, dy, cb, sb, hbl, hal, cos_rel, haw, sin_rel)
    overlap &= _axis_overlap(dy, dx, cb, -sb, hbw, hal, sin_rel, haw, cos_rel)
    return overlap


def _axis_overlap(p, q, cp, sp, h, h1, c1, h2, c2) -> np.ndarray:
    """|p cp + q sp| < h + h1 c1 + h2 c2: the centre distance along one axis against the summed half extents."""
    lhs = p * cp
    lhs += q * sp
    np.abs(lhs, out=lhs)
    rhs = h1 * c1
    rhs += h2 * c2
    rhs += h
    return lhs < rhs


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from points `p [..., 2]` to segments `a -> b [..., 2]` and the clamped parameter t in [0, 1]."""
    ab = b - a
    ap = p - a
    denom = np.sum(ab * ab, axis=-1)
    t = np.where(denom > 0, np.sum(ap * ab, axis=-1) / np.where(denom > 0, denom, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1), t


def polyline_length(points: np.ndarray) -> float:
    """Total length of a `[K, 2]` polyline (0 for fewer than two points)."""
    if len(points) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(points, np.float64), axis=0), axis=1)))


def douglas_peucker(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker simplification of a `[K, 2]` polyline: no dropped point lies farther than `tolerance` (m)
    from the simplified line. The end points are always kept; returns the kept points in order."""
    points = np.asarray(points)
    n = len(points)
    if n <= 2:
        return points.copy()
    px = points[:, 0].astype(np.float64)
    py = points[:, 1].astype(np.float64)
    keep = np.zeros(n, bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        lo, hi = stack.pop()
        if hi - lo < 2:
            continue
        # Distance of the inner points to the chord lo -> hi (as a segment, so closed loops work too).
        ax, ay = px[lo], py[lo]
        dx, dy = px[hi] - ax, py[hi] - ay
        wx, wy = px[lo + 1 : hi] - ax, py[lo + 1 : hi] - ay
        len2 = dx * dx + dy * dy
        t = np.clip((wx * dx + wy * dy) / len2, 0.0, 1.0) if len2 > 0 else 0.0
        dist2 = (wx - t * dx) ** 2 + (wy - t * dy) ** 2
        k = int(dist2.argmax())
        if dist2[k] > tolerance * tolerance:
            mid = lo + 1 + k
            keep[mid] = True
            stack.append((lo, mid))
            stack.append((mid, hi))
    return points[keep]


def polyline_segments(line: np.ndarray) -> np.ndarray:
    """[K - 1, 2, 2] consecutive point pairs of a `[K, 2]` polyline, in its drawn direction."""
    line = np.asarray(line)
    return np.stack([line[:-1], line[1:]], axis=1)


def polylines_to_segments(lines: list[np.ndarray], tolerance: float | None = None) -> np.ndarray:
    """[S, 2, 2] float32 segments of `[K, 2]` polylines (K >= 2), in order; each polyline Douglas-Peucker
    simplified to `tolerance` (m) first when given (the simulator's curbs and STRIVE's penalties use fewer
    segments; an unsimplified map is what the metrics measure)."""
    parts = [polyline_segments(line if tolerance is None else douglas_peucker(line, tolerance)) for line in lines]
    return np.concatenate(parts).astype(np.float32) if parts else np.zeros((0, 2, 2), np.float32)


def segments_to_boxes(segments: np.ndarray, thickness: float) -> np.ndarray:
    """[S, 5] boxes centred on `[S, 2, 2]` segments, as long as each segment and `thickness` (m) wide."""
    segments = np.asarray(segments, np.float64)
    a, b = segments[:, 0], segments[:, 1]
    d = b - a
    mid = 0.5 * (a + b)
    length = np.linalg.norm(d, axis=1)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return make_boxes(mid[:, 0], mid[:, 1], yaw, length, np.full(len(segments), thickness))


def split_segments(segments: np.ndarray, max_length: float) -> np.ndarray:
    """[S', 2, 2] float64: every segment cut into equal pieces no longer than `max_length`, in the given order (the
    pieces of one segment consecutive, so a polyline's pieces still chain end to start)."""
    seg = np.asarray(segments, np.float64).reshape(-1, 2, 2)
    length = np.hypot(*(seg[:, 1] - seg[:, 0]).T)
    pieces = np.maximum(np.ceil(length / max_length).astype(np.int64), 1)
    owner = np.repeat(np.arange(seg.shape[0]), pieces)
    k = np.arange(owner.shape[0]) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    t0, t1 = (k / pieces[owner])[:, None], ((k + 1) / pieces[owner])[:, None]
    a, d = seg[owner, 0], seg[owner, 1] - seg[owner, 0]
    return np.stack([a + t0 * d, a + t1 * d], axis=1)


def resample_segments(segments: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points along `[S, 2, 2]` segments no farther than `spacing` apart (end points included), and the index of
    the segment each point belongs to. Used to bound segment-to-polyline distances by point distances."""
    segments = np.asarray(segments, np.float64)
    if len(segments) == 0:
        return np.zeros((0, 2)), np.zeros(0, np.int64)
    length = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)
    counts = np.maximum(np.ceil(length / spacing).astype(np.int64), 1) + 1
    owner = np.repeat(np.arange(len(segments)), counts)
    starts = np.cumsum(counts) - counts
    t = (np.arange(owner.shape[0]) - starts[owner]) / (counts[owner] - 1)
    pts = segments[owner, 0] + t[:, None] * (segments[owner, 1] - segments[owner, 0])
    return pts, owner


def min_distance_to_points(
    query: np.ndarray, points: np.ndarray, cutoff: float = np.inf, chunk: int = 1 << 21
) -> np.ndarray:
    """[M] distance from each query point `[M, 2]` to the nearest of `points [K, 2]`; inf when K = 0 and for queries
    outside the points' bounding box grown by `cutoff` (those are farther than `cutoff` anyway). Chunks of about
    `chunk` pairs bound the memory."""
    query = np.asarray(query, np.float64)
    points = np.asarray(points, np.float64)
    out = np.full(len(query), np.inf)
    if len(points) == 0 or len(query) == 0:
        return out
    lo, hi = points.min(axis=0) - cutoff, points.max(axis=0) + cutoff
    inside = np.flatnonzero(np.all((query >= lo) & (query <= hi), axis=1))
    # Centre both sets so that |q|^2 + |p|^2 - 2 q.p (one matrix product) keeps its precision.
    centre = points.mean(axis=0)
    p = points - centre
    p2 = np.einsum("ij,ij->i", p, p)
    step = max(1, chunk // len(points))
    for start in range(0, len(inside), step):
        rows = inside[start : start + step]
        q = query[rows] - centre
        d2 = np.einsum("ij,ij->i", q, q)[:, None] + p2[None, :] - 2.0 * (q @ p.T)
        out[rows] = np.sqrt(np.maximum(d2.min(axis=1), 0.0))
    return out


NEAR_SPACING = 2.0
"""Sample spacing (m) along segments in `near_pairs`."""


def near_pairs(points: np.ndarray, segments: np.ndarray, slack: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """(point index [K], segment index [K]), sorted by point then segment: for each of `points [P, 2]`, every one
    of `segments [S, 2, 2]` (S >= 1) that may lie within `slack` m of its nearest one, found through a k-d tree.

    The segments are sampled every `NEAR_SPACING` m or closer (end points included): the nearest point of a segment
    lies within half a spacing of one of its samples, and no sample is nearer than the nearest segment, so the
    segments with a sample within (distance to the nearest sample) + spacing / 2 + slack hold every segment within
    `slack` of the nearest. Exhaustive tests on the pairs then give exactly the answers of a test on all segments.
    """
    from scipy.spatial import cKDTree

    samples, owner = resample_segments(segments, NEAR_SPACING)
    tree = cKDTree(samples, balanced_tree=False, compact_nodes=False)  # built per call: build speed over query speed
    r0, _ = tree.query(points, k=1)
    groups = tree.query_ball_point(points, r0 + 0.5 * NEAR_SPACING + slack)
    counts = np.array([len(g) for g in groups], np.int64)
    p_idx = np.repeat(np.arange(len(points), dtype=np.int64), counts)
    s_idx = owner[np.concatenate([np.asarray(g, np.int64) for g in groups])] if counts.sum() else p_idx
    key = np.unique(p_idx * len(segments) + s_idx)
    return key // len(segments), key % len(segments)


def first_of_groups(group: np.ndarray, value: np.ndarray, index: np.ndarray, n: int) -> np.ndarray:
    """[n] position (into the pair arrays) of the smallest `value` of each group 0..n-1, ties to the smallest
    `index`: the argmin that an exhaustive [n, S] search returns. Every group must have a pair."""
    order = np.lexsort((index, value, group))
    counts = np.bincount(group, minlength=n)
    return order[np.cumsum(counts) - counts]
