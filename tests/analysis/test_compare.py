"""`jaxppo plot RUN [RUN ...]`: several runs' returns in one figure, and the CSV behind it.

The run folders are built without training: a spec and synthetic metrics rows.
"""

import csv
import math

import numpy as np
import pytest

from jaxppo.analysis.compare import run_names
from jaxppo.cli import main
from jaxppo.presets import PRESETS
from jaxppo.store import metrics
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.spec import RunSpec

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PRESET = PRESETS["fast"]


def make_run(path, seed, num_seeds, returns, steps_per_update, walls, sweep=()):
    """A run folder whose seed k of combination c returns `returns(k, update, c)`."""
    folder = RunFolder(path)
    spec = RunSpec(PRESET.config, PRESET.hparams, seed=seed, num_seeds=num_seeds, sweep=sweep)
    with folder.lock():
        folder.create(spec)
        rows = []
        for u, wall in enumerate(walls, start=1):
            for combo, member_seed in spec.members:
                row = dict.fromkeys(metrics.COLUMNS, 0.0)
                row.update(
                    combo=combo,
                    seed=member_seed,
                    update=u,
                    env_steps=u * steps_per_update,
                    wall_s=f"{wall:.3f}",
                    episode_return=returns(member_seed - seed, u, combo),
                )
                rows.append(row)
        folder.append_metrics(rows)
    return folder.path


@pytest.fixture
def runs(tmp_path):
    one = make_run(
        tmp_path / "a" / "run",
        seed=0,
        num_seeds=1,
        returns=lambda k, u, c: math.nan if u == 1 else -1000.0 + 100 * u,
        steps_per_update=1000,
        walls=[4.0, 4.0, 5.0, 5.0, 6.0, 6.0],  # chunks of two updates, compiling in the first
    )
    two = make_run(
        tmp_path / "b" / "run",
        seed=5,
        num_seeds=2,
        returns=lambda k, u, c: -800.0 - 100 * k + 50 * u,
        steps_per_update=500,
        walls=[2.0, 4.0, 6.0],
    )
    return one, two


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for row in rows:
        out.setdefault(row["run"], []).append(
            tuple(float(row[name]) for name in ("x", "mean", "low", "high"))
        )
    return list(rows[0]) if rows else [], out


