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
from collections.abc import Mapping, Sequence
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


def crossed_random_effects(diff: np.ndarray, level: float = 0.95) -> dict[str, Any]:
    """The mean of a [seeds, scenes] matrix of paired differences under a crossed random-effects model,
    d[i, j] = mu + seed_i + scene_j + e_ij, by the method of moments (two-way ANOVA without replication).

    Why beside the two-way bootstrap: that bootstrap counts the residual's variance once for the seeds' and once for the
    scenes' resampling (about three times in all), so its interval is conservative; this is the model's own standard
    error, Var(mean) = (MS_seed + MS_scene - MS_res) / (seeds x scenes), with a Satterthwaite t interval (a factor
    whose component is estimated at 0 is pooled, `_mean_variance`). Scenes missing on any seed are dropped (the
    formulas need a full matrix); the variance components are clipped at 0.
    """
    d = np.asarray(diff, float)
    d = d[:, ~np.isnan(d).any(axis=0)]
    a, b = d.shape
    nan_result = {"difference": math.nan, "se": math.nan, "ci95": [math.nan, math.nan], "df": math.nan,
                  "components": {"seed": math.nan, "scene": math.nan, "residual": math.nan},
                  "n_seeds": a, "n_scenes": b}  # fmt: skip
    if a < 2 or b < 2:
        return nan_result
    from scipy import stats as scipy_stats

    mu = float(d.mean())
    seed_means, scene_means = d.mean(axis=1), d.mean(axis=0)
    ms_seed = b * float(np.sum((seed_means - mu) ** 2)) / (a - 1)
    ms_scene = a * float(np.sum((scene_means - mu) ** 2)) / (b - 1)
    resid = d - seed_means[:, None] - scene_means[None, :] + mu
    ms_res = float(np.sum(resid**2)) / ((a - 1) * (b - 1))
    var_ab, df = _mean_variance(ms_seed, ms_scene, ms_res, a, b, float(np.var(d, ddof=1)))
    se = math.sqrt(var_ab / (a * b))
    half = float(scipy_stats.t.ppf(0.5 + level / 2, df)) * se
    return {
        "difference": mu,
        "se": se,
        "ci95": [mu - half, mu + half],
        "df": float(df),
        "components": {"seed": max(0.0, (ms_seed - ms_res) / b), "scene": max(0.0, (ms_scene - ms_res) / a),
                       "residual": ms_res},  # fmt: skip
        "n_seeds": a,
        "n_scenes": b,
    }


def _mean_variance(ms_seed: float, ms_scene: float, ms_res: float, a: int, b: int,
                   total: float) -> tuple[float, float]:  # fmt: skip
    """(seeds x scenes x Var(mean), degrees of freedom). A factor whose mean square falls below the residual's has
    a variance component estimated at 0 and is pooled into the residual (the reduced model), so that neither the
    variance nor Satterthwaite's degrees of freedom rest on a negative estimate."""
    seed, scene = ms_seed > ms_res, ms_scene > ms_res
    if seed and scene:
        combo = ms_seed + ms_scene - ms_res
        terms = [(ms_seed, a - 1), (ms_scene, b - 1), (ms_res, (a - 1) * (b - 1))]
        return combo, combo**2 / sum(ms**2 / k for ms, k in terms)
    if seed:
        return ms_seed, float(a - 1)
    if scene:
        return ms_scene, float(b - 1)
    return total, float(a * b - 1)


def seeds_needed(components: Mapping[str, float], n_scenes: int, effect: float, alpha: float = 0.05,
                 power: float = 0.8) -> int:  # fmt: skip
    """How many seeds (runs per pipeline) a paired contrast of size `effect` needs for `power` at two-sided `alpha`
    under the crossed model's variance `components` of the paired (seed, scene) cell (normal approximation)."""
    from scipy import stats as scipy_stats

    z = float(scipy_stats.norm.ppf(1 - alpha / 2) + scipy_stats.norm.ppf(power))
    seed, scene, residual = components["seed"], components["scene"], components["residual"]
    room = (abs(effect) / z) ** 2 - scene / n_scenes
    if room <= 0:
        return -1  # more seeds cannot reach it: the scenes' share alone is too large
    return max(2, math.ceil((seed + residual / n_scenes) / room))
