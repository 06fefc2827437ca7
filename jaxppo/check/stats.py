"""The check's statistics: Welch's test of two samples' means, with its constant-sample limit."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import stats


class Welch(NamedTuple):
    """Welch's t-test of two samples' means, with the interval of their difference."""

    statistic: float
    df: float
    pvalue: float
    low: float
    high: float


def welch(a: np.ndarray, b: np.ndarray, confidence: float) -> Welch:
    """scipy's Welch test, and its limit where both samples are constant (a discrete env's
    returns often are: every episode 500): equal constants agree (p = 1, interval [0, 0]),
    different ones do not (p = 0), where scipy would answer NaN."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        diff = float(a[0] - b[0])
        return Welch(
            0.0 if diff == 0 else math.copysign(math.inf, diff),
            math.nan,
            1.0 if diff == 0 else 0.0,
            diff,
            diff,
        )
    test = stats.ttest_ind(a, b, equal_var=False)
    ci = test.confidence_interval(confidence)
    return Welch(float(test.statistic), float(test.df), float(test.pvalue), ci.low, ci.high)
