"""IQM and the stratified bootstrap (rliable's definitions, implemented in hexpipe.doe.robust)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from hexpipe.doe import robust


def test_iqm_equals_scipy_trim_mean():
    rng = np.random.default_rng(0)
    for n in range(1, 24):
        x = rng.standard_cauchy(n)
        assert robust.iqm(x) == pytest.approx(stats.trim_mean(x, 0.25))


def test_iqm_of_ten_is_the_mean_of_the_middle_six():
    x = [-9000, -5000, 1, 2, 3, 4, 5, 6, 800, 900]
    assert robust.iqm(x) == pytest.approx(3.5)
    assert robust.iqm(np.array([x, x[::-1]]), axis=1) == pytest.approx([3.5, 3.5])


def test_iqm_of_empty_sample_is_an_error():
    with pytest.raises(ValueError, match="empty"):
        robust.iqm([])


def test_stratified_bootstrap_keeps_each_stratum_size():
    zeros, ones = np.zeros(3), np.ones(7)
    strat = robust.stratified_bootstrap([zeros, ones], np.mean, reps=500, rng=1)
    assert strat.shape == (500,) and np.allclose(strat, 0.7)  # always 3 zeros and 7 ones
    plain = robust.stratified_bootstrap([np.r_[zeros, ones]], np.mean, reps=500, rng=1)
    assert plain.std() > 0.1  # an unstratified resample mixes the groups


def test_bootstrap_is_reproducible_per_seed():
    x = [np.arange(10.0)]
    a = robust.stratified_bootstrap(x, reps=200, rng=7)
    assert np.array_equal(a, robust.stratified_bootstrap(x, reps=200, rng=7))
    assert not np.array_equal(a, robust.stratified_bootstrap(x, reps=200, rng=8))


def test_percentile_interval_is_the_quantiles():
    boot = np.arange(1001.0)
    assert robust.percentile_interval(boot, 0.95) == pytest.approx((25.0, 975.0))


def test_iqm_interval_covers_the_population_iqm():
    """Exp(1): population IQM = 2[(a+1)e^-a - (b+1)e^-b], a = ln(4/3), b = ln 4 (the quartiles)."""
    a, b = math.log(4 / 3), math.log(4)
    truth = 2 * ((a + 1) * math.exp(-a) - (b + 1) * math.exp(-b))
    rng = np.random.default_rng(3)
    hits = []
    for _ in range(300):
        est = robust.iqm_interval([rng.exponential(size=60)], reps=800, confidence=0.95, rng=rng)
        hits.append(est.lower <= truth <= est.upper)
        assert est.lower <= est.estimate <= est.upper and est.variance > 0
    assert 0.89 <= np.mean(hits) <= 0.99


def test_constant_data_give_a_zero_width_interval():
    est = robust.iqm_interval([np.full(10, -500.0)], reps=100, rng=0)
    assert (est.estimate, est.lower, est.upper, est.variance) == (-500.0, -500.0, -500.0, 0.0)


def test_empty_stratum_is_refused():
    with pytest.raises(ValueError, match="at least one value"):
        robust.stratified_bootstrap([np.ones(3), []])


def test_widened_interval_holds_95_percent_at_ten_replicants_where_the_plain_one_misses():
    """Issue 26: the per-run IQM interval at the thesis's 10 replicants. The plain percentile bootstrap of
    10 values covers about 93 % at 95 %; widened by √(n/(n − 1)) it covers 94.7 % (benchmark, 4 000
    samples). 1 500 normal samples here: Monte-Carlo SE 0.56 %."""
    rng = np.random.default_rng(11)
    plain, wide = [], []
    for _ in range(1500):
        boot = robust.stratified_bootstrap([rng.standard_normal(10)], reps=400, rng=rng)
        lo, hi = robust.percentile_interval(boot, 0.95)
        wlo, whi = robust.percentile_interval(robust.widen(boot, 10), 0.95)
        plain.append(lo <= 0 <= hi)
        wide.append(wlo <= 0 <= whi)
        assert wlo <= lo and hi <= whi
    assert 0.935 <= np.mean(wide) <= 0.965
    assert np.mean(plain) < np.mean(wide) - 0.005


def test_widen_rescales_about_the_mean_and_leaves_one_value_alone():
    boot = np.array([1.0, 2.0, 3.0])
    assert robust.widen(boot, 5) == pytest.approx(2.0 + (boot - 2.0) * math.sqrt(5 / 4))
    assert np.array_equal(robust.widen(boot, 1), boot)
    est = robust.iqm_interval([np.arange(10.0)], reps=300, rng=1, widened=True)
    plain = robust.iqm_interval([np.arange(10.0)], reps=300, rng=1)
    assert est.lower < plain.lower and plain.upper < est.upper and est.variance == plain.variance
