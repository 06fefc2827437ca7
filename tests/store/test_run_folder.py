"""The run folder's owner: spec validation, metrics reading (torn lines), atomic writes, lock."""

import json
import os
import stat
from pathlib import Path

import pytest

from jaxppo.errors import ConfigError, RunFolderError
from jaxppo.presets import PRESETS
from jaxppo.store import metrics
from jaxppo.store.run_folder import CONFIG_FILE, METRICS_FILE, RunFolder
from jaxppo.store.spec import RunSpec, check_seed

SPEC = RunSpec(PRESETS["fast"].config, PRESETS["fast"].hparams, seed=7, num_seeds=2)


def _row(seed, update):
    names = metrics.COLUMNS
    row = dict.fromkeys(names, 0.5)
    row.update(combo=0, seed=seed, update=update, env_steps=update * 4096, wall_s="1.000")
    return row


@pytest.fixture
def folder(tmp_path):
    folder = RunFolder(tmp_path / "run")
    with folder.lock():
        folder.create(SPEC)
    return folder


def test_spec_round_trip_and_seeds(folder):
    spec = folder.read_spec()
    assert spec == SPEC and spec.seeds == (7, 8)
    data = json.loads(folder.config_path.read_text())
    assert data["seed"] == 7 and data["num_seeds"] == 2 and data["format"] == 3


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[]", "JSON object"),
        ("null", "JSON object"),
        ("{", "not valid JSON"),
        ('{"num_envs": 4}', "no seed"),
        ('{"seed": "abc"}', "seed must be an integer"),
        ('{"seed": 0, "hidden_sizes": 64}', "hidden_sizes"),
        ('{"seed": 0, "lr": [0.1, 0.2]}', "lr must be a number"),
        ('{"seed": 0, "lr": true}', "lr must be a number"),
        ('{"seed": 0, "num_seeds": 0}', "num_seeds"),
        ('{"seed": 18446744073709551616}', "seed must be an integer in"),
    ],
)
def test_bad_config_json_is_one_line(folder, content, message):
    folder.config_path.write_text(content)
    with pytest.raises(RunFolderError, match=message) as info:
        folder.read_spec()
    assert "\n" not in str(info.value)


def test_seed_range():
    assert check_seed(0) == 0 and check_seed(2**64 - 1) == 2**64 - 1
    for bad in (-1, 2**64, "3", True, 1.0):
        with pytest.raises(ConfigError, match="seed must be an integer"):
            check_seed(bad)


def test_metrics_append_read_and_upto(folder):
    rows = [_row(s, u) for u in (1, 2, 3) for s in (7, 8)]
    folder.append_metrics(rows[:4])
    folder.append_metrics(rows[4:])
    read, clean = folder.read_metrics()
    assert clean and [(r["seed"], r["update"]) for r in read] == [
        (s, u) for u in (1, 2, 3) for s in (7, 8)
    ]
    upto, clean = folder.read_metrics(upto_update=2)
    assert len(upto) == 4 and not clean  # rows beyond the checkpoint: the writer rewrites


def test_torn_last_line_is_dropped(folder):
    folder.append_metrics([_row(7, 1), _row(8, 1)])
    with folder.metrics_path.open("a") as f:
        f.write("0,7,2,8192,1.0,0.5,0.5")  # a kill mid-append: no newline, half the columns
    rows, clean = folder.read_metrics(upto_update=1)
    assert len(rows) == 2 and not clean
    folder.rewrite_metrics(rows)
    assert folder.read_metrics() == (rows, True)


def test_bad_rows_and_odd_files_are_one_line(folder):
    with folder.metrics_path.open("a") as f:
        f.write("0,7,1,abc,1.0" + ",0.5" * (len(metrics.COLUMNS) - 5) + "\n")
    with pytest.raises(RunFolderError, match="env_steps|bad value"):
        folder.read_metrics()
    folder.metrics_path.write_text("nonsense\n")
    with pytest.raises(RunFolderError, match="unexpected header"):
        folder.read_metrics()
    folder.metrics_path.unlink()
    folder.metrics_path.mkdir()
    with pytest.raises(RunFolderError, match="not a file"):
        folder.read_metrics()


def test_files_are_world_readable(folder):
    for name in (CONFIG_FILE, METRICS_FILE):
        assert stat.S_IMODE(os.stat(folder.path / name).st_mode) == 0o644


def test_create_refuses_a_folder_holding_a_run(tmp_path, folder):
    folder.checkpoint_path.unlink(missing_ok=True)  # config + metrics, no checkpoint yet
    with folder.lock(), pytest.raises(RunFolderError, match="already holds a run"):
        folder.create(SPEC)


def test_unusable_folders(tmp_path):
    regular = tmp_path / "file"
    regular.write_text("x")
    with pytest.raises(RunFolderError, match="not a folder"), RunFolder(regular).lock():
        pass
    with pytest.raises(RunFolderError, match="named folder"), RunFolder(".").lock():
        pass


def test_unwritable_parent_is_one_line(tmp_path, monkeypatch):
    # Root writes anywhere, so the read-only parent is simulated where mkdir fails.
    from pathlib import Path

    def refuse(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", refuse)
    with pytest.raises(RunFolderError, match="cannot create run folder .*Permission denied"):
        with RunFolder(tmp_path / "ro" / "run").lock():
            pass


def test_lock_is_exclusive_and_released(tmp_path):
    import multiprocessing

    folder = RunFolder(tmp_path / "locked")
    with folder.lock():
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(1) as pool:
            message = pool.apply(_try_lock, (str(folder.path),))
        assert f"pid {os.getpid()}" in message
    with folder.lock():  # released on exit
        pass


def _try_lock(path: str) -> str:
    try:
        with RunFolder(path).lock():
            return "acquired"
    except RunFolderError as e:
        return str(e)


def test_default_run_path_names_env_preset_seed_and_time():
    import datetime

    from jaxppo.store.run_folder import default_run_path

    now = datetime.datetime(2026, 12, 13, 12, 0, 0, 123456)
    assert default_run_path("CartPole-v1", "cartpole", 0, now=now) == Path(
        "runs/CartPole-v1__cartpole__0__20261213-120000-123456"
    )
    # No preset, several seeds, an env id with ':' and '/': one safe folder name.
    path = default_run_path("brax:ns/ant v2", None, 3, num_seeds=4, now=now)
    assert path == Path("runs/brax-ns-ant-v2__custom__3-6__20261213-120000-123456")
    assert len(path.parts) == 2