def test_two_runs_against_steps(runs, tmp_path, capsys):
    one, two = runs
    out = tmp_path / "curves.png"
    assert main(["plot", str(one), str(two), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    assert str(out) in capsys.readouterr().out
    header, curves = read_csv(tmp_path / "curves.csv")
    assert header == ["run", "x", "mean", "low", "high"]
    assert set(curves) == {"a/run", "b/run"}  # both folders are named "run"
    # One seed: the band is the curve; update 1 (no finished episode) is left out.
    returns = [(2, -800), (3, -700), (4, -600), (5, -500), (6, -400)]
    assert curves["a/run"] == [(u * 1000, r, r, r) for u, r in returns]
    # Two seeds, 100 apart: mean in the middle; a bootstrap band of the mean, whose
    # resamples' means are the two seeds' values and their mean, spans exactly the two
    # (a t-band would reach 6.4 times as far, past both seeds).
    means = {u: -850 + 50 * u for u in (1, 2, 3)}
    expected = [(u * 500, m, m - 50, m + 50) for u, m in means.items()]
    np.testing.assert_allclose(curves["b/run"], expected, rtol=1e-5)


def test_against_wall_time(runs, tmp_path):
    one, two = runs
    out = tmp_path / "time.png"
    assert main(["plot", str(one), str(two), "--x", "time", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    _, curves = read_csv(tmp_path / "time.csv")
    # A chunk's updates sit back from its end at the steady 0.5 s per update; the first
    # chunk's other 3 s were compiling. Update 1 (no finished episode) is left out.
    assert [x for x, *_ in curves["a/run"]] == [4.0, 4.5, 5.0, 5.5, 6.0]
    assert [x for x, *_ in curves["b/run"]] == [2.0, 4.0, 6.0]


def test_a_sweep_has_a_curve_per_combination(runs, tmp_path):
    sweep = make_run(
        tmp_path / "sweep",
        seed=0,
        num_seeds=1,
        returns=lambda k, u, c: -500.0 + 10 * c + u,
        steps_per_update=100,
        walls=[1.0, 2.0],
        sweep=((("lr", 0.001),), (("lr", 0.003),)),
    )
    out = tmp_path / "sweep.png"
    assert main(["plot", str(sweep), str(runs[0]), "--out", str(out)]) == 0
    _, curves = read_csv(tmp_path / "sweep.csv")
    assert set(curves) == {"sweep lr=0.001", "sweep lr=0.003", "run"}
    assert [mean for _, mean, _, _ in curves["sweep lr=0.003"]] == [-489.0, -488.0]


def test_names():
    assert run_names(["/x/a/run", "/x/b/run", "/x/c"]) == ["a/run", "b/run", "c"]
    assert run_names(["/x/run", "/x/run"]) == ["run", "run (2)"]


@pytest.mark.parametrize("kind", ["empty", "missing", "corrupt"])
def test_non_run_folders_are_refused(runs, tmp_path, capsys, kind):
    bad = tmp_path / "bad"
    if kind == "empty":
        bad.mkdir()
    elif kind == "corrupt":
        bad.mkdir()
        (bad / "config.json").write_text("{ not json")
    out = tmp_path / "curves.png"
    assert main(["plot", str(runs[0]), str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "bad" in err
    assert not out.exists() and not out.with_suffix(".csv").exists()


def test_bad_out_is_refused(runs, tmp_path, capsys):
    assert main(["plot", str(runs[0]), "--out", str(tmp_path / "curves.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ".png" in err


@pytest.mark.parametrize("name", ["metrics.png", "curve.png"])
def test_plot_never_writes_over_a_run_folders_own_files(runs, capsys, name):
    """`--out RUN/metrics.png` would put the plot's CSV over the run's metrics.csv."""
    run = runs[0]
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    assert main(["plot", str(run), "--out", str(run / name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "file of the run folder" in err
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


def test_plot_may_write_beside_a_run(runs, capsys):
    assert main(["plot", str(runs[0]), "--out", str(runs[0] / "returns.png")]) == 0
    assert (runs[0] / "returns.csv").is_file()


@pytest.mark.parametrize("name", ["sweep.png", "curves.png"])
def test_plot_never_writes_over_a_sweep_folders_own_files(runs, finished_sweep, tmp_path,
                                                          capsys, name):  # fmt: skip
    """`--out SWEEP/sweep.png` would replace the sweep's figure and its CSV, sweep.csv."""
    import shutil

    sweep = shutil.copytree(finished_sweep[0], tmp_path / "sweep")
    before = {p.name: p.read_bytes() for p in sweep.iterdir() if p.is_file()}
    assert main(["plot", str(runs[0]), "--out", str(sweep / name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "file of the sweep folder" in err, err
    assert {p.name: p.read_bytes() for p in sweep.iterdir() if p.is_file()} == before
    assert main(["plot", str(runs[0]), "--out", str(sweep / "returns.png")]) == 0  # beside it


def test_plot_never_writes_through_a_link_into_a_folders_own_files(runs, tmp_path, capsys):
    shard = make_run(tmp_path / "multi" / "shards" / "0", seed=0, num_seeds=1,
                     returns=lambda k, u, c: -1.0, steps_per_update=10, walls=[1.0])  # fmt: skip
    (runs[1] / "curve.png").write_bytes(b"the run's own curve")
    # The plot's PNG linked to a run's curve, its CSV linked to a shard's metrics.csv.
    for link, target in ((tmp_path / "plot.png", runs[1] / "curve.png"),
                         (tmp_path / "plot.csv", shard / "metrics.csv")):  # fmt: skip
        before = target.read_bytes()
        link.symlink_to(target)
        assert main(["plot", str(runs[0]), "--out", str(tmp_path / "plot.png")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "file of the run folder" in err, err
        assert target.read_bytes() == before
        link.unlink()
    assert main(["plot", str(runs[0]), "--out", str(shard / "metrics.png")]) == 2
    assert "file of the run folder" in capsys.readouterr().err


def test_plot_refuses_a_run_whose_config_json_was_edited(finished_run, tmp_path, capsys):
    """One env's curve under another env's name: refused, as eval and --resume refuse it."""
    import json
    import shutil

    run = shutil.copytree(finished_run, tmp_path / "run")
    config = json.loads((run / "config.json").read_text())
    config["env"] = "CartPole-v1"
    (run / "config.json").write_text(json.dumps(config))
    assert main(["plot", str(run), "--out", str(tmp_path / "plot.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "written for another config (fields differ: env)" in err
    assert not (tmp_path / "plot.png").exists()


def test_a_run_with_its_checkpoint_but_no_metrics_says_so(finished_sweep, tmp_path, capsys):
    """A sweep's run folder whose metrics.csv went missing (or was emptied) after training:
    the message names the missing file, not an update that never finished."""
    import shutil

    sweep, _ = finished_sweep
    group = shutil.copytree(sweep / "runs" / "all", tmp_path / "group")
    assert RunFolder(group).checkpoint_path.exists()
    (group / "metrics.csv").unlink()
    assert main(["plot", str(group), "--out", str(tmp_path / "a.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "metrics.csv" in err and "no update" not in err, err
    (group / "metrics.csv").write_text("")
    assert main(["plot", str(group), "--out", str(tmp_path / "b.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "metrics.csv" in err and "no update" not in err, err
    assert not (tmp_path / "a.png").exists() and not (tmp_path / "b.png").exists()


def test_plot_of_a_sweep_folder_draws_its_runs(finished_sweep, tmp_path, capsys):
    sweep, _ = finished_sweep
    out = tmp_path / "sweep_plot.png"
    assert main(["plot", str(sweep), "--out", str(out)]) == 0, capsys.readouterr().err
    _, curves = read_csv(tmp_path / "sweep_plot.csv")
    assert len(curves) == 4 and all(name.startswith("all ") for name in curves), curves
