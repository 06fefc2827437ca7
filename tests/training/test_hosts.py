"""A `jax.distributed` job's failures as one line, through the real command: a malformed
coordinator, no cluster to join, a process that never comes (a bounded, stated wait)."""

import time

import pytest

from tests.helpers import TINY_RUN_FLAGS as TINY
from tests.launch import free_port, in_process_error, jaxppo, one_line_error, start


def train(*args, timeout=120):
    """`jaxppo train TINY ARGS` as a process (no cluster's variables: none is there)."""
    return jaxppo("train", *TINY, *args, timeout=timeout)


@pytest.mark.parametrize("address", ["nonsense", "127.0.0.1:abc", "127.0.0.1:0", ":1234"])
def test_a_malformed_coordinator_is_one_line(tmp_path, address, capsys, monkeypatch):
    for name in ("SLURM_JOB_ID", "SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"):
        monkeypatch.delenv(name, raising=False)
    line = in_process_error(capsys, "train", *TINY, "--out", tmp_path / "run", "--coordinator",
                            address, "--num-processes", "2", "--process-id", "0")  # fmt: skip
    assert "HOST:PORT" in line
    assert not (tmp_path / "run").exists()


@pytest.mark.integration
def test_distributed_without_a_cluster_is_one_line(tmp_path):
    line = one_line_error(train("--out", tmp_path / "run", "--distributed"), 1)
    assert "could not join the jax.distributed job" in line


@pytest.mark.integration
def test_a_process_that_never_joins_is_a_bounded_wait(tmp_path):
    port = free_port()
    began = time.monotonic()
    proc = train("--out", tmp_path / "run", "--coordinator", f"127.0.0.1:{port}",
                 "--num-processes", "2", "--process-id", "0", "--join-timeout", "3")  # fmt: skip
    line = one_line_error(proc, 1)
    assert "within 3 s" in line and f"127.0.0.1:{port}" in line
    assert time.monotonic() - began < 60  # JAX's own default would wait 300 s


@pytest.mark.integration
def test_processes_started_with_different_flags_all_refuse(tmp_path):
    port = free_port()
    procs = [
        start(
            "train",
            *TINY,
            "--num-seeds",
            "2",
            "--out",
            tmp_path / "job",
            "--lr",
            lr,
            "--coordinator",
            f"127.0.0.1:{port}",
            "--num-processes",
            "2",
            "--process-id",
            i,
            "--join-timeout",
            "60",
        )  # fmt: skip
        for i, lr in ((0, "0.002"), (1, "0.05"))
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 2, err[-2000:]
        assert "Traceback" not in err and "started with different settings" in err, err[-2000:]
    assert not (tmp_path / "job" / "config.json").exists()  # nothing trained, nothing written


def test_a_stale_host_guard_variable_is_ignored(monkeypatch):
    # A variable left set in a shell must never make a run think it is a watched child
    # (whose parent's death would end it).
    import os

    from jaxppo.training import host_guard

    monkeypatch.setenv(host_guard.CHILD_ENV, "1")
    assert host_guard.is_child() == (os.getppid() == 1)
    monkeypatch.setenv(host_guard.CHILD_ENV, str(os.getppid()))
    assert host_guard.is_child()
