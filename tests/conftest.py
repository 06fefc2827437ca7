"""Test options: `--runslow` runs the `slow` tests; `x64` tests run only under JAX_ENABLE_X64=1."""

import os

import jax
import pytest

# Tests compile from scratch (hermetic); test_cli checks the cache explicitly.
os.environ.setdefault("JAXPPO_COMPILE_CACHE", "0")


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="run slow tests")


def pytest_collection_modifyitems(config, items):
    x64 = bool(jax.config.jax_enable_x64)
    skip_slow = pytest.mark.skip(reason="slow: run with --runslow")
    skip_x64 = pytest.mark.skip(reason="x64: run with JAX_ENABLE_X64=1")
    for item in items:
        if "slow" in item.keywords and not config.getoption("--runslow"):
            item.add_marker(skip_slow)
        if "x64" in item.keywords and not x64:
            item.add_marker(skip_x64)
