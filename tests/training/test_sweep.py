"""`jaxppo sweep`: grids and random search in one compile, static groups, ranked reports."""

import csv
import json
import signal
import time
import tomllib

import numpy as np
import pytest

from jaxppo.analysis.policy import load_run
from jaxppo.cli import main
from jaxppo.config_files import load_toml
from jaxppo.errors import ConfigError
from jaxppo.presets import PRESETS
from jaxppo.training import sweep
from tests.helpers import SWEEP_FLAGS as TINY
from tests.launch import jaxppo, start


def test_grid_sweep_writes_ranked_reports(finished_sweep):
    out, printed = finished_sweep
    assert "swept 4 combinations x 2 seeds; best by iqm:" in printed
    assert "worst seed " in printed and " of 2 seeds >= -200" in printed
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and [int(r["rank"]) for r in rows] == [1, 2, 3, 4]
    iqms = [float(r["iqm"]) for r in rows]
    assert iqms == sorted(iqms, reverse=True)
    for r in rows:
        assert float(r["ci95_low"]) <= float(r["iqm"]) <= float(r["ci95_high"])
    assert {(r["lr"], r["ent_coef"]) for r in rows} == {
        ("0.0001", "0.0"), ("0.0001", "0.01"), ("0.001", "0.0"), ("0.001", "0.01")
    }  # fmt: skip
    assert "| 1 |" in (out / "sweep.md").read_text()
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    # One run folder holds all 4 x 2 agents: one compile.
    run = load_run(out / "runs" / "all")
    assert len(run.spec.members) == 8 and run.state.params.shape[0] == 8
    # best.toml is a ready config whose values are the best row's.
    best = load_toml(out / "best.toml")
    assert best["lr"] == pytest.approx(float(rows[0]["lr"]))
    assert best["ent_coef"] == pytest.approx(float(rows[0]["ent_coef"]))
    assert best["num_envs"] == 8 and best["hidden_sizes"] == [8]
    tomllib.loads((out / "best.toml").read_text())


def test_a_combination_trains_as_it_would_alone(tmp_path, finished_run):
    from jaxppo.config import HyperParams
    from jaxppo.training.trainer import train
    from tests.helpers import TINY_RUN

    # Alone, the combination runs the shared finished run's program (no compile of its own).
    combos = ((("lr", 1e-4),), (("lr", 1e-3),))
    swept = train(TINY_RUN, HyperParams(), seed=3, num_seeds=1, sweep=combos, processes=1,
                  out_dir=tmp_path / "s", progress=False)  # fmt: skip
    alone = train(TINY_RUN, HyperParams(lr=1e-3), seed=3, out_dir=tmp_path / "a", progress=False)
    assert swept.members == ((0, 3), (1, 3))
    index = swept.members.index((1, 3))
    np.testing.assert_array_equal(swept.state.params[index], alone.state.params[0])


