"""Statistics across seeds: the intervals every report of several agents shows.

One place, so that `train`'s summary, `eval`'s spread and a sweep's table agree: a Student-t
interval of the mean, and the interquartile mean with a percentile-bootstrap interval (the
robust pair `rliable` recommends for a handful of seeds).
"""

from __future__ import annotations

import math

import numpy as np

BOOTSTRAP_RESAMPLES = 2000


def _finite(values) -> np.ndarray:
    values = np.asarray(values, float)
    return values[np.isfinite(values)]


def mean_interval(values, confidence: float = 0.95) -> tuple[float, float] | None:
    """Student-t interval of the mean of `values` (None with fewer than two finite values)."""
    values = _finite(values)
    if values.size < 2:
        return None
    from scipy import stats

    low, high = stats.t.interval(
        confidence, values.size - 1, loc=values.mean(), scale=stats.sem(values)
    )
    if not np.isfinite(low):  # identical values: a zero-width interval
        low = high = float(values.mean())
    return float(low), float(high)


def iqm_interval(values, confidence: float = 0.95) -> tuple[float, float, float]:
    """`(interquartile mean, low, high)`: the IQM and its percentile-bootstrap interval.

    NaN for no finite value; a zero-width interval for one value or identical ones. The
    bootstrap is seeded, so a report is reproducible.
    """
    from scipy import stats

    values = _finite(values)
    if not values.size:
        return math.nan, math.nan, math.nan
    iqm = float(stats.trim_mean(values, 0.25))
    if values.size < 2 or np.all(values == values[0]):
        return iqm, iqm, iqm
    boot = stats.bootstrap(
        (values,),
        lambda x, axis: stats.trim_mean(x, 0.25, axis=axis),
        confidence_level=confidence,
        n_resamples=BOOTSTRAP_RESAMPLES,
        method="percentile",
        random_state=np.random.default_rng(0),
    )
    return iqm, float(boot.confidence_interval.low), float(boot.confidence_interval.high)
