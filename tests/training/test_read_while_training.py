"""A run over processes read while it trains, and after it is interrupted: `plot` draws its
shards' rows and `eval` evaluates each shard's latest checkpoint, read-only."""

import json
import signal
import subprocess
import time

import pytest

from tests.helpers import SEEDS_FLAGS, SLOW_SEEDS_FLAGS
from tests.launch import jaxppo, start

pytestmark = pytest.mark.integration


def _start_long_two_process_run(run) -> subprocess.Popen:
    """`jaxppo train` of 2 seeds over 2 processes, far from done when it is read."""
    longer = ["--total-steps", "1536000"]
    flags = [*SEEDS_FLAGS, *SLOW_SEEDS_FLAGS, *longer, "--num-seeds", "2", "--processes", "2"]
    return start("train", *flags, "--out", run)


def _read(run, tmp_path, name):
    """`plot` and `eval --episodes 2` of `run`; both must succeed without writing into it."""
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir() if p.is_file()}
    plot = jaxppo("plot", run, "--out", tmp_path / f"{name}.png")
    assert plot.returncode == 0, plot.stderr[-2000:]
    assert (tmp_path / f"{name}.csv").read_text().count("\n") > 1  # a header and some rows
    proc = jaxppo("eval", run, "--episodes", "2", "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert [s["seed"] for s in report["per_seed"]] == [0, 1]
    after = {p.name: p.stat().st_mtime_ns for p in run.iterdir() if p.is_file()}
    assert after == before  # read-only: the run folder's own files untouched, none added
    assert "checkpoint.msgpack" not in after  # what was read came from the shards
    return report


def test_plot_and_eval_read_a_run_over_processes_while_it_trains(tmp_path):
    run = tmp_path / "live"
    parent = _start_long_two_process_run(run)
    try:
        deadline = time.time() + 180
        shards = [run / "shards" / str(k) / "checkpoint.msgpack" for k in (0, 1)]
        while not all(p.exists() for p in shards) and time.time() < deadline:
            assert parent.poll() is None, parent.stderr.read()[-2000:]
            time.sleep(0.2)
        assert all(p.exists() for p in shards)
        _read(run, tmp_path, "live")
        assert parent.poll() is None  # still training: the reads happened mid-run
        parent.send_signal(signal.SIGINT)
        _, err = parent.communicate(timeout=120)
        assert parent.returncode == 130, err[-2000:]
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
    report = _read(run, tmp_path, "stopped")
    if "updates" in report:  # the shares stopped at different updates: eval says which
        assert len(report["updates"]) == 2
    text = jaxppo("eval", run, "--episodes", "2")
    assert text.returncode == 0 and "seed 1" in text.stdout, text.stderr[-2000:]
