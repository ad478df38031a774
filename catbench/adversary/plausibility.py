"""Plausibility of an opponent future, measured the same way for every plan and for the logs.

Kinematic measures come from the one estimator of `catbench.adversary.kinematics` (smoothed Savitzky-Golay
derivatives, with up to 5 logged frames before frame 10 as context) and are peaks over frames 10..90, so the join
with the logged history at frame 10 is included:
- peak |acceleration| (m/s^2): along the heading (braking and speeding up);
- peak |yaw rate| (rad/s): the derivative of the heading (from smoothed positions, held below 0.5 m/s);
- peak curvature (1/m): |yaw rate| / speed where the speed exceeds `CURVATURE_MIN_SPEED` (2 m/s); 0 if never.
A future is *feasible* when all three stay at or below `THRESHOLDS`, which are calibrated so that >= 99 % of the
logged opponent futures of the train split are feasible (`calibrate_thresholds`; the stored values came from
`python -m catbench calibrate --bank /tmp/womd_bank --split train`, the WOMD bank of the CAT paper's 500
scenes). Off-road: the future's box (logged length x width) crosses a road-edge segment at a frame 11..90 (exact
segment-box separating-axis test on the map's road edges, `catbench.geometry`). Feasibility is reported, never
used to filter plans.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from catbench.adversary.kinematics import future_kinematics, logged_context
from catbench.adversary.plan import AdversarialPlan
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.geometry import boxes_overlap, make_boxes, split_segments
from catbench.scenario.types import Scenario

CURVATURE_MIN_SPEED = 2.0
"""Curvature (yaw rate / speed) is measured only above this speed (m/s): below it the ratio is noise."""

MIN_LOGGED_FRAMES = 10
"""Logged futures with fewer valid frames after frame 10 than this are not measured (as for ego rollouts)."""

CALIBRATION_TARGET = 0.99
"""Fraction of the train split's logged opponent futures that the thresholds must pass."""


@dataclass(frozen=True)
class Thresholds:
    """Largest plausible peaks; a future at or below all three is feasible."""

    accel: float
    yaw_rate: float
    curvature: float


THRESHOLDS = Thresholds(accel=8.240, yaw_rate=0.908, curvature=0.322)
"""Calibrated on the WOMD train split (396 measurable opponents of bank sha256 fb76951bc6ad...), rounded up:
`python -m catbench calibrate --bank /tmp/womd_bank --split train` printed accel 8.2397 m/s^2,
yaw rate 0.9078 rad/s, curvature 0.3216 1/m (quantile 0.995; joint pass 99.2 % on train, 100 % on test, whose
logs are off-road in 6.3 % / 4.1 % of the opponents)."""


@dataclass(frozen=True)
class Plausibility:
    """Peaks of one opponent future over frames 10..10+F, and whether its box leaves the road.

    Attributes:
      peak_accel: max |acceleration along the heading| (m/s^2).
      peak_yaw_rate: max |yaw rate| (rad/s).
      peak_curvature: max |yaw rate| / speed over frames faster than 2 m/s (1/m); 0 when never that fast.
      offroad: the box crosses a road edge at some frame 11..10+F.
      n_frames: F, the future frames measured.
    """

    peak_accel: float
    peak_yaw_rate: float
    peak_curvature: float
    offroad: bool
    n_frames: int

    def feasible(self, thresholds: Thresholds = THRESHOLDS) -> bool:
        return bool(
            self.peak_accel <= thresholds.accel
            and self.peak_yaw_rate <= thresholds.yaw_rate
            and self.peak_curvature <= thresholds.curvature
        )

    def to_dict(self) -> dict[str, float | bool | int]:
        return asdict(self)


