"""Per-plan realism, calibrated on held-out logs: is this one plan something the logged drivers would do?

A pooled score hides a defect in a few frames of one plan among thousands of frames; this judges each plan alone.
A plan is *realistic* when
1. it passes the physical gate (`catbench.bench.realism.gate`): no continuous measure above the limit the train
   logs set (their `GATE_QUANTILE` quantile of per-track peaks), no overlap with traffic at frame 11, not wrong-way
   (a boolean the train logs raise on more than 1 - `GATE_QUANTILE` of their tracks is not counted: a pedestrian's
   logs overlap other pedestrians at frame 11 in 7 % of the tracks);
2. its kinematics are likely under the train logs': each frame's log-likelihood is the sum over `KIN_FEATURES` of
   log densities conditional on the frame's speed band (`SPEED_BANDS`; smoothed histograms `BINS`), and the plan is
   summarised by the mean over its frames and its worst 0.5 s (the lowest mean over `WINDOW` consecutive frames);
3. neither summary lies in the train logs' lowest `LOWEST` (the `percentile` of a plan is the smaller of the two
   summaries' percentiles among the train logs'). The logs' summaries are cross-fitted (`FOLDS` folds: each fold
   scored under densities fitted on the others), so the percentile is that of an unseen log.
Everything is fitted on the train split only, one model per reference type (`catbench.bench.realism.reference`:
vehicles, pedestrians, cyclists); a method's figure is the share of its judged plans that are realistic, with a
Wilson interval.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from catbench.bench.realism.features import FEATURES
from catbench.bench.realism.gate import BOOLEAN, CONTINUOUS, Gate, gate_failures
from catbench.constants import DT
from catbench.scenario.types import Scenario

KIN_FEATURES = ("accel", "jerk", "yaw_rate", "yaw_accel", "lat_accel")
"""Frame features scored: the stored kinematics and lateral acceleration (speed x yaw rate)."""
BINS: Mapping[str, tuple[float, float, int]] = {
    "accel": (-15.0, 15.0, 60), "jerk": (-60.0, 60.0, 60), "yaw_rate": (-1.2, 1.2, 48),
    "yaw_accel": (-6.0, 6.0, 60), "lat_accel": (-12.0, 12.0, 48),
}  # fmt: skip
"""(low, high, bins) per feature; values outside are counted in the end bins."""
SPEED_BANDS = (1.0, 4.0, 8.0, 13.0)
"""m/s edges of the speed bands the densities are conditional on (stopped, slow, urban, arterial, fast)."""
PSEUDOCOUNT = 0.5
"""Per bin, so that a value never seen in the logs has a small, finite density."""
WINDOW = round(0.5 / DT)
GATE_QUANTILE = 0.995
LOWEST = 0.02
FOLDS = 5


@dataclass(frozen=True)
class Verdict:
    """One plan's judgement: `realistic`, its `percentile` among the train logs (0..1) and the gate measures over
    their limits."""

    realistic: bool
    percentile: float
    gate_failures: tuple[str, ...]


def frame_features(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([F] speed, [len(KIN_FEATURES), F] features) of a track's stored values [len(FEATURES), F] (NaN: missing)."""
    v = np.asarray(values, np.float64)
    row = {n: v[FEATURES.index(n)] for n in ("speed", "accel", "jerk", "yaw_rate", "yaw_accel")}
    row["lat_accel"] = row["speed"] * row["yaw_rate"]
    return row["speed"], np.stack([row[n] for n in KIN_FEATURES])


def _bin(name: str, x: np.ndarray) -> np.ndarray:
    lo, hi, n = BINS[name]
    return np.clip(((x - lo) / (hi - lo) * n).astype(np.int64), 0, n - 1)


def fit_density(tracks: Sequence[np.ndarray]) -> np.ndarray:
    """[bands, len(KIN_FEATURES), max bins] log densities (per unit of each feature) of the tracks' frames."""
    n_bins = max(b[2] for b in BINS.values())
    counts = np.zeros((len(SPEED_BANDS) + 1, len(KIN_FEATURES), n_bins))
    for values in tracks:
        speed, x = frame_features(values)
        band = np.digitize(np.nan_to_num(speed), SPEED_BANDS)
        for i, name in enumerate(KIN_FEATURES):
            ok = np.isfinite(x[i])
            np.add.at(counts[:, i], (band[ok], _bin(name, x[i, ok])), 1.0)
    out = np.full(counts.shape, -np.inf)
    for i, (lo, hi, n) in enumerate(BINS[k] for k in KIN_FEATURES):
        c = counts[:, i, :n] + PSEUDOCOUNT
        out[:, i, :n] = np.log(c / c.sum(axis=1, keepdims=True) / ((hi - lo) / n))
    return out


