"""Wilson score interval and summary figures against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from catbench.bench.stats import describe, rate, wilson_interval


def hand_wilson(k: int, n: int, z: float) -> tuple[float, float]:
    """Wilson's formula written out the textbook way: (p + z^2/2n ± z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    p = k / n
    root = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return ((p + z**2 / (2 * n) - root) / (1 + z**2 / n), (p + z**2 / (2 * n) + root) / (1 + z**2 / n))


@pytest.mark.parametrize(
    "k, n, expected",
    [
        # z = 1.96, worked by hand: z^2 = 3.8416.
        # 0/10: centre = (3.8416/20) / 1.38416 = 0.13877, half = 1.96/1.38416 * sqrt(3.8416/400) = 0.13877.
        (0, 10, (0.0, 0.27754)),
        # 5/10: centre 0.5, half = 1.96/1.38416 * sqrt(0.025 + 0.009604) = 1.416021 * 0.186021 = 0.263411.
        (5, 10, (0.23659, 0.76341)),
        # 10/10 mirrors 0/10.
        (10, 10, (0.72246, 1.0)),
        # 91/100 (the paper's CAT rate vs replay): p = .91, z^2/n = .038416,
        # centre = (.91 + .019208) / 1.038416 = .894827, half = 1.96/1.038416 * sqrt(.000819 + .00009604) = .057097.
        (91, 100, (0.83773, 0.95192)),
        # 1/2: centre .5, half = 1.96/2.9208 * sqrt(.125 + .2401) = .671049 * .604235 = .405471.
        (1, 2, (0.09453, 0.90547)),
    ],
)
def test_wilson_interval_matches_hand_computed_values(k, n, expected):
    lo, hi = wilson_interval(k, n, z=1.96)
    assert lo == pytest.approx(expected[0], abs=2e-5)
    assert hi == pytest.approx(expected[1], abs=2e-5)
    assert (lo, hi) == pytest.approx(hand_wilson(k, n, 1.96), abs=1e-12)


def test_wilson_default_is_95_percent_and_contains_the_rate():
    lo, hi = wilson_interval(30, 98)
    assert (lo, hi) == pytest.approx(hand_wilson(30, 98, 1.959963984540054), abs=1e-12)
    assert lo < 30 / 98 < hi
    # A wider z gives a wider interval.
    lo99, hi99 = wilson_interval(30, 98, z=2.5758)
    assert lo99 < lo and hi99 > hi


def test_wilson_edge_cases():
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    with pytest.raises(ValueError):
        wilson_interval(-1, 2)


def test_rate_and_describe():
    assert rate([True, False, True, True]) == 0.75
    assert math.isnan(rate([]))
    d = describe([1.0, 2.0, 4.0, 9.0])
    assert d["mean"] == 4.0
    assert d["median"] == 3.0
    assert d["std"] == pytest.approx(math.sqrt((9 + 4 + 0 + 25) / 4))
    assert describe([5.0])["median"] == 5.0 and describe([5.0])["std"] == 0.0
    assert all(math.isnan(v) for v in describe([]).values())


# ---------------------------------------------------------------------- over seeds: hand-worked values
def test_seed_spread_is_the_sample_std_with_a_t_interval():
    from catbench.bench.stats import seed_spread

    # 0.20, 0.30, 0.25: mean 0.25, deviations -0.05, 0.05, 0 -> sample var 0.005 / 2 = 0.0025, sd 0.05
    # (population sd would be 0.0408). t(0.975, 2) = 4.302653; half = 4.302653 * 0.05 / sqrt(3) = 0.124207.
    s = seed_spread([0.20, 0.30, 0.25])
    assert s["mean"] == pytest.approx(0.25) and s["std"] == pytest.approx(0.05) and s["ddof"] == 1
    assert s["ci95"] == pytest.approx([0.25 - 0.124207, 0.25 + 0.124207], abs=1e-6)
    one = seed_spread([0.4])
    assert one["mean"] == 0.4 and math.isnan(one["std"]) and all(math.isnan(x) for x in one["ci95"])


def test_iqm_drops_the_outer_quarters():
    from catbench.bench.stats import iqm

    assert iqm([1.0, 2.0, 3.0, 4.0, 100.0]) == pytest.approx(3.0)  # 5 runs: trims one at each end
    assert iqm([1.0, 2.0, 3.0, 4.0]) == pytest.approx(2.5)  # 4 runs: the middle two


def test_holm_by_hand():
    from catbench.bench.stats import holm

    # sorted 0.01, 0.03, 0.04 -> 3 * 0.01 = 0.03, 2 * 0.03 = 0.06, max(0.06, 1 * 0.04) = 0.06; input order kept.
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


