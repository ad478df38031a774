"""Small pure statistics for benchmark tables: binomial confidence intervals and summary figures.

The Wilson score interval (Wilson 1927) is used for attack-success rates because, unlike the normal approximation,
it stays inside [0, 1] and is not degenerate at 0 % or 100 % — the rates a generation benchmark reports most:

    centre = (p + z^2 / 2n) / (1 + z^2 / n),   half = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2)

with p = k / n. An empty sample gives NaN, never a confident-looking interval.

Over seeds (Table 2, the board): the sample standard deviation (ddof 1) with a t interval of the mean, the
interquartile mean over runs, rliable's stratified bootstrap for a pipeline's rate, and paired contrasts with a
two-way (seed x scene) bootstrap interval and p-value and two sign-flip permutation tests — the analysis the README
pre-registers. The bootstraps are written here with numpy rather than taken from rliable (which brings `arch` and its
own plotting stack) or `scipy.stats.bootstrap` (which resamples one axis and cannot stratify); each is a few lines
and is tested against hand-worked cases.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile: a two-sided 95 % interval."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """(low, high) Wilson score interval of a binomial rate with `successes` out of `n`; (nan, nan) when n = 0."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"wilson_interval: need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n))
    # Clamp the rounding error of p = 0 or 1, where the interval touches the bound exactly.
    return (max(0.0, centre - half), min(1.0, centre + half))


def rate(flags: Sequence[bool]) -> float:
    """Fraction of True values; NaN for an empty sequence (no episode must not read as 0 %)."""
    return float(sum(bool(f) for f in flags) / len(flags)) if flags else math.nan


def describe(values: Sequence[float]) -> dict[str, float]:
    """{"mean", "std", "median"} of a sample (population std); NaN for an empty one."""
    n = len(values)
    if n == 0:
        return {"mean": math.nan, "std": math.nan, "median": math.nan}
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / n)
    ordered = sorted(values)
    mid = n // 2
    median = ordered[mid] if n % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])
    return {"mean": float(mean), "std": float(std), "median": float(median)}


def spread_text(mean: float, std: float, n_seeds: int) -> str:
    """"mean ± std" in per cent (one decimal), the mean alone for one seed: a single run has no spread to show."""
    text = f"{100 * mean:.1f}"
    return text if n_seeds < 2 else f"{text} ± {100 * std:.1f}"


# ---------------------------------------------------------------------- over seeds and runs (Table 2, the board)
BOOTSTRAP_REPS = 10_000
"""Resamples of every bootstrap and flips of every permutation test (the README's pre-registered analysis)."""


def seed_spread(values: Sequence[float], z_level: float = 0.95) -> dict[str, Any]:
    """Spread of per-seed figures: {"mean", "std" (sample, ddof 1), "ci95" (t interval of the mean), "iqm", "n"}.

    One seed has no spread: std and the interval are NaN (never a confident-looking 0)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    n = int(x.size)
    if n == 0:
        return {"mean": math.nan, "std": math.nan, "ddof": 1, "ci95": [math.nan, math.nan], "iqm": math.nan, "n": 0}
    from scipy import stats as scipy_stats  # here: SciPy's import is most of a command's `--help` time

    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else math.nan
    half = float(scipy_stats.t.ppf(0.5 + z_level / 2, n - 1)) * std / math.sqrt(n) if n > 1 else math.nan
    return {"mean": mean, "std": std, "ddof": 1, "ci95": [mean - half, mean + half], "iqm": iqm(x), "n": n}


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean (the mean of the middle 50 %, `scipy.stats.trim_mean` at 25 %), rliable's robust figure
    over runs; NaN when empty."""
    from scipy import stats as scipy_stats

    x = np.asarray(values, float)
    return float(scipy_stats.trim_mean(x, 0.25)) if x.size else math.nan


def stratified_bootstrap_ci(values: np.ndarray, rng: np.random.Generator, reps: int = BOOTSTRAP_REPS,
                            level: float = 0.95) -> list[float]:  # fmt: skip
    """Percentile interval of the mean of a [seeds, scenes] matrix, rliable's stratified bootstrap: within each
    scene (the benchmark's fixed task), the seeds (runs) are resampled with replacement. NaN cells are missing."""
    v = np.asarray(values, float)
    n_seeds, n_scenes = v.shape
    if n_seeds < 2:
        return [math.nan, math.nan]
    idx = rng.integers(0, n_seeds, size=(reps, n_seeds, n_scenes))
    means = np.nanmean(np.take_along_axis(v[None], idx, axis=1), axis=(1, 2))
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return [float(lo), float(hi)]


