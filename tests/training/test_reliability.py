"""A hostile user against the run folder, through the real command as subprocesses: two
writers, kills at chosen instants, torn and flipped files, absurd sizes and values.

Every failure must be one line on stderr with exit status 1 or 2, and nothing a checkpoint
covers may be lost.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TINY = [
    "--total-steps",
    "20480",  # 40 updates of 512 steps: 20 chunks of 2
    "--num-envs",
    "4",
    "--num-steps",
    "128",
    "--minibatch-size",
    "128",
    "--num-epochs",
    "1",
    "--hidden-sizes",
    "8",
    "--no-progress",
]
UPDATES = 40
# A run that trains for several seconds (so that a second process meets it mid-run).
SLOW = ["--total-steps", "1536000", "--hidden-sizes", "64,64", "--num-epochs", "8"]


def _env(**extra):
    """The subprocesses' environment (the run's shared compile cache included), plus `extra`."""
    return {**os.environ, **extra}


KILL_AT = Path(__file__).parents[1] / "kill_at.py"


def jaxppo(*args, env=None, timeout=240, kill_at=None):
    """`jaxppo ARGS` as a subprocess; `kill_at` names an instant to SIGKILL it (kill_at.py)."""
    launcher = ["-m", "jaxppo"] if kill_at is None else [str(KILL_AT), kill_at]
    return subprocess.run(
        [sys.executable, *launcher, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env or _env(),
    )


def one_line_error(proc, status=(1, 2)):
    """The failure contract: the given exit status, one stderr line, no traceback."""
    assert proc.returncode in status, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def metric_updates(run):
    with (run / "metrics.csv").open() as f:
        return [int(r["update"]) for r in csv.DictReader(f)]


def checkpoint_update(run):
    from jaxppo.analysis.policy import load_run

    return load_run(run).update


def train_tiny(tmp_path_factory, name: str = "rel"):
    """A finished TINY run in a fresh folder (what the attacks below start from)."""
    run = tmp_path_factory.mktemp(name) / "done"
    proc = jaxppo("train", *TINY, "--out", run)
    assert proc.returncode == 0, proc.stderr
    return run


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    return train_tiny(tmp_path_factory)


# --- two writers -------------------------------------------------------------------------------


def test_second_writer_is_refused_naming_the_first(tmp_path, trained):
    run = tmp_path / "busy"
    first = subprocess.Popen(
        [sys.executable, "-m", "jaxppo", "train", *TINY, *SLOW, "--out", run],
        env=_env(),
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.time() + 120
        while not (run / "checkpoint.msgpack").exists() and time.time() < deadline:
            time.sleep(0.2)
        assert (run / "checkpoint.msgpack").exists(), "the first run never checkpointed"
        for args in (("train", *TINY, "--out", run), ("train", "--resume", run)):
            line = one_line_error(jaxppo(*args), status=(2,))
            assert f"pid {first.pid}" in line and "in use" in line
        # A reader is never refused: eval reads the last checkpoint while the run trains.
        proc = jaxppo("eval", run, "--episodes", "2")
        assert proc.returncode == 0, proc.stderr
    finally:
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=120)
    assert first.returncode == 130 and "--resume" in err and str(run) in err
    assert "Traceback" not in err
    proc = jaxppo("train", "--resume", run)  # the lock died with its process
    assert proc.returncode == 0, proc.stderr
    assert metric_updates(run) == list(range(1, 3001))


# --- files received from someone else -----------------------------------------------------------


def _copy_run(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_a_finished_run_leaves_no_lock_behind(trained):
    assert not (trained / ".lock").exists()


@pytest.mark.parametrize("how", ["resume", "fresh"])
def test_a_planted_lock_symlink_is_refused_and_its_target_untouched(tmp_path, trained, how):
    """A folder someone sends may hold `.lock -> ~/precious`: jaxppo must not follow it
    (it used to truncate the target and write its pid there)."""
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me\n")
    run = _copy_run(trained, tmp_path / "received") if how == "resume" else tmp_path / "prepared"
    run.mkdir(exist_ok=True)
    (run / ".lock").symlink_to(precious)
    args = ("train", "--resume", run) if how == "resume" else ("train", *TINY, "--out", run)
    line = one_line_error(jaxppo(*args))
    assert "symlink" in line and ".lock" in line
    assert precious.read_text() == "keep me\n"


def test_a_planted_shard_lock_symlink_is_refused(tmp_path):
    run = tmp_path / "sharded"
    flags = [*TINY, "--total-steps", "2048", "--num-seeds", "2", "--processes", "2"]
    proc = jaxppo("train", *flags, "--out", run)
    assert proc.returncode == 0, proc.stderr
    assert not list(run.rglob(".lock"))
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me\n")
    (run / "shards" / "1" / ".lock").symlink_to(precious)
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "symlink" in proc.stderr
    assert precious.read_text() == "keep me\n"


# --- kills at chosen instants --------------------------------------------------------------------


def test_kill_between_metrics_and_checkpoint_loses_nothing_covered(tmp_path, trained):
    run = tmp_path / "killed"
    proc = jaxppo("train", *TINY, "--out", run, kill_at="after-metrics:3")
    assert proc.returncode == -signal.SIGKILL
    # The third chunk's rows were written, its checkpoint not: the file runs ahead by 2.
    assert checkpoint_update(run) == 4 and metric_updates(run) == list(range(1, 7))
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode == 0, proc.stderr
    assert metric_updates(run) == list(range(1, UPDATES + 1))
    with (run / "metrics.csv").open() as f, (trained / "metrics.csv").open() as g:
        ours, ref = list(csv.DictReader(f)), list(csv.DictReader(g))
    for a, b in zip(ours, ref, strict=True):  # the resumed run is the uninterrupted run
        assert {k: v for k, v in a.items() if k != "wall_s"} == {
            k: v for k, v in b.items() if k != "wall_s"
        }


def test_kill_during_metrics_rewrite_keeps_the_old_file(tmp_path):
    run = tmp_path / "rewrite"
    proc = jaxppo("train", *TINY, "--out", run, kill_at="after-metrics:3")
    assert proc.returncode == -signal.SIGKILL
    # The resume rewrites metrics.csv (dropping the 2 rows ahead): kill it right there.
    proc = jaxppo(
        "train",
        "--resume",
        run,
        kill_at="before-rename:metrics.csv:1",
    )
    assert proc.returncode == -signal.SIGKILL
    assert metric_updates(run) == list(range(1, 7))  # untouched, not cut short
    assert jaxppo("train", "--resume", run).returncode == 0
    assert metric_updates(run) == list(range(1, UPDATES + 1))


def test_torn_last_row_is_recovered(tmp_path):
    run = tmp_path / "torn"
    proc = jaxppo("train", *TINY, "--out", run, kill_at="after-metrics:3")
    assert proc.returncode == -signal.SIGKILL
    text = (run / "metrics.csv").read_text()
    (run / "metrics.csv").write_text(text[: len(text) - 40])  # half of the last row
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode == 0, proc.stderr
    assert metric_updates(run) == list(range(1, UPDATES + 1))


def test_kill_before_first_checkpoint_then_resume_starts_over(tmp_path):
    run = tmp_path / "early"
    proc = jaxppo("train", *TINY, "--out", run, kill_at="after-metrics:1")
    assert proc.returncode == -signal.SIGKILL
    assert not (run / "checkpoint.msgpack").exists()
    line = one_line_error(jaxppo("train", *TINY, "--out", run), status=(2,))
    assert "already holds a run" in line and "--resume" in line
    assert jaxppo("train", "--resume", run).returncode == 0
    assert metric_updates(run) == list(range(1, UPDATES + 1))


# --- corrupt files -------------------------------------------------------------------------------


def test_flipped_bytes_are_refused_and_kept(tmp_path, trained):
    import shutil

    run = tmp_path / "flipped"
    shutil.copytree(trained, run)
    path = run / "checkpoint.msgpack"
    data = bytearray(path.read_bytes())
    for i in range(200, 600):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))
    for args in (("eval", run), ("train", "--resume", run)):
        line = one_line_error(jaxppo(*args), status=(2,))
        assert "corrupt" in line and "checksum" in line
    assert path.read_bytes() == bytes(data)  # kept for inspection


@pytest.mark.parametrize(
    "content",
    ["[]", "null", '{"seed": 0, "hidden_sizes": 64}', '{"num_envs": 4}', '{"seed": "abc"}'],
)
def test_bad_config_json_through_the_cli(tmp_path, trained, content):
    import shutil

    run = tmp_path / "cfg"
    shutil.copytree(trained, run)
    (run / "config.json").write_text(content)
    for args in (("eval", run), ("train", "--resume", run)):
        one_line_error(jaxppo(*args), status=(2,))


def test_metrics_folder_or_bad_row_through_the_cli(tmp_path, trained):
    import shutil

    run = tmp_path / "badrow"
    shutil.copytree(trained, run)
    lines = (run / "metrics.csv").read_text().splitlines(keepends=True)
    lines[5] = lines[5].replace(",", ",x", 1)
    (run / "metrics.csv").write_text("".join(lines))
    assert "line 6" in one_line_error(jaxppo("train", "--resume", run), status=(2,))
    (run / "metrics.csv").unlink()
    (run / "metrics.csv").mkdir()
    assert "not a file" in one_line_error(jaxppo("train", "--resume", run), status=(2,))


# --- values that alias, sizes that cannot fit, counts that cannot finish ----------------------


def test_seeds_do_not_alias(tmp_path):
    runs = {}
    for seed in (0, 2**32, 2**64 - 1):
        run = tmp_path / f"seed-{seed}"
        proc = jaxppo("train", *TINY, "--total-steps", "1024", "--seed", seed, "--out", run)
        assert proc.returncode == 0, proc.stderr
        runs[seed] = (run / "metrics.csv").read_text().split("\n")[1].split(",")[4:]
    assert runs[0] != runs[2**32] != runs[2**64 - 1]
    for seed in (2**64, -1, 99999999999999999999):
        line = one_line_error(jaxppo("train", *TINY, "--seed", seed, "--out", tmp_path / "x"), (2,))
        assert "seed" in line
        assert not (tmp_path / "x").exists()  # refused before anything was written


def test_eval_seed_range(trained):
    for seed in (-1, 99999999999999999999):
        assert "seed" in one_line_error(jaxppo("eval", trained, "--seed", seed), (2,))
    proc = jaxppo("eval", trained, "--seed", 2**64 - 1, "--episodes", "3", "--json")
    assert proc.returncode == 0 and json.loads(proc.stdout)["episodes"] == 3


@pytest.mark.parametrize(
    "flags",
    [
        ["--hidden-sizes", "1000000000"],
        ["--hidden-sizes", "100000,100000"],
        [
            "--num-envs",
            "10000000",
            "--num-steps",
            "64",
            "--total-steps",
            "640000000",
            "--minibatch-size",
            "64",
        ],
    ],
)
def test_sizes_that_cannot_fit_are_refused_before_allocating(tmp_path, flags):
    start = time.perf_counter()
    proc = jaxppo("train", *TINY, *flags, "--out", tmp_path / "big")
    line = one_line_error(proc, (2,))
    assert "GiB" in line and time.perf_counter() - start < 30
    assert not (tmp_path / "big").exists()


@pytest.mark.parametrize(
    ("flags", "word"),
    [
        (["--total-steps", "1000000000000000"], "total_steps"),
        (["--num-epochs", "100000000"], "num_epochs"),
        (["--lr", "inf"], "lr"),
        (["--ent-coef", "nan"], "ent_coef"),
        (["--hidden-sizes", "64,,64"], "hidden-sizes"),
        (["--out", ""], "folder"),
    ],
)
def test_counts_and_values_that_cannot_work(tmp_path, monkeypatch, flags, word):
    monkeypatch.chdir(tmp_path)
    line = one_line_error(jaxppo("train", *TINY, *flags), (2,))
    assert word in line
    assert not any(tmp_path.iterdir())


def test_eval_episodes_bounded(trained):
    assert "episodes" in one_line_error(jaxppo("eval", trained, "--episodes", "1000000000"), (2,))


def test_prime_update_count_trains_in_even_chunks(tmp_path):
    from jaxppo.training.program import chunk_length

    assert chunk_length(487) == 20 and chunk_length(10**9) == 40_000_000
    run = tmp_path / "prime"
    proc = jaxppo("train", *TINY, "--total-steps", str(37 * 512), "--out", run)
    assert proc.returncode == 0, proc.stderr
    assert metric_updates(run) == list(range(1, 38))


# --- one line where a traceback used to be --------------------------------------------------


def test_toml_values(tmp_path):
    for text, word in (
        ("lr = [0.1, 0.2]\n", "lr"),
        ("lr = true\n", "lr"),
        ("hidden_sizes = 64\n", "hidden_sizes"),
        ("lr = 'fast'\n", "lr"),
    ):
        path = tmp_path / "c.toml"
        path.write_text(text)
        assert word in one_line_error(jaxppo("train", "--config", path, "--out", tmp_path / "t"))
        assert not (tmp_path / "t").exists()


def test_out_is_a_regular_file(tmp_path):
    target = tmp_path / "file"
    target.write_text("precious")
    assert "not a folder" in one_line_error(jaxppo("train", *TINY, "--out", target), (2,))
    assert target.read_text() == "precious"


def test_full_disk_is_one_line(tmp_path):
    # A full disk, simulated where the checkpoint's bytes are flushed.
    code = (
        "import errno, os, sys\n"
        "real = os.fsync\n"
        "def full(fd):\n"
        "    raise OSError(errno.ENOSPC, 'No space left on device')\n"
        "os.fsync = full\n"
        "from jaxppo.cli import main\n"
        f"sys.exit(main(['train', *{TINY!r}, '--out', {str(tmp_path / 'full')!r}]))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=240
    )
    assert "disk full" in one_line_error(proc)


def test_sigint_during_import_is_one_line():
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxppo", "train", "--help"],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(0.4)  # inside `import jax`
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert "Traceback" not in err
    assert proc.returncode in (0, 130)  # 0 only if the import won the race


@pytest.mark.parametrize(
    "kwargs", ["max_episode_steps=2147483648", "max_episode_steps=99999999999999"]
)
def test_a_time_limit_past_int32_is_one_line_and_writes_nothing(tmp_path, kwargs):
    run = tmp_path / "big"
    line = one_line_error(jaxppo("train", *TINY, "--env-kwargs", kwargs, "--out", run), (2,))
    assert "max_episode_steps must be a positive integer below 2^31" in line
    assert not run.exists()


@pytest.mark.parametrize("name", ["metrics.csv", "checkpoint.msgpack", "tb"])
def test_a_planted_symlink_among_a_runs_files_is_refused_on_resume(tmp_path, trained, name):
    import shutil

    run = tmp_path / "received"
    shutil.copytree(trained, run)
    target = tmp_path / f"precious-{name}"
    original = run / name
    if original.is_dir():
        shutil.move(original, target)
    else:
        target.write_bytes(original.read_bytes())
        original.unlink()
    original.symlink_to(target)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    line = one_line_error(jaxppo("train", "--resume", run), (2,))
    assert "is a symlink" in line and name in line
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
