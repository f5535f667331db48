"""Paired bootstrap differences: analytic limits, coverage of a known mean, NaN handling, errors."""

import numpy as np
import pytest

from hoikit.metrics import paired_difference


def test_constant_difference_has_a_zero_width_interval():
    a = np.arange(10.0)
    r = paired_difference(a + 2.5, a)
    assert r.mean == pytest.approx(2.5) and r.lo == pytest.approx(2.5) and r.hi == pytest.approx(2.5)
    assert r.significant and r.n == 10 and str(r) == "**+2.50** [+2.50, +2.50]"


def test_interval_matches_the_normal_approximation_and_is_deterministic():
    rng = np.random.default_rng(1)
    d = rng.normal(0.3, 2.0, 2000)
    r = paired_difference(d, np.zeros_like(d), resamples=4000)
    se = d.std(ddof=1) / np.sqrt(len(d))
    assert r.mean == pytest.approx(d.mean())
    assert r.lo == pytest.approx(d.mean() - 1.96 * se, abs=0.25 * se)
    assert r.hi == pytest.approx(d.mean() + 1.96 * se, abs=0.25 * se)
    assert paired_difference(d, np.zeros_like(d), resamples=4000) == r


def test_coverage_of_a_known_mean():
    """Over 200 draws of 60 pairs with true mean difference 1, the 90 % interval holds 1 about 90 % of the time."""
    rng = np.random.default_rng(2)
    hits = 0
    for k in range(200):
        x = rng.normal(1.0, 3.0, 60)
        r = paired_difference(x, np.zeros(60), level=0.9, resamples=1000, seed=k)
        hits += r.lo <= 1.0 <= r.hi
    assert 0.82 <= hits / 200 <= 0.96


def test_non_finite_pairs_are_left_out_and_bad_input_is_named():
    r = paired_difference([1.0, np.nan, 3.0, 5.0], [0.0, 0.0, np.inf, 1.0])
    assert r.n == 2 and r.mean == pytest.approx(2.5)
    with pytest.raises(ValueError, match="same length"):
        paired_difference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="at least 2 pairs"):
        paired_difference([1.0, np.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match="level"):
        paired_difference([1.0, 2.0], [0.0, 0.0], level=95)
