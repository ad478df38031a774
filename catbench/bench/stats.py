"""Small pure statistics for benchmark tables: binomial confidence intervals and summary figures.

The Wilson score interval (Wilson 1927) is used for attack-success rates because, unlike the normal approximation,
it stays inside [0, 1] and is not degenerate at 0 % or 100 % — the rates a generation benchmark reports most:

    centre = (p + z^2 / 2n) / (1 + z^2 / n),   half = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2)

with p = k / n. An empty sample gives NaN, never a confident-looking interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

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
