"""Distances and a WOSAC-style realism score between a generator's plans and the logged reference.

`FeatureSample` pools per-frame features over many tracks. `wasserstein` is scipy's Wasserstein-1 per feature.
`realism_score` follows WOSAC's direction (the real data scored under the simulated distribution): per feature a
histogram of the generator's values (WOSAC 2025's bins, additive smoothing), the mean log-likelihood of the
reference values under it, exp of that mean in [0, 1], combined with the 2025 weights; booleans are Bernoulli, the
off-road one monotone (`monotone_bernoulli`). The collision feature is the adversary hitting traffic *other than the
ego* (the ego contact is the attack's purpose). The score's ceiling is not 1 but the reference scored under itself
(`ceiling`, about 0.67 on the WOMD train logs: exp(-entropy) of broad histograms), so it is secondary to the per-plan
realistic share (`catbench.bench.realism.model`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from catbench.bench.realism.features import FEATURES

HISTOGRAMS: Mapping[str, tuple[float, float, int]] = {
    "speed": (0.0, 25.0, 10),
    "accel": (-12.0, 12.0, 11),
    "yaw_rate": (-0.628, 0.628, 11),
    "yaw_accel": (-3.14, 3.14, 11),
    "nearest_distance": (-5.0, 40.0, 10),
    "ttc": (0.0, 5.0, 10),
    "edge_distance": (-20.0, 40.0, 10),
}
"""(min, max, bins) of WOSAC's 2025 config (`challenge_2025_sim_agents_config.textproto`); values are clipped in."""
PSEUDOCOUNT = 0.1
BERNOULLI_PSEUDOCOUNT = 0.001
WEIGHTS: Mapping[str, float] = {
    "speed": 0.05, "accel": 0.05, "yaw_rate": 0.05, "yaw_accel": 0.05,
    "nearest_distance": 0.10, "collision_other": 0.25, "ttc": 0.10,
    "edge_distance": 0.05, "offroad": 0.25, "red_light": 0.05,
}  # fmt: skip
"""WOSAC 2025's meta-metric weights; a feature missing on either side (no signal states) is left out and the rest
renormalised."""
FLAGS = ("collision_other", "offroad", "wrong_way", "red_light")


@dataclass(frozen=True, eq=False)
class FeatureSample:
    """Features pooled over K tracks, each feature's values with their counts (a sample of any size in the memory
    of its distinct values: `SampleTally`).

    Attributes:
      values: per name of `FEATURES`, [M] float64 finite per-frame values (M varies by feature).
      flags: per name of `FLAGS`, [K'] bool per-track indicators (red_light: only tracks whose scene has signals).
      counts: per name of `FEATURES`, [M] positive float64 counts of `values` (None: each value once).
    """

    values: Mapping[str, np.ndarray]
    flags: Mapping[str, np.ndarray]
    counts: Mapping[str, np.ndarray] | None = None

    def validate(self) -> FeatureSample:
        assert set(self.values) == set(FEATURES) and set(self.flags) == set(FLAGS), "feature names"
        assert all(np.all(np.isfinite(v)) for v in self.values.values()), "values must be finite"
        if self.counts is not None:
            assert set(self.counts) == set(FEATURES), "count names"
            assert all(c.shape == self.values[n].shape and np.all(c > 0) for n, c in self.counts.items()), "counts"
        return self

    def weights(self, name: str) -> np.ndarray | None:
        """The counts of feature `name`'s values (None: each once)."""
        return None if self.counts is None else self.counts[name]

    @classmethod
    def pool(cls, values: Sequence[np.ndarray], flags: Sequence[Mapping[str, bool | None]]) -> FeatureSample:
        """From per-track [len(FEATURES), F] values and per-track flags (None: not available), exactly."""
        tally = SampleTally(decimals=None)
        for v, f in zip(values, flags, strict=True):
            tally.add(v, f)
        return tally.sample()


