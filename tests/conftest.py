"""Test options and the run's shared compile cache.

`--runslow` runs the `slow` tests; `x64` tests run only under JAX_ENABLE_X64=1.

One persistent compile cache serves the whole pytest run (every xdist worker and every
subprocess a test starts inherit it): a program one test compiled loads from disk in the
next test or process that builds it. It lives in a fresh temporary folder, removed when the
run ends, so a run is hermetic: nothing compiled by an earlier run or by the user's own
`~/.cache/jaxppo` is loaded. Tests about compiling itself turn it off (`fresh_compiles`, or
`JAXPPO_COMPILE_CACHE=0` in a subprocess's environment). A caller's own
`JAXPPO_COMPILE_CACHE` (a folder, or 0) is kept.
"""

import os
import shutil
import signal
import tempfile

import jax
import pytest

_CREATED_CACHE: str | None = None
if "JAXPPO_COMPILE_CACHE" not in os.environ:
    _CREATED_CACHE = tempfile.mkdtemp(prefix="jaxppo-tests-xla-")
    os.environ["JAXPPO_COMPILE_CACHE"] = _CREATED_CACHE


# A pytest started as a background job of a non-interactive shell inherits SIGINT ignored,
# and every jaxppo it starts would too (jaxppo keeps an inherited SIG_IGN): the tests that
# interrupt a run with SIGINT would then see it finish. The tests' processes take SIGINT.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_unconfigure(config):
    if _CREATED_CACHE is not None:  # the process that made it (xdist's controller)
        shutil.rmtree(_CREATED_CACHE, ignore_errors=True)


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


@pytest.fixture
def fresh_compiles(monkeypatch):
    """In this process, for the test: no persistent cache and no kept programs, so whatever
    the test builds is compiled for it."""
    from jaxppo.training import gymnasium_program, jax_program
    from jaxppo.training.program import KeptPrograms

    monkeypatch.setattr(jax_program, "KEPT", KeptPrograms())
    monkeypatch.setattr(gymnasium_program, "KEPT", KeptPrograms())
    from jax.experimental.compilation_cache import compilation_cache

    # JAX decides once per process whether it uses the cache; a reset makes it decide again.
    enabled = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    compilation_cache.reset_cache()
    yield
    jax.config.update("jax_enable_compilation_cache", enabled)
    compilation_cache.reset_cache()
