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
    """Features pooled over K tracks.

    Attributes:
      values: per name of `FEATURES`, [M] float64 finite per-frame values (M varies by feature).
      flags: per name of `FLAGS`, [K'] bool per-track indicators (red_light: only tracks whose scene has signals).
    """

    values: Mapping[str, np.ndarray]
    flags: Mapping[str, np.ndarray]

    def validate(self) -> FeatureSample:
        assert set(self.values) == set(FEATURES) and set(self.flags) == set(FLAGS), "feature names"
        assert all(np.all(np.isfinite(v)) for v in self.values.values()), "values must be finite"
        return self

    @classmethod
    def pool(cls, values: Sequence[np.ndarray], flags: Sequence[Mapping[str, bool | None]]) -> FeatureSample:
        """From per-track [len(FEATURES), F] values and per-track flags (None: not available)."""
        vals = {}
        for i, name in enumerate(FEATURES):
            parts = [np.asarray(v, np.float64)[i] for v in values]
            col = np.concatenate(parts) if parts else np.zeros(0)
            vals[name] = col[np.isfinite(col)]
        fl = {n: np.array([bool(f[n]) for f in flags if f.get(n) is not None], bool) for n in FLAGS}
        return cls(vals, fl).validate()


def histogram_likelihood(sim: np.ndarray, ref: np.ndarray, bins: tuple[float, float, int],
                         pseudocount: float = PSEUDOCOUNT) -> float:  # fmt: skip
    """exp(mean log p(ref)) under the smoothed histogram of `sim`; NaN when either side is empty."""
    if len(sim) == 0 or len(ref) == 0:
        return math.nan
    lo, hi, n = bins
    edges = np.linspace(lo, hi, n + 1)
    counts = np.histogram(np.clip(sim, lo, hi), edges)[0] + pseudocount
    p = counts / counts.sum()
    idx = np.clip(np.searchsorted(edges, np.clip(ref, lo, hi), side="right") - 1, 0, n - 1)
    return float(np.exp(np.mean(np.log(p[idx]))))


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
            out[name] = histogram_likelihood(sim.values[name], ref.values[name], HISTOGRAMS[name])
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
        name: float(wasserstein_distance(sim.values[name], ref.values[name]))
        if len(sim.values[name]) and len(ref.values[name]) else math.nan
        for name in FEATURES
    }  # fmt: skip


def flag_rates(sample: FeatureSample) -> dict[str, float]:
    return {n: float(np.mean(v)) if len(v) else math.nan for n, v in sample.flags.items()}
