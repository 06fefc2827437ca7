"""Many seeds: one compile, results independent of the layout, processes, hosts, eval spread."""

import csv
import dataclasses
import json
import os
import signal
import time

import numpy as np
import pytest

from jaxppo.analysis.policy import load_policy, load_run
from jaxppo.config import Config, HyperParams
from jaxppo.training.trainer import train
from tests.helpers import SEEDS_FLAGS as FLAGS
from tests.helpers import SLOW_SEEDS_FLAGS as SLOW
from tests.helpers import SMALL, copy_run, share_pid
from tests.launch import free_port, in_process_error, jaxppo, start

TINY = dataclasses.replace(SMALL, total_steps=8 * 256)  # 8 updates of 256 steps


def _rows(run, seed):
    with (run / "metrics.csv").open() as f:
        return [
            {k: v for k, v in r.items() if k != "wall_s"}
            for r in csv.DictReader(f)
            if int(r["seed"]) == seed
        ]


@pytest.fixture(scope="module")
def sixteen(tmp_path_factory):
    out = tmp_path_factory.mktemp("seeds") / "sixteen"
    return train(
        TINY, HyperParams(), seed=0, num_seeds=16, out_dir=out, processes=1, progress=False
    )


def test_seed_alone_equals_seed_among_sixteen(tmp_path, sixteen):
    # seed_layout="map" runs each seed as the same code whatever its company: bit-identical.
    alone = train(TINY, HyperParams(), seed=5, out_dir=tmp_path / "alone", progress=False)
    np.testing.assert_array_equal(alone.state.params[0], sixteen.state.params[5])
    assert _rows(tmp_path / "alone", 5) == _rows(sixteen.run_dir, 5)


def test_a_recurrent_seed_alone_against_the_same_seed_among_others(tmp_path):
    # The layout guarantee for a policy with memory, checked at the parameters' bits.
    config = dataclasses.replace(TINY, env="CartPole-v1", memory="gru")
    alone = train(config, HyperParams(), seed=1, out_dir=tmp_path / "alone", progress=False)
    three = train(config, HyperParams(), seed=0, num_seeds=3, out_dir=tmp_path / "three",
                  processes=1, progress=False)  # fmt: skip
    np.testing.assert_array_equal(alone.state.params[0], three.state.params[1])


def test_a_lone_seed_is_compiled_as_a_seed_among_others(tmp_path):
    # XLA simplifies an axis of one and, for some shapes, a lone seed's program then rounds
    # as a seed's among others does not: this config did, before a lone seed ran in a stack
    # of two.
    config = Config(env="StatelessCartPole-v1", total_steps=2 * 512, num_envs=16, num_steps=32,
                    minibatch_size=128, num_epochs=2, hidden_sizes=(16, 16))  # fmt: skip
    alone = train(config, HyperParams(), seed=1, out_dir=tmp_path / "alone", progress=False)
    two = train(config, HyperParams(), seed=0, num_seeds=2, out_dir=tmp_path / "two",
                processes=1, progress=False)  # fmt: skip
    np.testing.assert_array_equal(alone.state.params[0], two.state.params[1])


def test_vmap_layout_is_close_not_identical(tmp_path, sixteen):
    # Batched matmuls and reductions may round differently from unbatched ones: a few ulps.
    # Seed 5 batched with three others against seed 5 run as the map layout runs it (the
    # same bits as alone, the test above).
    config = dataclasses.replace(TINY, seed_layout="vmap")
    among = train(config, HyperParams(), seed=3, num_seeds=4, out_dir=tmp_path / "b",
                  processes=1, progress=False)  # fmt: skip
    np.testing.assert_allclose(among.state.params[2], sixteen.state.params[5], atol=1e-6)


def test_multi_seed_run_folder(sixteen):
    run = sixteen.run_dir
    assert sixteen.metrics["episode_return"].shape == (16, TINY.num_updates)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["seeds"] == list(range(16)) and len(summary["final_returns"]) == 16
    low, high = summary["final_return_ci95"]
    assert low < summary["final_return"] < high
    assert "IQM" in sixteen.summary() and "[95% bootstrap CI " in sixteen.summary()
    assert "over 16 agents" in sixteen.summary()
    assert (run / "curve.png").read_bytes()[:4] == b"\x89PNG"
    loaded = load_run(run)
    assert loaded.state.params.shape[0] == 16
    obs = np.zeros(3, np.float32)
    np.testing.assert_array_equal(load_policy(run, seed=7)(obs), load_policy(run, seed=7)(obs))
    assert not np.array_equal(load_policy(run, seed=7).params, load_policy(run, seed=8).params)
    with pytest.raises(Exception, match="seed 99 is not among them"):
        load_policy(run, seed=99)


