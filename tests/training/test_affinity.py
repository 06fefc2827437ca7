"""Numerics independent of CPU affinity: a seed trains to the same bits whatever cores its
process may use, alone or among processes, and across a resume under other cores.

The config has a 4096-sample minibatch: its weight gradients are contractions large enough
for XLA:CPU to split over its thread pool, which changed their sums with the core count.
Every run is a real `jaxppo` process (the pinning happens in the command line).
"""

import csv
import os
import signal

import numpy as np
import pytest

from jaxppo.analysis.policy import load_run
from tests.launch import NO_CACHE, jaxppo

CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(len(CORES) < 2, reason="needs a process allowed 2+ cores"),
]

WIDE = [
    "--preset", "fast", "--num-envs", "64", "--num-steps", "64", "--minibatch-size", "4096",
    "--hidden-sizes", "64,64", "--num-epochs", "1", "--total-steps", "16384", "--no-progress",
]  # fmt: skip


def _jaxppo(*args, cores=None, kill_at=None):
    """`jaxppo ARGS` allowed `cores` (default: every core of this one), compiled afresh: a
    program cached by another process would not show this process's numerics."""
    return jaxppo(*args, cores=cores, kill_at=kill_at, env=NO_CACHE)


def _rows(run, seed=0):
    with (run / "metrics.csv").open() as f:
        return [
            {k: v for k, v in r.items() if k != "wall_s"}
            for r in csv.DictReader(f)
            if int(r["seed"]) == seed
        ]


def _same_seed(run, reference, seed=0):
    index = load_run(run).spec.seeds.index(seed)
    np.testing.assert_array_equal(
        load_run(run).state.params[index], load_run(reference).state.params[0]
    )
    assert _rows(run, seed) == _rows(reference)


@pytest.fixture(scope="module")
def every_core(tmp_path_factory):
    run = tmp_path_factory.mktemp("affinity") / "every-core"
    proc = _jaxppo("train", *WIDE, "--out", run)
    assert proc.returncode == 0, proc.stderr
    return run


def test_one_core_trains_the_same_bits_as_every_core(tmp_path, every_core):
    run = tmp_path / "one-core"
    proc = _jaxppo("train", *WIDE, "--out", run, cores={CORES[-1]})
    assert proc.returncode == 0, proc.stderr
    _same_seed(run, every_core)


def test_a_seed_among_processes_is_the_seed_alone(tmp_path, every_core):
    run = tmp_path / "processes"
    proc = _jaxppo("train", *WIDE, "--num-seeds", "2", "--processes", "2", "--out", run)
    assert proc.returncode == 0, proc.stderr
    _same_seed(run, every_core, seed=0)


def test_resume_under_other_cores_is_the_uninterrupted_run(tmp_path, every_core):
    run = tmp_path / "resumed"
    proc = _jaxppo("train", *WIDE, "--out", run, cores={CORES[0]}, kill_at="after-metrics:2")
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    proc = _jaxppo("train", "--resume", run)  # every core now
    assert proc.returncode == 0, proc.stderr
    _same_seed(run, every_core)


def test_every_thread_has_the_process_cores_once_the_backend_started():
    """The backend starts pinned (a one-thread compute pool), then every thread, those of
    XLA's compiler among them, gets all the cores back: compiling uses them all."""
    code = (
        "import os, jax; from jaxppo.system import threads; threads.start_backend(); "
        "jax.jit(lambda x: x + 1)(1); "
        "print(sorted({tuple(sorted(os.sched_getaffinity(int(t)))) "
        "for t in os.listdir('/proc/self/task')}))"
    )
    proc = jaxppo(code=code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str([tuple(CORES)])
