"""Deterministic goal selection: greedy non-maximum suppression over scored goal candidates.

Candidates are visited in descending score (ties by index); one is kept when it lies at least `radius` from every
goal kept so far. When fewer than `num` survive, the pass repeats over the rest with the radius halved, down to
a final pass with radius 0 that takes the best remaining candidates. No random goals: the same scores and points
always give the same selection.
"""

from __future__ import annotations

import numpy as np

RADIUS_HALVINGS = 3
"""Passes with a halved radius before the final radius-0 pass."""


def select_goals(
    scores: np.ndarray,
    points: np.ndarray,
    num: int,
    radius: float,
    lead: int = 0,
    lead_radius: float | None = None,
) -> np.ndarray:
    """Indices [num] into the candidates (scores [G], -inf for masked; points [G, 2]), in selection order.

    With `lead` > 0 the first `lead` goals are selected with `lead_radius` (a wider spacing makes the few most
    probable modes diverse), the rest with `radius`. Raises ValueError when fewer than `num` candidates are unmasked.
    """
    scores = np.asarray(scores, np.float64)
    points = np.asarray(points, np.float64)
    valid = np.isfinite(scores)
    if int(valid.sum()) < num:
        raise ValueError(f"goal selection needs {num} candidates, only {int(valid.sum())} are valid")
    order = np.argsort(-np.where(valid, scores, -np.inf), kind="stable")[: int(valid.sum())]
    pts = points[order]
    chosen: list[int] = []  # positions in `order`
    taken = np.zeros(len(order), bool)
    if lead > 0 and lead_radius is not None:
        _greedy(pts, chosen, taken, min(lead, num), lead_radius)
    _greedy(pts, chosen, taken, num, radius)
    return order[np.array(chosen, np.int64)]


def _greedy(pts: np.ndarray, chosen: list[int], taken: np.ndarray, num: int, radius: float) -> None:
    """Extend `chosen` (positions in score order) to `num` goals, halving the radius whenever candidates run out."""
    for r in [radius / 2**k for k in range(RADIUS_HALVINGS + 1)] + [0.0]:
        if len(chosen) >= num:
            return
        alive = ~taken
        for c in chosen:
            alive &= ((pts - pts[c]) ** 2).sum(-1) >= r * r
        while len(chosen) < num and alive.any():
            c = int(np.argmax(alive))
            chosen.append(c)
            taken[c] = True
            alive[c] = False
            if r > 0:
                alive &= ((pts - pts[c]) ** 2).sum(-1) >= r * r