def test_exact_sign_flip_counts_patterns():
    from catbench.bench.stats import exact_sign_flip_p

    # Differences 1, 2, 3 (mean 2): of the 8 sign patterns only +++ and --- reach |mean| >= 2.
    assert exact_sign_flip_p([1.0, 2.0, 3.0]) == pytest.approx(2 / 8)
    assert exact_sign_flip_p([1.0] * 5) == pytest.approx(2 / 32)  # five seeds can never go below 0.0625
    assert exact_sign_flip_p([1.0, -1.0]) == pytest.approx(1.0)


def test_paired_contrast_of_a_constant_shift_is_exact_and_significant():
    from catbench.bench.stats import paired_contrast

    rng = np.random.default_rng(0)
    b = (rng.random((4, 30)) < 0.4).astype(float)
    a = b - 0.1
    c = paired_contrast(a, b, np.random.default_rng(1), reps=500)
    assert c["difference"] == pytest.approx(-0.1) and c["ci95"] == pytest.approx([-0.1, -0.1])
    assert c["p_value"] == 0.0 and c["p_sign_flip_seeds"] == pytest.approx(2 / 16)
    assert c["per_seed"] == pytest.approx([-0.1] * 4)
    assert c["relative_change"] == pytest.approx(-0.1 / b.mean()) and c["n_pairs"] == 120


def test_paired_contrast_of_identical_pipelines_finds_nothing_and_drops_missing_pairs():
    from catbench.bench.stats import paired_contrast

    rng = np.random.default_rng(2)
    a = (rng.random((3, 40)) < 0.5).astype(float)
    b = a.copy()
    b[0, 0] = np.nan  # one side lacks this scene on seed 0: the pair is dropped
    c = paired_contrast(a, b, np.random.default_rng(3), reps=300)
    assert c["difference"] == 0.0 and c["p_value"] == 1.0 and c["p_sign_flip_scenes"] == 1.0
    assert c["n_pairs"] == 119


def test_stratified_bootstrap_resamples_seeds_within_scenes():
    from catbench.bench.stats import stratified_bootstrap_ci

    # Every seed scores the same on each scene: resampling seeds changes nothing, the interval is the mean itself.
    same = np.tile(np.array([[0.0, 1.0, 1.0, 0.0]]), (3, 1))
    assert stratified_bootstrap_ci(same, np.random.default_rng(0), reps=200) == pytest.approx([0.5, 0.5])
    # Seeds 0.2 and 0.8 everywhere: a resample's mean is a mean of 2 draws per scene, inside [0.2, 0.8].
    two = np.array([[0.2] * 5, [0.8] * 5])
    lo, hi = stratified_bootstrap_ci(two, np.random.default_rng(0), reps=500)
    assert 0.2 <= lo < 0.5 < hi <= 0.8
    assert all(math.isnan(x) for x in stratified_bootstrap_ci(two[:1], np.random.default_rng(0)))


def test_crossed_random_effects_by_hand():
    from catbench.bench.stats import crossed_random_effects

    # mu 3.5; seed means 2, 5; scene means 2, 3, 5.5: MS_seed 13.5, MS_scene 6.5, residuals +-0.5, +-1: MS_res 1.5.
    d = np.array([[1.0, 2.0, 3.0], [3.0, 4.0, 8.0]])
    r = crossed_random_effects(d)
    assert r["difference"] == pytest.approx(3.5)
    assert r["components"] == pytest.approx({"seed": 4.0, "scene": 2.5, "residual": 1.5})
    assert r["se"] == pytest.approx(math.sqrt(18.5 / 6))
    assert r["df"] == pytest.approx(18.5**2 / (13.5**2 + 6.5**2 / 2 + 1.5**2 / 2))
    half = scipy_stats.t.ppf(0.975, r["df"]) * r["se"]
    assert r["ci95"] == pytest.approx([3.5 - half, 3.5 + half])
    # A scene missing on one seed is dropped from the model (a full matrix), not imputed.
    gap = np.column_stack([d, [np.nan, 9.0]])
    assert crossed_random_effects(gap)["difference"] == pytest.approx(3.5)
    assert crossed_random_effects(gap)["n_scenes"] == 3
    # No seed and no scene effect (both mean squares 0 < MS_res 4): both pooled, the cells iid: var 4/3, df 3.
    flat = crossed_random_effects(np.array([[1.0, 3.0], [3.0, 1.0]]))
    assert flat["components"] == pytest.approx({"seed": 0.0, "scene": 0.0, "residual": 4.0})
    assert flat["se"] == pytest.approx(math.sqrt(4 / 3 / 4)) and flat["df"] == 3


def test_seeds_needed_by_hand():
    from catbench.bench.stats import seeds_needed

    # Cell SD 1, no seed or scene share, 100 scenes: SE = 1 / sqrt(100 n); 80 % power at 0.05 needs
    # n >= (2.8016 / (0.1 * 10))^2 = 7.85, so 8 seeds; a scene share too large for any n gives -1.
    assert seeds_needed({"seed": 0.0, "scene": 0.0, "residual": 1.0}, 100, 0.1) == 8
    assert seeds_needed({"seed": 0.0, "scene": 1.0, "residual": 1.0}, 100, 0.1) == -1