def kinematic_peaks(
    context_xy: np.ndarray, context_yaw: float, future_xy: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(peak |accel|, peak |yaw rate|, peak curvature), each [...], of futures [..., F, 2] after `logged_context`."""
    kin = future_kinematics(context_xy, context_yaw, future_xy, dt)
    fast = kin.speed > CURVATURE_MIN_SPEED
    curvature = np.where(fast, np.abs(kin.yaw_rate) / np.maximum(kin.speed, CURVATURE_MIN_SPEED), 0.0)
    return np.abs(kin.accel).max(axis=-1), np.abs(kin.yaw_rate).max(axis=-1), curvature.max(axis=-1)


def _near_pairs(points: np.ndarray, centres: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (point, centre) whose grid cells (side `cell`) are neighbours: a superset of all pairs closer
    than `cell`, found by hashing instead of a full distance matrix."""
    big = np.int64(1 << 31)
    pc = np.floor(points / cell).astype(np.int64)
    cc = np.floor(centres / cell).astype(np.int64)
    ckey = cc[:, 0] * big + cc[:, 1]
    order = np.argsort(ckey, kind="stable")
    sorted_keys = ckey[order]
    pi_all, ci_all = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            qkey = (pc[:, 0] + dx) * big + (pc[:, 1] + dy)
            lo = np.searchsorted(sorted_keys, qkey, side="left")
            hi = np.searchsorted(sorted_keys, qkey, side="right")
            counts = hi - lo
            if not counts.any():
                continue
            pi = np.repeat(np.arange(points.shape[0]), counts)
            offsets = np.arange(pi.shape[0]) - np.repeat(np.cumsum(counts) - counts, counts)
            pi_all.append(pi)
            ci_all.append(order[np.repeat(lo, counts) + offsets])
    if not pi_all:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(pi_all), np.concatenate(ci_all)


def crossing_mask(xyyaw: np.ndarray, length: float, width: float, segments: np.ndarray) -> np.ndarray:
    """[K] bool: whether any box of track k (poses [K, F, 3], length x width) intersects a segment [S, 2, 2].

    Segments are cut into pieces no longer than the box's diagonal and paired with poses through a spatial hash,
    then tested exactly as zero-width boxes with the separating-axis test.
    """
    xyyaw = np.asarray(xyyaw, np.float64)
    k_tracks, f = xyyaw.shape[:2]
    out = np.zeros(k_tracks, np.bool_)
    if segments.shape[0] == 0 or f == 0 or k_tracks == 0:
        return out
    reach = 0.5 * float(np.hypot(length, width))
    flat = xyyaw.reshape(-1, 3)
    lo, hi = flat[:, :2].min(axis=0) - reach, flat[:, :2].max(axis=0) + reach
    seg = np.asarray(segments, np.float64)
    inside = np.all((seg.max(axis=1) > lo) & (seg.min(axis=1) < hi), axis=1)  # bounding rectangles meet
    if not inside.any():
        return out
    pieces = split_segments(seg[inside], 2.0 * reach)
    a, d = pieces[:, 0], pieces[:, 1] - pieces[:, 0]
    mid = a + 0.5 * d
    # A piece's points lie within `reach` of its midpoint, so a touching pair has centres closer than 2 reach.
    pi, si = _near_pairs(flat[:, :2], mid, 2.0 * reach)
    # Necessary condition: some point of the piece lies within `reach` of the box centre.
    rel = flat[pi, :2] - a[si]
    dd = np.einsum("ij,ij->i", d[si], d[si])
    t = np.clip(np.einsum("ij,ij->i", rel, d[si]) / np.maximum(dd, 1e-12), 0.0, 1.0)
    gap = rel - t[:, None] * d[si]
    keep = np.einsum("ij,ij->i", gap, gap) < reach * reach
    pi, si = pi[keep], si[keep]
    if pi.size == 0:
        return out
    seg_boxes = make_boxes(mid[si, 0], mid[si, 1], np.arctan2(d[si, 1], d[si, 0]), np.sqrt(dd[keep]), 0.0)
    car = make_boxes(flat[pi, 0], flat[pi, 1], flat[pi, 2], length, width)
    hit = boxes_overlap(car, seg_boxes)
    out[np.unique(pi[hit] // f)] = True
    return out


def crosses_edges(xyyaw: np.ndarray, length: float, width: float, segments: np.ndarray) -> bool:
    """Whether a box of length x width at any pose [F, 3] intersects a road-edge segment [S, 2, 2].

    The adversary's meaning of off-road, for boxes; a point beyond an edge is the prior's
    (`catbench.prior.metrics.beyond_edge`).
    """
    return bool(crossing_mask(np.asarray(xyyaw)[None], length, width, segments)[0])


def future_plausibility(
    scenario: Scenario, agent: int, future_xyyaw: np.ndarray, segments: np.ndarray | None = None
) -> Plausibility:
    """Plausibility of an agent's future poses [F, 3] of frames 11..10+F (F >= 3), joined to its logged history."""
    future_xyyaw = np.asarray(future_xyyaw, np.float64)
    context_xy, context_yaw = logged_context(scenario, agent)
    peaks = kinematic_peaks(context_xy, context_yaw, future_xyyaw[:, :2], scenario.dt)
    segs = scenario.road_map.edge_segments() if segments is None else segments
    off = crosses_edges(future_xyyaw, float(scenario.length[agent]), float(scenario.width[agent]), segs)
    return Plausibility(*(float(v) for v in peaks), off, int(future_xyyaw.shape[0]))


def plan_plausibility(scenario: Scenario, plan: AdversarialPlan, segments: np.ndarray | None = None) -> Plausibility:
    """Plausibility of a plan (its valid prefix; a `raw` plan is measured like the log)."""
    valid = plan.valid
    n = int(np.argmin(valid)) if not valid.all() else valid.shape[0]
    xyyaw = np.stack([plan.x[:n], plan.y[:n], plan.yaw[:n]], axis=-1)
    if n < 3:
        return Plausibility(0.0, 0.0, 0.0, False, n)
    return future_plausibility(scenario, plan.opponent, xyyaw, segments)


def played_offroad(scenario: Scenario, plan: AdversarialPlan, frames: int, segments: np.ndarray | None = None) -> bool:
    """Whether the plan's box crosses a road edge on the frames an episode of `frames` decision steps played
    (frames 11..10+frames of its valid prefix): what a viewer of that episode sees, where `plan_plausibility` measures
    the whole horizon even after a crash or an arrival has ended the episode."""
    valid = plan.valid
    n = min(int(np.argmin(valid)) if not valid.all() else valid.shape[0], max(int(frames), 0))
    if n == 0:
        return False
    xyyaw = np.stack([plan.x[:n], plan.y[:n], plan.yaw[:n]], axis=-1)
    segs = scenario.road_map.edge_segments() if segments is None else segments
    return crosses_edges(xyyaw, float(scenario.length[plan.opponent]), float(scenario.width[plan.opponent]), segs)


def logged_plausibility(scenario: Scenario, agent: int | None = None) -> Plausibility | None:
    """Plausibility of an agent's logged future (default: the opponent) over its valid prefix of frames 11..90.

    None when fewer than `MIN_LOGGED_FRAMES` frames after frame 10 are valid. The logged poses' own headings
    are used for the box; the kinematic measures come from the positions, as for a plan.
    """
    a = scenario.adversary if agent is None else int(agent)
    fut = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    valid = scenario.valid[a, fut]
    n = int(np.argmin(valid)) if not valid.all() else valid.shape[0]
    if n < MIN_LOGGED_FRAMES:
        return None
    xyyaw = np.stack([scenario.x[a, fut][:n], scenario.y[a, fut][:n], scenario.yaw[a, fut][:n]], axis=-1)
    return future_plausibility(scenario, a, xyyaw)


def measure_logs(scenarios: Iterable[Scenario]) -> tuple[list[Plausibility], int]:
    """Plausibility of every measurable logged opponent future, and how many were too short to measure."""
    records, skipped = [], 0
    for scenario in scenarios:
        rec = logged_plausibility(scenario)
        if rec is None:
            skipped += 1
        else:
            records.append(rec)
    return records, skipped


def calibrate_thresholds(
    records: Iterable[Plausibility], target: float = CALIBRATION_TARGET
) -> tuple[Thresholds, float, float]:
    """Thresholds that >= `target` of the records pass jointly, and (quantile used, joint pass rate).

    Each threshold is the same quantile q of its measure (the value at or above which 1 - q of the records lie);
    q is the smallest of a fine grid from `target` up for which the joint pass rate reaches `target`.
    """
    recs = list(records)
    if not recs:
        raise ValueError("calibrate_thresholds: no records")
    values = np.array([[r.peak_accel, r.peak_yaw_rate, r.peak_curvature] for r in recs], np.float64)
    for q in np.linspace(target, 1.0, 201):
        th = np.quantile(values, q, axis=0, method="higher")
        rate = float(np.mean(np.all(values <= th[None, :], axis=1)))
        if rate >= target:
            return Thresholds(*(float(v) for v in th)), float(q), rate
    th = values.max(axis=0)
    return Thresholds(*(float(v) for v in th)), 1.0, 1.0


def rates(records: Iterable[Plausibility], thresholds: Thresholds = THRESHOLDS) -> dict[str, float | int]:
    """{"n", "feasible_rate", "offroad_rate"} of a set of measured futures."""
    recs = list(records)
    if not recs:
        return {"n": 0, "feasible_rate": float("nan"), "offroad_rate": float("nan")}
    return {
        "n": len(recs),
        "feasible_rate": float(np.mean([r.feasible(thresholds) for r in recs])),
        "offroad_rate": float(np.mean([r.offroad for r in recs])),
    }
