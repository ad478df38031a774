"""Forecast metrics as small pure functions: minADE/minFDE over the top-K modes, miss rate, off-road endpoints.

Modes are assumed sorted by probability (most probable first), as every predictor here returns them, so "K modes"
means the first K. A predictor with fewer than K modes is scored on all of its modes.
"""

from __future__ import annotations

import numpy as np

from catbench.geometry import first_of_groups, near_pairs, split_segments

MISS_THRESHOLD = 2.0
"""Final displacement (m) above which a forecast misses (> 2 m at K = 6: docs/paper_vs_release.md)."""


def displacement(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """[K, T] Euclidean error of predictions [K, T, >=2] against the truth [T, >=2]."""
    return np.linalg.norm(np.asarray(pred)[..., :2] - np.asarray(gt)[None, :, :2], axis=-1)


def min_ade(pred: np.ndarray, gt: np.ndarray, k: int, mask: np.ndarray | None = None) -> float:
    """Smallest mean error over the valid frames among the first k modes."""
    err = displacement(pred[:k], gt)
    m = np.ones(err.shape[1], bool) if mask is None else np.asarray(mask, bool)
    return float((err[:, m]).mean(axis=1).min())


def min_fde(pred: np.ndarray, gt: np.ndarray, k: int) -> float:
    """Smallest final-frame error among the first k modes."""
    return float(displacement(pred[:k, -1:], gt[-1:]).min())


def is_miss(pred: np.ndarray, gt: np.ndarray, k: int = 6, threshold: float = MISS_THRESHOLD) -> bool:
    return min_fde(pred, gt, k) > threshold


def beyond_edge(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """[N] bool: points [N, 2] on the outer side of their nearest road-edge segment (`RoadMap.edge_segments`).

    The prior's meaning of off-road, for points (forecast endpoints, goals); a box that crosses an edge is the
    adversary's (`catbench.adversary.plausibility.crosses_edges`).

    WOMD draws road edges with the road on their left (checked on the logs: with this rule
    the logged vehicle positions are almost all on the road), so a point lies off the road when it is to the
    right of the nearest edge. Where the nearest point is a vertex shared by two segments, the side is taken
    against the sum of both segment directions (the usual pseudo-normal rule). No road edge: nothing is off-road.
    `RoadSide` answers the same for many points of one map faster (its k-d tree is built once).
    """
    points = np.asarray(points, np.float64)
    segments = np.asarray(segments, np.float64).reshape(-1, 2, 2)
    if len(segments) == 0 or len(points) == 0:
        return np.zeros(len(points), bool)
    # The exhaustive rule on the pairs that can hold each point's nearest segment (`near_pairs`: same answers).
    p_i, s_i = near_pairs(points, segments)
    a, ab = segments[s_i, 0], segments[s_i, 1] - segments[s_i, 0]
    seg2 = np.maximum((ab**2).sum(-1), 1e-12)
    t = np.clip(((points[p_i] - a) * ab).sum(-1) / seg2, 0.0, 1.0)
    closest = a + t[..., None] * ab
    d2 = ((points[p_i] - closest) ** 2).sum(-1)
    d2 = d2 + 1e-9 * t  # on an exact tie between a segment's end and the next one's start, prefer the start
    best = first_of_groups(p_i, d2, s_i, len(points))
    return _outer_side(points, segments, s_i[best], t[best], closest[best])


def _outer_side(points: np.ndarray, segments: np.ndarray, i: np.ndarray, t: np.ndarray, closest: np.ndarray):
    """[N] bool: each point right of its nearest segment i (nearest point `closest`, at fraction t along it), with
    the pseudo-normal of the two segments at a shared vertex (neighbours in array order: one polyline's chain)."""
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    seg2 = np.maximum((ab**2).sum(-1), 1e-12)
    direction = ab[i] / np.sqrt(seg2[i])[:, None]
    at_end = t >= 1.0 - 1e-9
    at_start = t <= 1e-9
    # Neighbouring segment sharing the vertex (same polyline chain): the previous one ends where this one starts.
    nxt = np.minimum(i + 1, len(segments) - 1)
    prv = np.maximum(i - 1, 0)
    joins_next = at_end & np.all(np.isclose(b[i], a[nxt]), axis=1) & (nxt != i)
    joins_prev = at_start & np.all(np.isclose(a[i], b[prv]), axis=1) & (prv != i)
    other = np.where(joins_next, nxt, np.where(joins_prev, prv, i))
    other_dir = ab[other] / np.sqrt(seg2[other])[:, None]
    direction = np.where((joins_next | joins_prev)[:, None], direction + other_dir, direction)
    rel = points - closest
    cross = direction[:, 0] * rel[:, 1] - direction[:, 1] * rel[:, 0]
    return cross < 0.0


class RoadSide:
    """A map's road edges prepared for many `beyond_edge` queries: the same rule, found through a k-d tree.

    The edges are cut into pieces of at most `PIECE` metres (in order, so chains stay chains and the side rule is
    unchanged); the nearest piece's midpoint lies within (its distance + PIECE / 2) of a point, itself at most the
    distance r0 to the nearest midpoint, so the pieces with midpoints within r0 + PIECE / 2 hold the nearest one.
    """

    PIECE = 2.0

    def __init__(self, segments: np.ndarray):
        from scipy.spatial import cKDTree

        seg = np.asarray(segments, np.float64).reshape(-1, 2, 2)
        self.pieces = split_segments(seg, self.PIECE) if len(seg) else seg
        self._tree = cKDTree(self.pieces.mean(axis=1), balanced_tree=False, compact_nodes=False) if len(seg) else None

    def beyond_edge(self, points: np.ndarray) -> np.ndarray:
        """[N] bool, as `beyond_edge(points, segments)`."""
        points = np.asarray(points, np.float64).reshape(-1, 2)
        if self._tree is None or len(points) == 0:
            return np.zeros(len(points), bool)
        r0, _ = self._tree.query(points, k=1)
        groups = self._tree.query_ball_point(points, r0 + 0.5 * self.PIECE + 1e-9)
        counts = np.array([len(g) for g in groups], np.int64)
        owner = np.repeat(np.arange(len(points)), counts)
        cand = np.concatenate([np.asarray(g, np.int64) for g in groups])
        a = self.pieces[cand, 0]
        ab = self.pieces[cand, 1] - a
        seg2 = np.maximum((ab**2).sum(-1), 1e-12)
        t = np.clip(((points[owner] - a) * ab).sum(-1) / seg2, 0.0, 1.0)
        closest = a + t[:, None] * ab
        d2 = ((points[owner] - closest) ** 2).sum(-1) + 1e-9 * t
        order = np.lexsort((cand, d2, owner))  # per point: nearest first, ties to the lower index
        best = order[np.cumsum(counts) - counts]
        return _outer_side(points, self.pieces, cand[best], t[best], closest[best])
