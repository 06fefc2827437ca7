"""`eval --json`'s one schema: several seeds and one seed (N = 1) read the same way."""

import json

import numpy as np
import pytest

from jaxppo.analysis.evaluate import EvalResult, SeedReport


def _report(*seed_returns):
    results = tuple(EvalResult(np.asarray(r, float), "jax") for r in seed_returns)
    return SeedReport("Pendulum-v1", "jax", False, tuple(range(len(results))), results)


def test_one_seed_and_several_share_one_schema():
    one = _report([-100.0, -120.0]).to_json()
    three = _report([-100.0, -120.0], [-200.0, -220.0], [-150.0, -150.0]).to_json()
    assert set(one) == set(three)
    assert [set(r) for r in one["per_seed"]] == [set(three["per_seed"][0])]
    assert set(one["across_seeds"]) == set(three["across_seeds"])
    assert one["episodes"] == three["episodes"] == 2
    assert one["per_seed"][0]["mean_return"] == one["across_seeds"]["mean"] == -110.0
    assert one["across_seeds"]["ci95"] is None and one["across_seeds"]["seeds"] == 1
    spread = three["across_seeds"]
    assert spread["mean"] == pytest.approx(-470 / 3) and spread["seeds"] == 3
    assert spread["ci95"][0] <= spread["iqm"] <= spread["ci95"][1]
    json.dumps(three)  # plain JSON
