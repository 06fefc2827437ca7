"""Statistics across seeds: the intervals every report of several agents shows.

One place, so that `train`'s summary, `eval`'s spread and a sweep's table give the same
aggregate, printed the same way (`describe_iqm`): the interquartile mean with a percentile-
bootstrap interval (the robust pair `rliable` recommends for a handful of seeds; with fewer
than four values the IQM trims nothing and is their mean). Curves show a percentile-bootstrap
band of the mean per update (unlike a t-band, it never leaves the range the seeds span).
`mean_interval`, a Student-t interval of the mean, is kept for comparisons of two samples.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
BAND_RESAMPLES = 1000
_BAND_BLOCK = 4_000_000  # elements of one block of resampled values (32 MB)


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
    bootstrap is seeded, so a report is reproducible. scipy (a second's import) is imported
    only for two or more values: one agent's run, the default, needs none of it.
    """
    values = _finite(values)
    if not values.size:
        return math.nan, math.nan, math.nan
    if values.size == 1:
        return float(values[0]), float(values[0]), float(values[0])
    from scipy import stats

    iqm = float(stats.trim_mean(values, 0.25))
    if np.all(values == values[0]):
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


def describe_iqm(
    iqm: float, low: float, high: float, count: int, what: str = "seeds", digits: int = 1
) -> str:
    """`IQM -150.2 [95% bootstrap CI -160.0, -140.0] over 4 seeds` (`iqm_interval`'s triple
    over `count` values of `what`); `-150.2 (1 seed)` for one value, which has no spread."""
    if count < 2:
        return f"{iqm:.{digits}f} (1 {what.removesuffix('s')})"
    return (
        f"IQM {iqm:.{digits}f} [95% bootstrap CI {low:.{digits}f}, {high:.{digits}f}] "
        f"over {count} {what}"
    )


def mean_band(values, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column of `values [S, U]` (seeds x updates): the mean over the finite values and a
    seeded percentile-bootstrap interval of it, `(mean, low, high)` each `[U]`.

    A bootstrap mean is a mean of the column's own values, so the band stays within their
    range (a t-band of 2 seeds reaches far past both). Fewer than two finite values: the
    band is the mean itself (NaN for none).
    """
    values = np.atleast_2d(np.asarray(values, float))
    seeds, updates = values.shape
    count = np.isfinite(values).sum(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: no episode ended
        mean = np.nanmean(values, axis=0)
        if seeds < 2:
            return mean, mean.copy(), mean.copy()
        picks = np.random.default_rng(0).integers(0, seeds, size=(BAND_RESAMPLES, seeds))
        tail = (1 - confidence) / 2
        low, high = np.empty(updates), np.empty(updates)
        block = max(1, _BAND_BLOCK // (BAND_RESAMPLES * seeds))
        for start in range(0, updates, block):
            cols = slice(start, start + block)
            boot = np.nanmean(values[:, cols][picks], axis=1)  # [B, block]
            low[cols], high[cols] = np.nanquantile(boot, [tail, 1 - tail], axis=0)
    thin = count < 2
    low[thin], high[thin] = mean[thin], mean[thin]
    return mean, low, high
