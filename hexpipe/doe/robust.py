"""Interquartile mean (IQM) with stratified-bootstrap confidence intervals, as rliable computes them.

Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice", and their ``rliable``
library recommend the IQM over the mean (outlier-sensitive) and the median (high variance):

    IQM(x) = mean of x_(c+1) .. x_(n-c),   c = floor(n / 4),   x_(i) the sorted values,

which is ``scipy.stats.trim_mean(x, 0.25)`` and rliable's ``metrics.aggregate_iqm``. Its uncertainty is a
percentile bootstrap interval (rliable's default ``method='percentile'``): draw ``reps`` resamples, the
statistic of each, and take the (1-c)/2 and (1+c)/2 quantiles of those for confidence ``c``. The
bootstrap is *stratified*: every resample draws, independently within each stratum (rliable: each task),
as many values with replacement as that stratum holds, so each stratum keeps its weight. With one
stratum this is the ordinary bootstrap.

This module implements both (≈40 lines of numpy) rather than depending on rliable/arch; the tests check
the IQM against scipy and the stratification and coverage of the interval. The replicates' variance is
also returned: :mod:`hexpipe.doe.analysis` uses it as the known sampling variance of each run's IQM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np


def iqm(values, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean along ``axis``: drop floor(n/4) values from each end, average the rest."""
    x = np.sort(np.asarray(values, dtype=float), axis=axis)
    n = x.shape[axis]
    if n == 0:
        raise ValueError("IQM of an empty sample")
    cut = n // 4
    kept = np.take(x, np.arange(cut, n - cut), axis=axis)
    return kept.mean(axis=axis)


def stratified_bootstrap(
    strata: Sequence[Sequence[float]],
    statistic: Callable[..., np.ndarray] = iqm,
    reps: int = 2000,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """``reps`` bootstrap replicates of ``statistic`` over the pooled, stratum-wise resampled values.

    Each replicate draws ``len(s)`` values with replacement from every stratum ``s`` independently and
    applies ``statistic(pooled, axis=-1)`` to their concatenation. Returns an array of shape ``(reps,)``.
    """
    rng = np.random.default_rng(rng)
    arrays = [np.asarray(s, dtype=float) for s in strata]
    if not arrays or any(a.size == 0 for a in arrays):
        raise ValueError("every stratum needs at least one value")
    draws = [a[rng.integers(0, a.size, size=(reps, a.size))] for a in arrays]
    return np.asarray(statistic(np.concatenate(draws, axis=1), axis=-1), dtype=float)


def percentile_interval(replicates: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """The ((1-c)/2, (1+c)/2) quantiles of the bootstrap replicates (percentile method)."""
    lo, hi = np.quantile(replicates, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


def widen(replicates: np.ndarray, n: int) -> np.ndarray:
    """The replicates rescaled about their mean by √(n/(n − 1)), for a statistic of ``n`` values per stratum.

    Resampling n values with replacement spreads their mean by only (n − 1)/n of its variance, so a
    percentile interval of few values is too narrow (the narrowness bias Hesterberg describes: "What
    teachers should know about the bootstrap", The American Statistician 69(4), 2015). Rescaling the
    replicates by √(n/(n − 1)) undoes that variance bias. Measured for the IQM of n normal values at 95 %
    (``benchmarks/iqm_interval_coverage.py``, 4 000 samples, 2 000 resamples): n = 10: 94.7 % (plain
    percentile 93.8 %), n = 8: 94.8 % (93.4 %). Hesterberg's own remedy, the expanded percentile interval,
    which also swaps z for t_{n−1}, over-covers the IQM (97.1 % at n = 10) and is not used.
    """
    if n < 2:
        return np.asarray(replicates, dtype=float)
    boot = np.asarray(replicates, dtype=float)
    centre = boot.mean()
    return centre + (boot - centre) * math.sqrt(n / (n - 1))


@dataclass(frozen=True)
class IntervalEstimate:
    """A point estimate with its bootstrap confidence interval and the replicates' variance."""

    estimate: float
    lower: float
    upper: float
    confidence: float
    variance: float


def iqm_interval(
    strata: Sequence[Sequence[float]],
    reps: int = 2000,
    confidence: float = 0.95,
    rng: np.random.Generator | int | None = None,
    widened: bool = False,
) -> IntervalEstimate:
    """IQM of the pooled strata, its stratified-bootstrap percentile interval and bootstrap variance.

    ``widened``: take the interval from the replicates rescaled by :func:`widen` (n the smallest
    stratum's size), as hexpipe's per-run interval does; the variance is always the plain replicates'.
    """
    pooled = np.concatenate([np.asarray(s, dtype=float) for s in strata])
    boot = stratified_bootstrap(strata, iqm, reps, rng)
    spread = widen(boot, min(len(s) for s in strata)) if widened else boot
    lo, hi = percentile_interval(spread, confidence)
    return IntervalEstimate(float(iqm(pooled)), lo, hi, confidence, float(boot.var(ddof=1)))
