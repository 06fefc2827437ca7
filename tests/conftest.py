"""Test tiers and the run's shared compile cache.

Tiers, by marker: the default suite is every test not marked; `--runintegration` adds the
`integration` tests (real processes signalled, killed, run over processes or a
`jax.distributed` job, received folders), `--runslow` the `slow` ones (learning to a
threshold, the check, the bench rows); `x64` tests run only under JAX_ENABLE_X64=1. A tier
named in `-m` (`pytest -m integration`) runs too. A test left out says which flag runs it.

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


TIERS = ("integration", "slow")  # marker = option --run<marker>


def pytest_addoption(parser):
    for tier in TIERS:
        parser.addoption(
            f"--run{tier}", action="store_true", default=False, help=f"run the {tier} tests"
        )


def _tier_asked(config, tier: str) -> bool:
    return config.getoption(f"--run{tier}") or tier in (config.getoption("-m") or "")


def pytest_collection_modifyitems(config, items):
    x64 = bool(jax.config.jax_enable_x64)
    skip_x64 = pytest.mark.skip(reason="x64: run with JAX_ENABLE_X64=1")
    skips = {
        tier: pytest.mark.skip(reason=f"{tier}: run with --run{tier}")
        for tier in TIERS
        if not _tier_asked(config, tier)
    }
    for item in items:
        for tier, skip in skips.items():
            if tier in item.keywords:
                item.add_marker(skip)
        if "x64" in item.keywords and not x64:
            item.add_marker(skip_x64)


@pytest.fixture(autouse=True)
def _trusted_env_modules_restored():
    """What a test's commands trusted (`envs.env_modules`: an env module the command line
    named, or --trust-env-module) is forgotten after it, as after a process."""
    from jaxppo.envs.env_modules import TRUST_VARIABLE

    before = os.environ.get(TRUST_VARIABLE)
    yield
    if before is None:
        os.environ.pop(TRUST_VARIABLE, None)
    else:
        os.environ[TRUST_VARIABLE] = before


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


# --- finished runs, built once per test process and shared ---------------------------------
# Read-only: a test that damages one works on `helpers.copy_run(...)` of it. Each is trained by the
# command itself; the multi-process one in a real process, as only a process starts shares.


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """`jaxppo train` of `TINY_RUN`, one seed, to its end."""
    from jaxppo.cli import main
    from tests.helpers import TINY_RUN_FLAGS

    run = tmp_path_factory.mktemp("finished") / "run"
    assert main(["train", *TINY_RUN_FLAGS, "--out", str(run)]) == 0
    return run


@pytest.fixture(scope="session")
def multi_seed_run(tmp_path_factory):
    """`jaxppo train` of `TINY_RUN`, seeds 0 and 1 in one process."""
    from jaxppo.cli import main
    from tests.helpers import TINY_RUN_FLAGS

    run = tmp_path_factory.mktemp("seeds") / "run"
    argv = ["train", *TINY_RUN_FLAGS, "--num-seeds", "2", "--processes", "1", "--out", str(run)]
    assert main(argv) == 0
    return run


@pytest.fixture(scope="session")
def multi_process_run(tmp_path_factory):
    """`jaxppo train` of `TINY_RUN`, seeds 0 and 1 over two processes (merged at its end)."""
    from tests.helpers import TINY_RUN_FLAGS
    from tests.launch import jaxppo

    run = tmp_path_factory.mktemp("processes") / "run"
    proc = jaxppo("train", *TINY_RUN_FLAGS, "--num-seeds", "2", "--processes", "2", "--out", run)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return run


@pytest.fixture(scope="session")
def finished_sweep(tmp_path_factory):
    """`jaxppo sweep` of lr x ent_coef (2 x 2) with 2 seeds in one process:
    `(folder, what it printed on stdout)`."""
    import contextlib
    import io

    from jaxppo.cli import main
    from tests.helpers import SWEEP_FLAGS

    out = tmp_path_factory.mktemp("sweep") / "grid"
    argv = ["sweep", *SWEEP_FLAGS, "--lr", "1e-4,1e-3", "--ent-coef", "0,0.01",
            "--num-seeds", "2", "--processes", "1", "--out", str(out)]  # fmt: skip
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(argv) == 0
    return out, stdout.getvalue()
