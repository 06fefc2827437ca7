"""A hostile user against the run folder: two writers, kills at chosen instants, torn and
flipped files, absurd sizes and values.

Every failure must be one line on stderr with exit status 1 or 2, and nothing a checkpoint
covers may be lost. What only a process shows (a second writer, a kill, a full disk, a
signal during import) runs the real command as a subprocess (`integration`); a refusal that
comes before any work runs the same `main` in this process.
"""

import json
import signal
import time

import pytest

from tests.helpers import TINY_RUN_FLAGS as TINY
from tests.helpers import TINY_RUN_UPDATES as UPDATES
from tests.helpers import checkpoint_update, copy_run, metric_updates, timeless_rows
from tests.launch import in_process_error, jaxppo, one_line_error, start

# A run that trains for several seconds (so that a second process meets it mid-run).
SLOW = ["--total-steps", "1536000", "--hidden-sizes", "64,64", "--num-epochs", "8"]


@pytest.fixture
def trained(finished_run):
    return finished_run


# --- two writers -------------------------------------------------------------------------------


@pytest.mark.integration
def test_second_writer_is_refused_naming_the_first(tmp_path, trained):
    run = tmp_path / "busy"
    first = start("train", *TINY, *SLOW, "--out", run, stdout=False)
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


def test_a_finished_run_leaves_no_lock_behind(trained):
    assert not (trained / ".lock").exists()


@pytest.mark.parametrize("how", ["resume", "fresh"])
def test_a_planted_lock_symlink_is_refused_and_its_target_untouched(tmp_path, trained, how, capsys):
    """A folder someone sends may hold `.lock -> ~/precious`: jaxppo must not follow it
    (it used to truncate the target and write its pid there)."""
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me\n")
    run = copy_run(trained, tmp_path / "received") if how == "resume" else tmp_path / "prepared"
    run.mkdir(exist_ok=True)
    (run / ".lock").symlink_to(precious)
    args = ("train", "--resume", run) if how == "resume" else ("train", *TINY, "--out", run)
    line = in_process_error(capsys, *args, status=(1, 2))
    assert "symlink" in line and ".lock" in line
    assert precious.read_text() == "keep me\n"


@pytest.mark.integration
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


@pytest.mark.integration
def test_kill_between_metrics_and_checkpoint_loses_nothing_covered(tmp_path, trained):
    run = tmp_path / "killed"
    proc = jaxppo("train", *TINY, "--out", run, kill_at="after-metrics:3")
    assert proc.returncode == -signal.SIGKILL
    # The third chunk's rows were written, its checkpoint not: the file runs ahead by 2.
    assert checkpoint_update(run) == 4 and metric_updates(run) == list(range(1, 7))
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode == 0, proc.stderr
    assert metric_updates(run) == list(range(1, UPDATES + 1))
    assert timeless_rows(run) == timeless_rows(trained)  # the resumed run is the uninterrupted


@pytest.mark.integration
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


@pytest.mark.integration
def test_torn_last_row_is_recovered(tmp_path):
    run = tmp_path / "torn"
    proc = jaxppo("train", *TINY, "--out", run, kill_at="after-metrics:3")
    assert proc.returncode == -signal.SIGKILL
    text = (run / "metrics.csv").read_text()
    (run / "metrics.csv").write_text(text[: len(text) - 40])  # half of the last row
    proc = jaxppo("train", "--resume", run)
    assert proc.returncode == 0, proc.stderr
    assert metric_updates(run) == list(range(1, UPDATES + 1))


@pytest.mark.integration
def test_kill_before_first_checkpoint_then_resume_starts_over(tmp_path):
    run = tmp_path / "early"
    proc = jaxppo("train", *TINY, "--out", run, kill_at="after-metrics:1")
    assert proc.returncode == -signal.SIGKILL
    assert not (run / "checkpoint.msgpack").exists()
    line = one_line_error(jaxppo("train", *TINY, "--out", run), status=(2,))
    assert "already holds a run" in line and "--resume" in line
    assert jaxppo("train", "--resume", run).returncode == 0
    assert metric_updates(run) == list(range(1, UPDATES + 1))


@pytest.mark.integration
def test_a_recurrent_run_killed_mid_checkpoint_resumes_to_the_uninterrupted_run(tmp_path):
    # The checkpoint holds the cells' state: killed as its second replace was due (the
    # first checkpoint kept, rows ahead of it), the resumed run is the uninterrupted one.
    flags = [*TINY, "--memory", "gru", "--hidden-sizes", "16"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert jaxppo("train", *flags, "--out", whole).returncode == 0
    proc = jaxppo("train", *flags, "--out", killed, kill_at="before-rename:checkpoint.msgpack:2")
    assert proc.returncode == -signal.SIGKILL
    assert checkpoint_update(killed) < UPDATES
    proc = jaxppo("train", "--resume", killed)
    assert proc.returncode == 0, proc.stderr
    rows = timeless_rows(killed)
    assert len(rows) == UPDATES and rows == timeless_rows(whole)


def test_a_checkpoint_of_another_memory_is_refused_in_one_line(tmp_path, trained, capsys):
    # A GRU run's folder holding an MLP run's checkpoint (a planted or mixed-up file).
    run = copy_run(trained, tmp_path / "mixed")
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "memory": "gru"}))
    line = in_process_error(capsys, "train", "--resume", run)
    assert "written for another config (fields differ: memory)" in line, line


# --- corrupt files -------------------------------------------------------------------------------


