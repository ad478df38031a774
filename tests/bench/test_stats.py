"""Wilson score interval and summary figures against hand-computed values."""

from __future__ import annotations

import math

import pytest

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
