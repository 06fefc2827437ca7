"""A `jax.distributed` job's failures as one line, through the real command: a malformed
coordinator, no cluster to join, a process that never comes (a bounded, stated wait)."""

import os
import socket
import subprocess
import sys
import time

import pytest

TINY = ["--total-steps", "4096", "--num-envs", "4", "--num-steps", "64", "--minibatch-size", "64",
        "--hidden-sizes", "8", "--no-progress"]  # fmt: skip


def jaxppo(*args, timeout=120):
    env = dict(os.environ)
    for name in ("SLURM_JOB_ID", "SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"):  # no cluster here
        env.pop(name, None)
    return subprocess.run(
        [sys.executable, "-m", "jaxppo", "train", *TINY, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def one_line(proc, status):
    assert proc.returncode == status, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr[-2000:]
    return lines[0]


@pytest.mark.parametrize("address", ["nonsense", "127.0.0.1:abc", "127.0.0.1:0", ":1234"])
def test_a_malformed_coordinator_is_one_line(tmp_path, address):
    proc = jaxppo("--out", tmp_path / "run", "--coordinator", address, "--num-processes", "2",
                  "--process-id", "0")  # fmt: skip
    assert "HOST:PORT" in one_line(proc, 2)
    assert not (tmp_path / "run").exists()


def test_distributed_without_a_cluster_is_one_line(tmp_path):
    line = one_line(jaxppo("--out", tmp_path / "run", "--distributed"), 1)
    assert "could not join the jax.distributed job" in line


def test_a_process_that_never_joins_is_a_bounded_wait(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    proc = jaxppo("--out", tmp_path / "run", "--coordinator", f"127.0.0.1:{port}",
                  "--num-processes", "2", "--process-id", "0", "--join-timeout", "3")  # fmt: skip
    line = one_line(proc, 1)
    assert "within 3 s" in line and f"127.0.0.1:{port}" in line
    assert time.monotonic() - start < 60  # JAX's own default would wait 300 s


def test_processes_started_with_different_flags_all_refuse(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ)
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jaxppo",
                "train",
                *TINY,
                "--num-seeds",
                "2",
                "--out",
                str(tmp_path / "job"),
                "--lr",
                lr,
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
                "--join-timeout",
                "60",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for i, lr in ((0, "0.002"), (1, "0.05"))
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 2, err[-2000:]
        assert "Traceback" not in err and "started with different settings" in err, err[-2000:]
    assert not (tmp_path / "job" / "config.json").exists()  # nothing trained, nothing written