def test_multi_seed_resume_equals_uninterrupted(tmp_path, sixteen):
    out = tmp_path / "resumed"
    train(TINY, HyperParams(), seed=0, num_seeds=16, out_dir=out, processes=1,
          progress=False, stop_after=3)  # fmt: skip
    resumed = train(None, out_dir=out, resume=True, progress=False)
    np.testing.assert_array_equal(resumed.state.params, sixteen.state.params)


@pytest.mark.integration
def test_seeds_over_two_processes_equal_one_process(tmp_path, sixteen):
    proc = jaxppo("train", *FLAGS, "--num-seeds", "4", "--processes", "2", "--out", tmp_path / "p")
    assert proc.returncode == 0, proc.stderr
    assert "4 agents" in proc.stdout
    run = tmp_path / "p"
    assert (run / "shards" / "0" / "checkpoint.msgpack").is_file()
    merged = load_run(run)
    np.testing.assert_array_equal(merged.state.params, sixteen.state.params[:4])
    for seed in range(4):
        assert _rows(run, seed) == _rows(sixteen.run_dir, seed)
    # eval of a multi-seed run: every seed, then the spread across seeds.
    proc = jaxppo("eval", run, "--episodes", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert [s["seed"] for s in report["per_seed"]] == [0, 1, 2, 3]
    spread = report["across_seeds"]
    assert spread["seeds"] == 4 and spread["ci95"][0] <= spread["iqm"] <= spread["ci95"][1]
    text = jaxppo("eval", run, "--episodes", "3").stdout
    assert "IQM" in text and "[95% bootstrap CI " in text and "over 4 seeds" in text
    assert "seed 3" in text


@pytest.mark.integration
def test_two_process_jax_distributed_job_on_loopback(tmp_path, sixteen):
    port = free_port()
    out = tmp_path / "job"
    procs = [
        start(
            "train",
            *FLAGS,
            "--num-seeds",
            "4",
            "--out",
            out,
            "--coordinator",
            f"127.0.0.1:{port}",
            "--num-processes",
            "2",
            "--process-id",
            i,
        )  # fmt: skip
        for i in (1, 0)
    ]
    outputs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs[1][1][-2000:]
    assert "4 agents" in outputs[1][0]  # process 0 prints the merged summary
    merged = load_run(out)
    np.testing.assert_array_equal(merged.state.params, sixteen.state.params[:4])
    for seed in range(4):
        assert _rows(out, seed) == _rows(sixteen.run_dir, seed)


def test_scale_flags_are_checked(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = in_process_error(capsys, "train", *FLAGS, "--coordinator", "127.0.0.1:1")
    assert "go together" in line
    line = in_process_error(capsys, "train", *FLAGS, "--num-seeds", "3", "--processes", "2")
    assert "must divide" in line
    assert "num_seeds" in in_process_error(capsys, "train", *FLAGS, "--num-seeds", "0")
    assert not any(tmp_path.iterdir())


def _start_slow_two_process_run(run):
    return start("train", *FLAGS, *SLOW, "--num-seeds", "2", "--processes", "2", "--out", run)


@pytest.mark.integration
@pytest.mark.slow  # about 50 s: two runs of two processes each
def test_sigterm_stops_every_process_and_resume_finishes(tmp_path):
    run = tmp_path / "term"
    parent = _start_slow_two_process_run(run)
    deadline = time.time() + 120
    shards = [run / "shards" / str(k) / "checkpoint.msgpack" for k in (0, 1)]
    while not all(p.exists() for p in shards) and time.time() < deadline:
        time.sleep(0.2)
    parent.send_signal(signal.SIGTERM)
    _, err = parent.communicate(timeout=120)
    assert parent.returncode == 130 and "--resume" in err and "Traceback" not in err
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode == 0, proc.stderr
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    updates = 153600 // 256
    assert len(rows) == 2 * updates
    assert sorted({int(r["seed"]) for r in rows}) == [0, 1]
    assert [int(r["update"]) for r in rows[::2]] == list(range(1, updates + 1))


@pytest.mark.integration
def test_progress_of_processes_shows_the_running_return(tmp_path):
    """The parent of a multi-process run follows its shards' rows: its progress line shows
    their running return, not `nan` (it used to, the whole run)."""
    flags = [f for f in FLAGS if f != "--no-progress"]
    proc = jaxppo("train", *flags, "--num-seeds", "2", "--processes", "2", "--out", tmp_path / "p")
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("train:")]
    assert lines and "(100%)" in lines[-1], proc.stderr
    shown = float(lines[-1].rsplit("return ", 1)[1])
    with (tmp_path / "p" / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert np.isfinite(shown)
    last = [float(r["episode_return"]) for r in rows if int(r["update"]) == len(rows) // 2]
    finite = [r for r in last if np.isfinite(r)] or [shown]
    assert min(finite) - 1e-3 <= shown <= max(finite) + 1e-3


def test_shard_tail_follows_a_growing_file(tmp_path):
    from jaxppo.store import metrics
    from jaxppo.store.run_folder import RunFolder
    from jaxppo.store.shards import ShardTail

    folder = RunFolder(tmp_path)
    tail = ShardTail(folder)
    tail.poll()  # no file yet
    assert tail.rows == 0 and np.isnan(tail.recent_return)
    header = ",".join(metrics.COLUMNS)
    column = metrics.COLUMNS.index("episode_return")

    def row(value):
        fields = ["0"] * len(metrics.COLUMNS)
        fields[column] = value
        return ",".join(fields)

    folder.metrics_path.write_text(f"{header}\n{row('nan')}\n{row('-5.0')}\n{row('-3')}")
    tail.poll()  # the last line is still being written: not counted yet
    assert tail.rows == 2 and tail.recent_return == -5.0
    with folder.metrics_path.open("a") as f:
        f.write(f"\n{row('nan')}\n")
    tail.poll()
    assert tail.rows == 4 and tail.recent_return == -3.0  # a chunk without episodes keeps it
    folder.metrics_path.write_text(f"{header}\n{row('-1')}\n")  # rewritten shorter on resume
    tail.poll()
    assert tail.rows == 1 and tail.recent_return == -1.0


def test_default_processes_follow_the_work(monkeypatch):
    """A second process only where the work repays its start-up (2M steps per process)."""
    from jaxppo.presets import PRESETS
    from jaxppo.store.spec import RunSpec
    from jaxppo.training import processes

    monkeypatch.setattr(processes, "available_cores", lambda: [0, 1])
    fast = PRESETS["fast"]

    def spec(num_seeds, total_steps):
        config = dataclasses.replace(fast.config, total_steps=total_steps)
        return RunSpec(config, fast.hparams, 0, num_seeds).validate()

    small, big = spec(2, 40_960), spec(16, 500_000)
    assert processes.default_processes(small) == 1
    assert "too little work" in processes.describe_processes(small, 1)
    assert processes.default_processes(big) == 2
    assert "2 processes" in processes.describe_processes(big, 2)
    assert processes.default_processes(spec(1, 10_000_000)) == 1  # one agent: one process
    assert processes.describe_processes(spec(1, 10_000_000), 1) == ""
    assert processes.default_processes(spec(3, 2_000_000)) == 1  # 3 seeds do not split in 2
    # Work enough for two: the line says why there is one, not that the work is too little.
    assert "do not split evenly over 2 processes" in processes.describe_processes(
        spec(3, 2_000_000), 1
    )
    assert "two need 4,000,000" in processes.describe_processes(small, 1)


@pytest.mark.integration
def test_a_killed_process_is_named_and_is_exit_1(tmp_path):
    run = tmp_path / "killed"
    parent = _start_slow_two_process_run(run)
    deadline = time.time() + 120
    checkpoint = run / "shards" / "1" / "checkpoint.msgpack"
    while not checkpoint.exists() and time.time() < deadline:
        time.sleep(0.2)
    pid = share_pid(run, 1)
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    _, err = parent.communicate(timeout=120)
    lines = [line for line in err.splitlines() if line.startswith("jaxppo:")]
    assert parent.returncode == 1, err[-2000:]
    assert "Traceback" not in err
    assert lines[-1] == "jaxppo: error: process 1 of 2 failed: killed by SIGKILL", lines


@pytest.mark.integration
def test_editing_processes_in_config_json_is_refused_not_retrained(tmp_path, multi_process_run):
    run = copy_run(multi_process_run, tmp_path / "edited")
    before = (run / "metrics.csv").read_text()
    config = json.loads((run / "config.json").read_text())
    config["processes"] = 1
    (run / "config.json").write_text(json.dumps(config))
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "holds 2 shards but its config.json says processes 1" in proc.stderr
    assert (run / "metrics.csv").read_text() == before  # nothing retrained


@pytest.mark.integration
def test_a_symlinked_shard_is_refused_on_resume(tmp_path, multi_process_run):
    run = copy_run(multi_process_run, tmp_path / "linked")
    elsewhere = tmp_path / "elsewhere"
    (run / "shards" / "1").rename(elsewhere)
    (run / "shards" / "1").symlink_to(elsewhere)
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode == 2 and "is a symlink" in proc.stderr, proc.stderr