def two_way_bootstrap(diff: np.ndarray, rng: np.random.Generator, reps: int = BOOTSTRAP_REPS) -> np.ndarray:
    """[reps] means of a [seeds, scenes] matrix resampled over seeds and over scenes independently, with
    replacement: both the training runs and the test scenes count as samples. NaN cells are missing."""
    d = np.asarray(diff, float)
    n_seeds, n_scenes = d.shape
    out = np.empty(reps)
    for r in range(reps):
        seeds = rng.integers(0, n_seeds, n_seeds)
        scenes = rng.integers(0, n_scenes, n_scenes)
        out[r] = np.nanmean(d[np.ix_(seeds, scenes)])
    return out


def bootstrap_p(boot: np.ndarray) -> float:
    """Two-sided p-value of "mean 0" from bootstrap means: twice the smaller share on either side of 0 (capped at 1),
    so that p < 1 - level exactly when the percentile interval excludes 0."""
    b = np.asarray(boot, float)
    return float(min(1.0, 2 * min(np.mean(b <= 0), np.mean(b >= 0))))


def sign_flip_p(diff: np.ndarray, rng: np.random.Generator, reps: int = BOOTSTRAP_REPS) -> float:
    """Paired permutation test of the mean of a [seeds, scenes] matrix of paired differences: every cell's sign is
    flipped at random (the two pipelines are exchangeable on each seed and scene), two-sided, (1 + k) / (1 + reps)."""
    d = np.asarray(diff, float)
    observed = abs(np.nanmean(d))
    hits = 0
    for _ in range(reps):
        signs = rng.choice((-1.0, 1.0), size=d.shape)
        hits += abs(np.nanmean(signs * d)) >= observed - 1e-12
    return float((1 + hits) / (1 + reps))


def exact_sign_flip_p(seed_means: Sequence[float]) -> float:
    """Exact two-sided sign-flip test over per-seed mean differences: all 2^n sign patterns (n seeds); its smallest
    possible value is 2 / 2^n."""
    d = np.asarray(seed_means, float)
    n = d.size
    if n == 0:
        return math.nan
    signs = np.array(np.meshgrid(*[(-1.0, 1.0)] * n)).reshape(n, -1).T
    stats = np.abs((signs * d).mean(axis=1))
    return float(np.mean(stats >= abs(d.mean()) - 1e-12))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment (family-wise error) of a list of p-values, in the input order."""
    p = np.asarray(pvalues, float)
    order = np.argsort(p)
    m = p.size
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return [float(a) for a in adjusted]


def paired_contrast(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                    reps: int = BOOTSTRAP_REPS) -> dict[str, Any]:  # fmt: skip
    """A − B on [seeds, scenes] matrices paired by seed and scene (NaN: missing; a pair lacking either is dropped):
    the mean difference, its two-way bootstrap 95 % interval and p-value, the scene-level sign-flip and the exact
    seed-level sign-flip p-values, the relative change, and the per-seed differences."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    diff = np.where(np.isnan(a) | np.isnan(b), np.nan, a - b)
    mean_b = float(np.nanmean(np.where(np.isnan(diff), np.nan, b)))
    value = float(np.nanmean(diff))
    boot = two_way_bootstrap(diff, rng, reps)
    per_seed = np.nanmean(diff, axis=1)
    return {
        "difference": value,
        "ci95": [float(q) for q in np.quantile(boot, [0.025, 0.975])],
        "p_value": bootstrap_p(boot),
        "p_sign_flip_scenes": sign_flip_p(diff, rng, reps),
        "p_sign_flip_seeds": exact_sign_flip_p(per_seed),
        "relative_change": value / mean_b if mean_b > 0 else math.nan,
        "per_seed": [float(x) for x in per_seed],
        "n_seeds": int(diff.shape[0]),
        "n_pairs": int(np.sum(~np.isnan(diff))),
    }
