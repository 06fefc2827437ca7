"""Sizes and counts a received run folder (or a command line) can claim: every file is
size-checked before it is read and every count before anything is allocated, so each case
ends in one line within seconds instead of gigabytes of memory."""

import json
import time

import pytest

from tests.helpers import TINY_RUN_FLAGS as TINY
from tests.helpers import copy_run
from tests.launch import jaxppo, one_line_error

# Received folders are read by real processes: the memory a claim could cost is a process's.
pytestmark = pytest.mark.integration

GB = 10**9


@pytest.fixture
def trained(finished_run):
    return finished_run


def _quick_refusal(*args, word):
    start = time.perf_counter()
    line = one_line_error(jaxppo(*args), (2,))
    assert word in line, line
    assert time.perf_counter() - start < 30, "refused, but only after the damage"
    return line


def test_a_huge_metrics_csv_is_refused_before_reading(tmp_path, trained):
    # Before: plot and resume of a 1 GB metrics.csv of short lines went past 6 GB of memory.
    run = copy_run(trained, tmp_path / "big-metrics")
    with (run / "metrics.csv").open("r+b") as f:
        f.truncate(GB)  # sparse: a gigabyte on paper, nothing on the disk
    for args in (("plot", run, "--out", tmp_path / "p.png"), ("train", "--resume", run)):
        _quick_refusal(*args, word="refused before reading")


@pytest.mark.parametrize("name", ["checkpoint.msgpack", "config.json"])
def test_a_huge_checkpoint_or_config_is_refused_before_reading(tmp_path, trained, name):
    # Before: a 20 GB sparse checkpoint or config.json took eval past 6 GB.
    run = copy_run(trained, tmp_path / "big")
    with (run / name).open("r+b") as f:
        f.truncate(20 * GB)
    _quick_refusal("eval", run, "--episodes", "2", word="refused before reading")


@pytest.mark.parametrize(
    ("change", "word"),
    [
        ({"num_seeds": 10**8}, "at most 100,000 agents"),
        ({"sweep": [{"lr": 1e-4 + i * 1e-9} for i in range(10**6)]}, "refused before reading"),
    ],
)
def test_counts_in_a_received_config_are_checked_before_allocating(tmp_path, trained, change, word):
    # Before: num_seeds 10**8 or a sweep list of 10^6 entries took eval and plot past 4-6 GB.
    run = copy_run(trained, tmp_path / "counts")
    config = json.loads((run / "config.json").read_text())
    config.update(change)
    (run / "config.json").write_text(json.dumps(config))
    for args in (("eval", run, "--episodes", "2"), ("plot", run, "--out", tmp_path / "p.png")):
        _quick_refusal(*args, word=word)


def test_a_planted_symlink_is_not_read(tmp_path, trained):
    run = copy_run(trained, tmp_path / "linked")
    (run / "metrics.csv").rename(tmp_path / "elsewhere.csv")
    (run / "metrics.csv").symlink_to("/dev/zero")
    _quick_refusal("plot", run, "--out", tmp_path / "p.png", word="is a symlink")


@pytest.mark.parametrize(
    ("flags", "word"),
    [
        (["--num-seeds", str(10**8)], "at most 100,000 agents"),  # before: 8 GB, no output
        (["--num-seeds", "64", "--processes", "64"], "processes"),  # before: accepted
    ],
)
def test_counts_on_the_command_line_are_refused_in_seconds(tmp_path, flags, word):
    _quick_refusal("train", *TINY, *flags, "--out", tmp_path / "run", word=word)
    assert not (tmp_path / "run").exists()


@pytest.fixture(scope="module")
def endless(tmp_path_factory):
    """A run whose env's time limit is 2^31 - 1 steps (Pendulum never ends by itself)."""
    run = tmp_path_factory.mktemp("endless") / "run"
    proc = jaxppo("train", *TINY, "--env-kwargs", "max_episode_steps=2147483647", "--out", run)
    assert proc.returncode == 0, proc.stderr
    return run


def test_eval_of_an_endless_episode_is_refused(endless):
    # Before: accepted, then eval never ended.
    _quick_refusal("eval", endless, "--episodes", "2", word="max_episode_steps")
    _quick_refusal(
        "eval", endless, "--episodes", "2", "--backend", "gymnasium", word="max_episode_steps"
    )


def test_render_of_an_endless_episode_or_a_huge_frame_is_refused(endless, trained, tmp_path):
    pytest.importorskip("pygame")
    # Before: --render-size 2048 peaked at 7.7 GB; an endless episode never ended.
    gif = tmp_path / "e.gif"
    _quick_refusal("eval", trained, "--render", gif, "--render-size", "2048", word="render-size")
    _quick_refusal("eval", endless, "--render", gif, word="frames")
    assert not gif.exists()


def test_a_prepared_folder_with_a_shard_link_is_refused_for_a_fresh_run(tmp_path):
    # Before: only a resume checked the shards; a fresh multi-process run into a prepared
    # folder followed a planted shards/<k> link and wrote its share wherever it pointed.
    run, elsewhere = tmp_path / "prepared", tmp_path / "elsewhere"
    elsewhere.mkdir()
    (run / "shards").mkdir(parents=True)
    (run / "shards" / "1").symlink_to(elsewhere)
    args = ("train", *TINY, "--num-seeds", "2", "--processes", "2", "--out", run)
    _quick_refusal(*args, word="is a symlink")
    assert not any(elsewhere.iterdir())