def frame_loglik(log_density: np.ndarray, values: np.ndarray) -> np.ndarray:
    """[F] per-frame log-likelihood (sum over the features measured at the frame) of stored values."""
    speed, x = frame_features(values)
    band = np.digitize(np.nan_to_num(speed), SPEED_BANDS)
    ll = np.zeros(len(speed))
    for i, name in enumerate(KIN_FEATURES):
        ok = np.isfinite(x[i])
        ll[ok] += log_density[band[ok], i, _bin(name, x[i, ok])]
    return ll


def summaries(frame_ll: np.ndarray) -> tuple[float, float]:
    """(mean, worst `WINDOW`-frame mean) of per-frame log-likelihoods (the whole track when shorter)."""
    ll = np.asarray(frame_ll, np.float64)
    w = min(WINDOW, len(ll))
    windows = np.convolve(ll, np.ones(w) / w, mode="valid")
    return float(ll.mean()), float(windows.min())


def cross_fitted(tracks: Sequence[np.ndarray], folds: int = FOLDS) -> np.ndarray:
    """[K, 2] summaries of each track under densities fitted on the folds it is not in (fold = index % folds)."""
    out = np.zeros((len(tracks), 2))
    for k in range(folds):
        held = [i for i in range(len(tracks)) if i % folds == k]
        density = fit_density([t for i, t in enumerate(tracks) if i % folds != k])
        for i in held:
            out[i] = summaries(frame_loglik(density, tracks[i]))
    return out


@dataclass(frozen=True, eq=False)
class RealismModel:
    """The train logs' yardstick (fitted by `fit_model`).

    Attributes:
      log_density: see `fit_density` (all train tracks).
      calibration: [K, 2] the train tracks' cross-fitted (mean, worst) summaries.
      limits: per `CONTINUOUS` gate measure, its limit.
      booleans: the `BOOLEAN` gate measures that fail a plan (those the train tracks rarely raise).
    """

    log_density: np.ndarray
    calibration: np.ndarray
    limits: Mapping[str, float]
    booleans: tuple[str, ...] = BOOLEAN

    def percentile(self, values: np.ndarray) -> float:
        """The smaller of the plan's two summaries' percentiles (share of train logs at or below it)."""
        s = summaries(frame_loglik(self.log_density, values))
        return float(min(np.mean(self.calibration[:, j] <= s[j]) for j in range(2)))

    def judge(self, values: np.ndarray, gate: Gate) -> Verdict:
        """The `Verdict` of a plan's stored kinematic values [len(FEATURES), F] and gate measures."""
        failures = gate_failures(gate, self.limits, self.booleans)
        pct = self.percentile(values)
        return Verdict(not failures and pct >= LOWEST, pct, failures)

    def judge_stored(self, stored: Mapping[str, Any]) -> Verdict:
        """The `Verdict` of a plan's stored features (`catbench.bench.realism.episode.Stored`)."""
        values = np.array([[np.nan if x is None else x for x in col] for col in stored["values"]], np.float64)
        return self.judge(values, stored["gate"])

    def unrealistic(self, scenario: Scenario, agent: int, cand_xyyaw: np.ndarray) -> np.ndarray:
        """[M] bool: the candidate futures [M, F, 3] (frames 11..10+F) that are not realistic, each judged as the
        benchmark judges a played plan of it (among the logged traffic): realism-aware CAT's filter."""
        from catbench.bench.realism.episode import stored_values
        from catbench.bench.realism.features import logged_others, map_segments, track_features

        others, segments = logged_others(scenario, agent), map_segments(scenario)
        out = np.zeros(len(cand_xyyaw), np.bool_)
        for i, xyyaw in enumerate(np.asarray(cand_xyyaw, np.float64)):
            feats = track_features(scenario, agent, xyyaw, others, *segments)
            stored = {"values": stored_values(feats), "gate": feats.gate}
            out[i] = not self.judge_stored(stored).realistic
        return out


def fit_model(tracks: Sequence[tuple[np.ndarray, Gate]]) -> RealismModel:
    """The model of logged tracks (stored values [len(FEATURES), F], gate measures); at least `FOLDS` tracks."""
    if len(tracks) < FOLDS:
        raise ValueError(f"realism model: need at least {FOLDS} logged tracks, got {len(tracks)}")
    values = [np.asarray(v, np.float64) for v, _ in tracks]
    limits = {k: float(np.quantile([g[k] for _, g in tracks], GATE_QUANTILE, method="higher")) for k in CONTINUOUS}
    booleans = tuple(k for k in BOOLEAN if np.mean([bool(g[k]) for _, g in tracks]) <= 1.0 - GATE_QUANTILE)
    return RealismModel(fit_density(values), cross_fitted(values), limits, booleans)