def test_random_search_and_static_groups(tmp_path, capsys):
    out = tmp_path / "random"
    # 8 agents per static group, as in the finished sweep (num_envs=8) and the tests below:
    # the sweeps of this file share two programs.
    args = ["--lr", "1e-5:1e-2", "--clip-eps", "0.1,0.3", "--random", "4", "--num-envs", "4,8"]
    code = main(["sweep", *TINY, *args, "--num-seeds", "2", "--processes", "1", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert "2 static combinations, one compile each" in capsys.readouterr().out
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and {r["run"] for r in rows} == {"runs/num_envs=4", "runs/num_envs=8"}
    for r in rows:
        assert 1e-5 <= float(r["lr"]) <= 1e-2 and r["clip_eps"] in ("0.1", "0.3")
        assert r["num_envs"] == r["run"].rpartition("=")[2]


def test_a_sweep_over_memory_trains_each_cell_and_stores_its_state(tmp_path, capsys):
    out = tmp_path / "memory"
    args = ["--memory", "none,gru", "--lr", "1e-3,3e-3", "--num-seeds", "2", "--processes", "1"]
    assert main(["sweep", *TINY, *args, "--out", str(out)]) == 0, capsys.readouterr().err
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["run"] for r in rows} == {"runs/memory=none", "runs/memory=gru"} and len(rows) == 4
    gru = load_run(out / "runs" / "memory=gru")
    assert gru.config.memory == "gru" and gru.state.env.memory.shape[:2] == (4, 8)
    assert np.isfinite([float(r["iqm"]) for r in rows]).all()


def test_json_prints_the_ranked_results(tmp_path, capsys):
    out = tmp_path / "json"
    code = main(["sweep", *TINY, "--lr", "1e-4,1e-3", "--num-envs", "4,8", "--num-seeds", "4",
                 "--processes", "1", "--out", str(out), "--json", "--rank", "mean"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    data = json.loads(captured.out)  # stdout is the JSON alone
    assert data == json.loads((out / "results.json").read_text())
    assert data["format"] == 1 and data["sweep_dir"] == str(out)
    assert data["traced"] == ["lr"] and data["static"] == ["num_envs"] and data["num_seeds"] == 4
    results = data["results"]
    assert [r["rank"] for r in results] == [1, 2, 3, 4] and data["best"] == results[0]
    assert data["no_best"] is None and data["rank"] == "mean"
    assert json.loads((out / "sweep.json").read_text())["rank"] == "mean"  # the plan records it
    means = [r["mean"] for r in results]
    assert means == sorted(means, reverse=True)
    assert means == [pytest.approx(np.mean(r["final_returns"])) for r in results]
    assert data["threshold"]["value"] == -200.0 and "-200" in data["threshold"]["label"]
    assert {(r["static"]["num_envs"], r["hparams"]["lr"]) for r in results} == {
        (4, 1e-4), (4, 1e-3), (8, 1e-4), (8, 1e-3)
    }  # fmt: skip
    for r in results:
        assert r["run_dir"] == f"{out}/runs/num_envs={r['static']['num_envs']}"
        low, high = r["final_return_ci95"]
        assert low <= r["final_return_iqm"] <= high
        assert r["seeds"] == [0, 1, 2, 3] and len(r["final_returns"]) == 4 and r["wall_s"] > 0


def test_a_static_only_sweep_goes_under_runs_with_a_full_table(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["sweep", *TINY, "--num-envs", "4,8", "--num-seeds", "8", "--processes", "1"])
    assert code == 0, capsys.readouterr().err
    (out,) = (tmp_path / "runs").glob("sweep__*")  # tensorboard --logdir runs shows it
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["num_envs=4", "num_envs=8"]
    table = (out / "sweep.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| rank"))
    assert "|  |" not in table and "group" not in header and "| num_envs |" in header
    assert "Best: num_envs=" in table
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "curves.png").read_bytes()[:4] == b"\x89PNG"


def test_a_sweep_that_finishes_no_episode_names_no_best(tmp_path, capsys):
    # 4 updates of 32 steps: each env runs 128 steps, Pendulum's episodes last 200. 2 x 4
    # agents of 8 envs: the finished sweep's program, loaded from the cache.
    out = tmp_path / "short"
    code = main(["sweep", *TINY, "--total-steps", "1024", "--lr", "1e-4,1e-3", "--num-seeds",
                 "4", "--processes", "1", "--out", str(out)])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    line = captured.out.strip().splitlines()[-1]
    assert "best:" not in captured.out
    assert "no best combination: no agent finished an episode" in line and "128 steps" in line
    assert "No best combination" in (out / "sweep.md").read_text()
    assert not (out / "best.toml").exists()
    with (out / "sweep.csv").open() as f:
        assert [r["rank"] for r in csv.DictReader(f)] == ["", ""]  # nothing ranked
    data = json.loads((out / "results.json").read_text())
    assert data["best"] is None and data["no_best"].startswith("no best combination")
    assert [r["final_return_iqm"] for r in data["results"]] == [None, None]


def test_ranges_are_log_uniform_when_they_span_a_decade():
    rng = np.random.default_rng(0)
    wide, narrow = sweep.Range(1e-5, 1e-1), sweep.Range(0.1, 0.3)
    assert wide.log_uniform and not narrow.log_uniform
    logs = np.log10([wide.sample(rng) for _ in range(4000)])
    assert abs(np.median(logs) - (-3.0)) < 0.1  # uniform in log space: median at the middle


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--lr", "1e-4,abc"], "comma-separated numbers"),
        (["--lr", "1e-3:1e-4"], "lo < hi"),
        (["--lr", "1e-5:1e-2"], "needs --random"),
        (["--lr=-1,1e-3"], "lr must be"),
        (["--num-envs", "4,x"], "num-envs"),
        ([], "name at least one field"),
        (["--lr", "1e-4", "--hidden-sizes", "100000,100000/8"], "GiB"),
        (["--lr", "1e-4", "--num-envs", "16,16"], "num_envs lists 16 twice"),
        (["--lr", "1e-4,3e-4,1e-4"], "lr lists 0.0001 twice"),
        (["--lr", "1e-4,3e-4", "--rank", "median"], "invalid choice: 'median'"),
    ],
)
def test_bad_sweeps_are_one_line(tmp_path, capsys, args, message):
    assert main(["sweep", *TINY, *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_the_hidden_sizes_help_agrees_with_the_description(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "hidden sizes: 64,64/128,128" in text
    assert "e.g. 64,64/128,128" in text and "e.g. 64,64 " not in text


@pytest.mark.parametrize("kind", ["current", "file", "full"])
def test_a_sweep_folder_must_be_new_and_named(tmp_path, capsys, monkeypatch, kind):
    monkeypatch.chdir(tmp_path)
    out = {"current": "", "file": "taken.txt", "full": "full"}[kind]
    (tmp_path / "taken.txt").write_text("not a folder\n")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.md").write_text("mine\n")
    assert main(["sweep", *TINY, "--lr", "1e-4,3e-4", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "sweep folder" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full", "taken.txt"]  # nothing added
    assert (tmp_path / "taken.txt").read_text() == "not a folder\n"


def test_plan_validates_every_combination():
    preset = PRESETS["article"]
    with pytest.raises(ConfigError, match="gamma"):
        sweep.plan(preset.config, preset.hparams, {"gamma": [0.9, 1.5]}, {})


@pytest.mark.integration
def test_combinations_split_over_processes_merge_in_the_runs_numbering(tmp_path):
    # Two combinations x one seed over two processes: each process trains one combination,
    # numbered 0 in its own shard; the merged run must number them 0 and 1 and keep each
    # combination's own results (this crashed after training, then broke eval and resume).
    out = tmp_path / "split"
    done = jaxppo("sweep", *TINY, "--lr", "1e-4,3e-4", "--num-seeds", "1", "--processes", "2",
                  "--out", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    folder = out / "runs" / "all"
    with (folder / "metrics.csv").open() as f:
        merged = list(csv.DictReader(f))
    assert sorted({r["combo"] for r in merged}) == ["0", "1"]
    for combo in (0, 1):
        with (folder / "shards" / str(combo) / "metrics.csv").open() as f:
            own = [r["policy_loss"] for r in csv.DictReader(f)]
        assert [r["policy_loss"] for r in merged if r["combo"] == str(combo)] == own
    run = load_run(folder)
    assert [m.combo for m in run.spec.members] == [0, 1]
    assert run.state.params.shape[0] == 2
    evaluated = jaxppo("eval", folder, "--episodes", "2")
    assert evaluated.returncode == 0, evaluated.stderr


# --- interrupted and resumed ---------------------------------------------------------------

# Two static groups, long enough (1280 and 640 updates) that a signal sent once the first
# group's run holds a checkpoint lands while the sweep is still training.
RESUMABLE = [
    "--preset", "article", "--total-steps", "163840", "--num-envs", "4,8", "--num-steps", "32",
    "--minibatch-size", "64", "--num-epochs", "1", "--hidden-sizes", "8", "--lr", "1e-4,1e-3",
    "--num-seeds", "1", "--processes", "1", "--no-progress",
]  # fmt: skip


def _ranked(out):
    """sweep.csv without the wall times (which no two runs share)."""
    with (out / "sweep.csv").open() as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


@pytest.mark.integration
def test_an_interrupted_sweep_resumes_to_the_uninterrupted_ranking(tmp_path):
    out = tmp_path / "cut"
    proc = start("sweep", *RESUMABLE, "--out", out, stdout=False)
    checkpoint = out / "runs" / "num_envs=4" / "checkpoint.msgpack"
    deadline = time.time() + 300
    while not checkpoint.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"jaxppo sweep --resume {out}" in lines[0] and "sweep interrupted in group" in lines[0]
    assert (out / "sweep.json").is_file() and not (out / "sweep.md").exists()

    again = jaxppo("sweep", *RESUMABLE, "--out", out)  # the same command: refused
    assert again.returncode == 2 and f"jaxppo sweep --resume {out}" in again.stderr
    resumed = jaxppo("sweep", "--resume", out, "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    assert "best by iqm: " in resumed.stdout and "resuming its run" in resumed.stdout
    for name in ("sweep.md", "sweep.csv", "sweep.png", "curves.png", "best.toml"):
        assert (out / name).is_file(), name

    straight = tmp_path / "straight"
    done = jaxppo("sweep", *RESUMABLE, "--out", straight)
    assert done.returncode == 0, done.stderr
    assert _ranked(out) == _ranked(straight) and len(_ranked(out)) == 4
    assert (out / "best.toml").read_text() == (straight / "best.toml").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--lr", "1e-3"], "drop --lr"),
        (["--num-seeds", "2", "--out", "x"], "drop --num-seeds, --out"),
        (["--num-envs", "4,8"], "drop --num-envs"),
        (["--rank", "worst"], "drop --rank"),
    ],
)
def test_resume_takes_no_sweep_flags(tmp_path, capsys, args, message):
    assert main(["sweep", "--resume", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "sweep.json" in err


def test_a_resumed_sweep_ranks_as_its_plan_says(finished_sweep, tmp_path, capsys):
    """The ranking is part of the plan: resuming a finished sweep whose plan says `worst`
    rewrites its reports ranked by the worst seed; a plan from before `--rank` ranks by the
    IQM; a plan naming another ranking is one line."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(finished_sweep[0], out)
    plan = json.loads((out / "sweep.json").read_text())
    for rank, key in (("worst", "worst"), (None, "final_return_iqm")):
        if rank is None:
            del plan["rank"]
        else:
            plan["rank"] = rank
        (out / "sweep.json").write_text(json.dumps(plan))
        assert main(["sweep", "--resume", str(out), "--no-progress"]) == 0
        assert f"best by {rank or 'iqm'}:" in capsys.readouterr().out
        results = json.loads((out / "results.json").read_text())["results"]
        scores = [r[key] for r in results]
        assert scores == sorted(scores, reverse=True)
        assert [r["worst"] for r in results] == [min(r["final_returns"]) for r in results]
    plan["rank"] = "median"
    (out / "sweep.json").write_text(json.dumps(plan))
    assert main(["sweep", "--resume", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "rank must be one of iqm, worst, mean" in err


def test_resume_of_a_folder_without_a_sweep_is_one_line(tmp_path, capsys):
    (tmp_path / "sweep.json").write_text("{not json")
    for folder, message in ((tmp_path / "none", "no such folder"), (tmp_path, "not valid JSON")):
        assert main(["sweep", "--resume", str(folder)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, err


def test_eval_of_a_sweeps_run_reports_each_combination(finished_sweep, capsys):
    out, _ = finished_sweep
    run = out / "runs" / "all"
    assert main(["eval", str(run), "--episodes", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["across_seeds"] is None  # no spread pooled over different combinations
    combos = [entry["combination"] for entry in data["per_combination"]]
    assert len(combos) == 4 and {"lr": 1e-3, "ent_coef": 0.01} in combos
    assert all(entry["across_seeds"]["seeds"] == 2 for entry in data["per_combination"])
    assert [e["combination"] for e in data["per_seed"]].count(combos[0]) == 2
    assert main(["eval", str(run), "--episodes", "1"]) == 0
    text = capsys.readouterr().out
    assert "  ent_coef=0.01 lr=0.001:\n    seed 0: mean return" in text, text
