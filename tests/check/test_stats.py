"""The check's statistics."""

import numpy as np

from jaxppo.check.stats import welch


def test_welch_handles_constant_samples():
    # A discrete env's returns are often constant (every CartPole episode 500): scipy's
    # answer is NaN there; equal constants agree, different ones do not.
    same = welch(np.full(5, 500.0), np.full(5, 500.0), 0.95)
    assert same.pvalue == 1.0 and same.low == same.high == 0.0
    apart = welch(np.full(5, 500.0), np.full(5, 499.0), 0.95)
    assert apart.pvalue == 0.0 and apart.low == apart.high == 1.0
    spread = welch(np.arange(5.0), np.arange(5.0) + 0.1, 0.95)
    assert 0.5 < spread.pvalue < 1.0 and spread.low < 0.0 < spread.high
