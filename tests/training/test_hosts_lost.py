"""A running `jax.distributed` job whose processes come and go, through the real command:
a port in use, a process killed, a process started again. Each ends in one bounded line,
never JAX's C++ stack (`training.host_guard`)."""

import signal
import socket
import subprocess
import time

import pytest

from tests.launch import free_port, one_line_error, start

pytestmark = pytest.mark.integration

# Long enough to be mid-run when a process is killed (2 seeds, one per process).
FLAGS = ["--preset", "article", "--total-steps", "153600", "--num-envs", "8", "--num-steps",
         "32", "--minibatch-size", "64", "--num-epochs", "8", "--hidden-sizes", "64,64",
         "--num-seeds", "2", "--no-progress"]  # fmt: skip


def join(out, port, index, *extra) -> subprocess.Popen:
    """Starts process `index` of a 2-process job on the coordinator at `port`."""
    return start("train", *FLAGS, "--out", out, "--coordinator", f"127.0.0.1:{port}",
                 "--num-processes", "2", "--process-id", index, *extra)  # fmt: skip


def wait_joined(out, procs, limit_s=180) -> None:
    """Until process 1 has joined the job and begun its share (its shard folder exists)."""
    deadline = time.monotonic() + limit_s
    while not (out / "shards" / "1" / "config.json").exists():
        for p in procs:
            assert p.poll() is None, p.communicate()[1][-2000:]
        assert time.monotonic() < deadline, "the job did not form"
        time.sleep(0.2)


def finish(p: subprocess.Popen, timeout: float = 120) -> subprocess.CompletedProcess:
    out, err = p.communicate(timeout=timeout)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def stop(*procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        if p.returncode is None or not p.stderr.closed:
            p.communicate()


def test_a_port_in_use_is_refused_in_one_line(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        p0 = finish(join(tmp_path / "run", port, 0, "--join-timeout", "30"))
    line = one_line_error(p0, 1)
    assert f"port {port}" in line and "in use" in line, line
    assert not (tmp_path / "run").exists()


def test_a_second_job_on_a_running_jobs_port_leaves_it_running(tmp_path):
    port = free_port()
    first = [join(tmp_path / "a", port, k, "--join-timeout", "120") for k in (0, 1)]
    try:
        wait_joined(tmp_path / "a", first)
        second = finish(join(tmp_path / "b", port, 0, "--join-timeout", "30"))
        assert f"port {port}" in one_line_error(second, 1)
        time.sleep(2)
        assert all(p.poll() is None for p in first)  # the first job trains on
    finally:
        stop(*first)


def test_a_killed_process_ends_the_job_in_one_bounded_line(tmp_path):
    port = free_port()
    job = [join(tmp_path / "run", port, k, "--heartbeat-timeout", "3") for k in (0, 1)]
    try:
        wait_joined(tmp_path / "run", job)
        job[1].send_signal(signal.SIGKILL)  # its training child dies with it
        killed = time.monotonic()
        first = finish(job[0])
        waited = time.monotonic() - killed
    finally:
        stop(*job)
    line = one_line_error(first, 1)  # one line: no C++ stack
    assert line.startswith("jaxppo: error: process 0 of 2"), line
    assert "lost process 1" in line and "no heartbeat for 3 s" in line, line
    assert waited < 40, waited  # JAX's default: 100 s, then a C++ abort


def test_a_restarted_process_ends_the_job_in_one_line(tmp_path):
    port = free_port()
    flags = ("--join-timeout", "20", "--heartbeat-timeout", "120")  # the restart comes first
    job = [join(tmp_path / "run", port, k, *flags) for k in (0, 1)]
    again = None
    try:
        wait_joined(tmp_path / "run", job)
        job[1].send_signal(signal.SIGKILL)
        job[1].communicate()
        again = join(tmp_path / "run", port, 1, *flags)
        first, restarted = finish(job[0]), finish(again)
    finally:
        stop(*job, *([again] if again else []))
    line = one_line_error(first, 1)
    assert "process 1 connected again while the job ran" in line, line
    line = one_line_error(restarted, 1)  # its coordinator is gone: a join that cannot complete
    assert "could not join" in line or "lost process 0" in line, line


def test_resume_with_cluster_flags_resumes_the_job_over_them(tmp_path):
    """`train --resume RUN --coordinator ...` on every process resumes the distributed run
    (process 0 reads its config.json and passes it on), not a local run in each process."""
    import csv

    run, port = tmp_path / "run", free_port()
    job = [join(run, port, k) for k in (0, 1)]
    try:
        deadline = time.monotonic() + 240
        saved = [run / "shards" / str(k) / "checkpoint.msgpack" for k in (0, 1)]
        while not all(p.exists() for p in saved):
            assert all(p.poll() is None for p in job) and time.monotonic() < deadline
            time.sleep(0.2)
    finally:
        stop(*job)  # both killed mid-run: only the shards' checkpoints are kept
    assert not (run / "checkpoint.msgpack").exists()
    port = free_port()
    resumed = [
        start(
            "train",
            "--resume",
            run,
            "--no-progress",
            "--coordinator",
            f"127.0.0.1:{port}",
            "--num-processes",
            "2",
            "--process-id",
            k,
        )  # fmt: skip
        for k in (0, 1)
    ]
    try:
        done = [finish(p, timeout=600) for p in resumed]
    finally:
        stop(*resumed)
    assert [d.returncode for d in done] == [0, 0], [d.stderr[-1500:] for d in done]
    assert "2 agents" in done[0].stdout and not done[1].stdout  # process 0 wrote the run
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * (153600 // 256)  # every update of both seeds, once
