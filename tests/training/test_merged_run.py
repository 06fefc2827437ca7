"""What a multi-process run's folder shows once merged: TensorBoard series per agent under
the run's own `tb/` (as one process writes them), and one clock for every shard's rows."""

import csv
import json
import time

import pytest

from jaxppo.store.run_folder import RunFolder
from jaxppo.store.shards import shard_folder
from jaxppo.training.clock import RunClock
from tests.helpers import copy_run
from tests.launch import jaxppo

RETURN_TAG = "charts/episodic_return"


def _scalars(logdir):
    from tensorboard.backend.event_processing import event_accumulator

    acc = event_accumulator.EventAccumulator(str(logdir))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _layout(run):
    return sorted(str(p.relative_to(run / "tb")) for p in (run / "tb").rglob("*") if p.is_dir())


@pytest.fixture
def runs(multi_seed_run, multi_process_run):
    """The same two seeds trained in one process and over two."""
    return multi_seed_run, multi_process_run


@pytest.mark.integration
def test_merged_run_has_one_tensorboard_series_per_seed(runs):
    one, two = runs
    assert _layout(two) == _layout(one) == ["seed-0", "seed-1"]
    for seed in (0, 1):
        mine, theirs = _scalars(two / "tb" / f"seed-{seed}"), _scalars(one / "tb" / f"seed-{seed}")
        assert set(mine) == set(theirs)
        for tag in mine:
            assert [s for s, _ in mine[tag]] == [s for s, _ in theirs[tag]], tag
            if tag != "charts/SPS":  # the seeds train bit-identically; only time differs
                assert mine[tag] == theirs[tag], tag


@pytest.mark.integration
def test_merging_again_after_a_resume_does_not_duplicate_events(runs, tmp_path):
    two = copy_run(runs[1], tmp_path / "two")
    before = _scalars(two / "tb" / "seed-1")
    proc = jaxppo("train", "--resume", two, "--no-progress")  # nothing left: merges again
    assert proc.returncode == 0, proc.stderr
    after = _scalars(two / "tb" / "seed-1")
    assert {t: [s for s, _ in v] for t, v in after.items()} == {
        t: [s for s, _ in v] for t, v in before.items()
    }
    assert len([p for p in (two / "tb" / "seed-1").iterdir() if "tfevents" in p.name]) == 1


@pytest.mark.integration
def test_shards_share_the_run_clock(runs):
    """Process 1 starts only once process 0 has compiled: on the run's clock its first rows
    come after process 0's compile, and no row is later than the run's whole time."""
    _, two = runs
    with (two / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    summary = json.loads((two / "summary.json").read_text())
    first_compile = RunFolder(shard_folder(RunFolder(two), 0).path).read_summary()["compile_s"]
    walls = {s: [float(r["wall_s"]) for r in rows if r["seed"] == s] for s in ("0", "1")}
    assert walls["1"][0] >= first_compile
    assert max(walls["0"] + walls["1"]) <= summary["total_s"]
    assert walls["1"] == sorted(walls["1"])


def test_run_clock_counts_from_the_runs_start():
    clock = RunClock(offset=10.0, started=time.time() - 5.0)
    assert 15.0 <= clock.now() < 16.0
    assert RunClock.parse(clock.to_args()[1]) == clock