def test_flipped_bytes_are_refused_and_kept(tmp_path, trained, capsys):
    run = copy_run(trained, tmp_path / "flipped")
    path = run / "checkpoint.msgpack"
    data = bytearray(path.read_bytes())
    for i in range(200, 600):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))
    for args in (("eval", run), ("train", "--resume", run)):
        line = in_process_error(capsys, *args, status=2)
        assert "corrupt" in line and "checksum" in line
    assert path.read_bytes() == bytes(data)  # kept for inspection


@pytest.mark.parametrize(
    "content",
    ["[]", "null", '{"seed": 0, "hidden_sizes": 64}', '{"num_envs": 4}', '{"seed": "abc"}'],
)
def test_bad_config_json_through_the_cli(tmp_path, trained, content, capsys):
    run = copy_run(trained, tmp_path / "cfg")
    (run / "config.json").write_text(content)
    for args in (("eval", run), ("train", "--resume", run)):
        in_process_error(capsys, *args, status=2)


def test_metrics_folder_or_bad_row_through_the_cli(tmp_path, trained, capsys):
    run = copy_run(trained, tmp_path / "badrow")
    lines = (run / "metrics.csv").read_text().splitlines(keepends=True)
    lines[5] = lines[5].replace(",", ",x", 1)
    (run / "metrics.csv").write_text("".join(lines))
    assert "line 6" in in_process_error(capsys, "train", "--resume", run, status=2)
    (run / "metrics.csv").unlink()
    (run / "metrics.csv").mkdir()
    assert "not a file" in in_process_error(capsys, "train", "--resume", run, status=2)


# --- values that alias, sizes that cannot fit, counts that cannot finish ----------------------


@pytest.mark.integration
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


def test_eval_seed_range(trained, capsys):
    for seed in (-1, 99999999999999999999):
        assert "seed" in in_process_error(capsys, "eval", trained, "--seed", seed, status=2)
    from jaxppo.cli import main

    assert main(["eval", str(trained), "--seed", str(2**64 - 1), "--episodes", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 3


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
def test_sizes_that_cannot_fit_are_refused_before_allocating(tmp_path, flags, capsys):
    began = time.perf_counter()
    line = in_process_error(capsys, "train", *TINY, *flags, "--out", tmp_path / "big")
    assert "GiB" in line and time.perf_counter() - began < 30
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
def test_counts_and_values_that_cannot_work(tmp_path, monkeypatch, flags, word, capsys):
    monkeypatch.chdir(tmp_path)
    line = in_process_error(capsys, "train", *TINY, *flags, status=2)
    assert word in line
    assert not any(tmp_path.iterdir())


def test_eval_episodes_bounded(trained, capsys):
    assert "episodes" in in_process_error(
        capsys, "eval", trained, "--episodes", "1000000000", status=2
    )


@pytest.mark.integration
def test_prime_update_count_trains_in_even_chunks(tmp_path):
    from jaxppo.training.program import chunk_length

    assert chunk_length(487) == 20 and chunk_length(10**9) == 40_000_000
    run = tmp_path / "prime"
    proc = jaxppo("train", *TINY, "--total-steps", str(37 * 512), "--out", run)
    assert proc.returncode == 0, proc.stderr
    assert metric_updates(run) == list(range(1, 38))


# --- one line where a traceback used to be --------------------------------------------------


def test_toml_values(tmp_path, capsys):
    for text, word in (
        ("lr = [0.1, 0.2]\n", "lr"),
        ("lr = true\n", "lr"),
        ("hidden_sizes = 64\n", "hidden_sizes"),
        ("lr = 'fast'\n", "lr"),
    ):
        path = tmp_path / "c.toml"
        path.write_text(text)
        assert word in in_process_error(
            capsys, "train", "--config", path, "--out", tmp_path / "t", status=(1, 2)
        )
        assert not (tmp_path / "t").exists()


def test_out_is_a_regular_file(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("precious")
    assert "not a folder" in in_process_error(capsys, "train", *TINY, "--out", target, status=2)
    assert target.read_text() == "precious"


@pytest.mark.integration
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
    proc = jaxppo(code=code, timeout=240)
    assert "disk full" in one_line_error(proc)


@pytest.mark.integration
def test_sigint_during_import_is_one_line():
    proc = start("train", "--help")
    time.sleep(0.4)  # inside `import jax`
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert "Traceback" not in err
    assert proc.returncode in (0, 130)  # 0 only if the import won the race


@pytest.mark.parametrize(
    "kwargs", ["max_episode_steps=2147483648", "max_episode_steps=99999999999999"]
)
def test_a_time_limit_past_int32_is_one_line_and_writes_nothing(tmp_path, kwargs, capsys):
    run = tmp_path / "big"
    line = in_process_error(capsys, "train", *TINY, "--env-kwargs", kwargs, "--out", run, status=2)
    assert "max_episode_steps must be a positive integer below 2^31" in line
    assert not run.exists()


@pytest.mark.parametrize("name", ["metrics.csv", "checkpoint.msgpack", "tb"])
def test_a_planted_symlink_among_a_runs_files_is_refused_on_resume(tmp_path, trained, name, capsys):
    import shutil

    run = copy_run(trained, tmp_path / "received")
    target = tmp_path / f"precious-{name}"
    original = run / name
    if original.is_dir():
        shutil.move(original, target)
    else:
        target.write_bytes(original.read_bytes())
        original.unlink()
    original.symlink_to(target)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    line = in_process_error(capsys, "train", "--resume", run, status=2)
    assert "is a symlink" in line and name in line
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