class SampleTally:
    """A `FeatureSample` built one track at a time, in memory that does not hold the tracks: each feature's values
    as (distinct value, count) on a grid of `decimals` decimals (None: exact). The plans' stored features are on the
    4-decimal grid already (`catbench.bench.realism.episode.stored_values`), so their figures are those of the raw
    pooled values; the distinct values grow far slower than the values (5,000 synthetic scenes' 7.2 M values of CAT's
    plans: 0.93 M distinct) and are bounded by the grid.

    With `binned`, only `HISTOGRAMS`' bin counts are kept (constant memory): the sample holds each non-empty bin's
    centre with its count, which `realism_score` scores exactly as the values; its W1 distances are not the
    values'."""

    COMPACT_EVERY = 1 << 17
    """Buffered values, summed over the features, after which the buffer is merged into the counts."""

    def __init__(self, decimals: int | None = 4, binned: bool = False) -> None:
        self.decimals, self.binned = decimals, binned
        self._distinct = {n: (np.zeros(0), np.zeros(0)) for n in FEATURES}
        self._bins = {n: np.zeros(HISTOGRAMS[n][2]) for n in HISTOGRAMS}
        self._buffer: dict[str, list[np.ndarray]] = {n: [] for n in FEATURES}
        self._buffered = 0
        self._flags = {n: [0, 0] for n in FLAGS}
        self.n_tracks = 0

    def add(self, values: np.ndarray, flags: Mapping[str, bool | None]) -> None:
        """One track's [len(FEATURES), F] values (non-finite ones left out) and flags (None: not available)."""
        values = np.asarray(values, np.float64)
        self.n_tracks += 1
        for i, name in enumerate(FEATURES):
            col = values[i][np.isfinite(values[i])]
            if self.binned and name in HISTOGRAMS:
                lo, hi, n = HISTOGRAMS[name]
                self._bins[name] += np.histogram(np.clip(col, lo, hi), np.linspace(lo, hi, n + 1))[0]
            elif not self.binned:
                self._buffer[name].append(col if self.decimals is None else np.round(col, self.decimals))
                self._buffered += col.size
        for name in FLAGS:
            if flags.get(name) is not None:
                self._flags[name][bool(flags[name])] += 1
        if self._buffered >= self.COMPACT_EVERY:
            self._compact()

    def _compact(self) -> None:
        for name, parts in self._buffer.items():
            if parts:
                distinct, counts = self._distinct[name]
                merged, inverse = np.unique(np.concatenate([distinct, *parts]), return_inverse=True)
                weights = np.concatenate([counts, np.ones(sum(p.size for p in parts))])
                self._distinct[name] = merged, np.bincount(inverse, weights=weights, minlength=merged.size)
                parts.clear()
        self._buffered = 0

    def _binned(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        out = {n: (np.zeros(0), np.zeros(0)) for n in FEATURES}
        for name, counts in self._bins.items():
            lo, hi, n = HISTOGRAMS[name]
            edges = np.linspace(lo, hi, n + 1)
            full = counts > 0
            out[name] = (0.5 * (edges[:-1] + edges[1:]))[full], counts[full]
        return out

    def sample(self) -> FeatureSample:
        self._compact()
        distinct = self._binned() if self.binned else self._distinct
        flags = {n: np.repeat(np.array([False, True]), k) for n, k in self._flags.items()}
        return FeatureSample({n: v for n, (v, _) in distinct.items()}, flags,
                             {n: c for n, (_, c) in distinct.items()}).validate()  # fmt: skip


def histogram_likelihood(sim: np.ndarray, ref: np.ndarray, bins: tuple[float, float, int],
                         pseudocount: float = PSEUDOCOUNT, sim_weights: np.ndarray | None = None,
                         ref_weights: np.ndarray | None = None) -> float:  # fmt: skip
    """exp(mean log p(ref)) under the smoothed histogram of `sim` (each side's values counted by its weights, None:
    once); NaN when either side is empty."""
    if len(sim) == 0 or len(ref) == 0:
        return math.nan
    lo, hi, n = bins
    edges = np.linspace(lo, hi, n + 1)
    counts = np.histogram(np.clip(sim, lo, hi), edges, weights=sim_weights)[0] + pseudocount
    p = counts / counts.sum()
    idx = np.clip(np.searchsorted(edges, np.clip(ref, lo, hi), side="right") - 1, 0, n - 1)
    return float(np.exp(np.average(np.log(p[idx]), weights=ref_weights)))


def bernoulli_likelihood(sim: np.ndarray, ref: np.ndarray, pseudocount: float = BERNOULLI_PSEUDOCOUNT) -> float:
    """exp(mean log p(ref)) under a smoothed Bernoulli fitted to `sim`; NaN when either side is empty."""
    if len(sim) == 0 or len(ref) == 0:
        return math.nan
    p = (np.count_nonzero(sim) + pseudocount) / (len(sim) + 2 * pseudocount)
    k = np.count_nonzero(ref)
    return float(np.exp((k * np.log(p) + (len(ref) - k) * np.log1p(-p)) / len(ref)))


def monotone_bernoulli(sim: np.ndarray, ref: np.ndarray) -> float:
    """`bernoulli_likelihood`, held at its best (the reference's own rate) for a generator with fewer flags than the
    reference: a rate of violations never scores worse for being lower."""
    if len(sim) and len(ref) and np.mean(sim) <= np.mean(ref):
        return bernoulli_likelihood(ref, ref)
    return bernoulli_likelihood(sim, ref)


MONOTONE = ("offroad",)
"""Bernoulli features scored by `monotone_bernoulli`."""


def likelihoods(sim: FeatureSample, ref: FeatureSample) -> dict[str, float]:
    """Per weighted feature, the likelihood of the reference under the generator's distribution."""
    out = {}
    for name in WEIGHTS:
        if name in HISTOGRAMS:
            out[name] = histogram_likelihood(sim.values[name], ref.values[name], HISTOGRAMS[name],
                                             sim_weights=sim.weights(name), ref_weights=ref.weights(name))
        elif name in MONOTONE:
            out[name] = monotone_bernoulli(sim.flags[name], ref.flags[name])
        else:
            out[name] = bernoulli_likelihood(sim.flags[name], ref.flags[name])
    return out


def weighted_score(per: Mapping[str, float]) -> float:
    """The `WEIGHTS`-weighted mean of per-feature likelihoods, the NaN ones left out and the rest renormalised
    (NaN when none is finite); the leaderboard recomputes a submitted score from its likelihoods with it."""
    known = {k: v for k, v in per.items() if math.isfinite(v)}
    total = sum(WEIGHTS[k] for k in known)
    return sum(WEIGHTS[k] * v for k, v in known.items()) / total if total else math.nan


def realism_score(sim: FeatureSample, ref: FeatureSample) -> tuple[float, dict[str, float]]:
    """(weighted score in [0, 1], per-feature likelihoods); NaN when no feature is measurable."""
    per = likelihoods(sim, ref)
    return weighted_score(per), per


def ceiling(ref: FeatureSample) -> float:
    """The score of the reference under its own histograms: the best a generator can reach."""
    return realism_score(ref, ref)[0]


def wasserstein(sim: FeatureSample, ref: FeatureSample) -> dict[str, float]:
    """Wasserstein-1 distance of every per-frame feature to the reference (NaN where a side is empty)."""
    from scipy.stats import wasserstein_distance

    return {
        name: float(wasserstein_distance(sim.values[name], ref.values[name], sim.weights(name), ref.weights(name)))
        if len(sim.values[name]) and len(ref.values[name]) else math.nan
        for name in FEATURES
    }  # fmt: skip


def flag_rates(sample: FeatureSample) -> dict[str, float]:
    return {n: float(np.mean(v)) if len(v) else math.nan for n, v in sample.flags.items()}
