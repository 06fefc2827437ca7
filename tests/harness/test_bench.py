"""A smoke test of the benchmark code at tiny sizes (no timing is asserted)."""

import json
from pathlib import Path

import numpy as np
import pytest

from jaxppo import envs
from jaxppo.harness import env_only, peers, report, scale, suite, training
from jaxppo.presets import PRESETS


def test_env_only_throughputs_are_positive():
    assert env_only.jaxppo_steps_per_second(4, 8, repeats=1) > 0
    assert env_only.gymnasium_steps_per_second(2, 4) > 0
    gymnax = env_only.gymnax_steps_per_second(4, 8, repeats=1)
    assert gymnax is None or gymnax > 0


def test_measure_training_reports_compile_and_sps():
    import dataclasses

    config = dataclasses.replace(
        PRESETS["article"].config, num_envs=4, num_steps=64, hidden_sizes=(8, 8), num_epochs=1
    )
    row = training.measure(config, PRESETS["article"].hparams, num_seeds=2, updates=2)
    assert row["compile_s"] > 0 and row["steady_sps"] > 0
    assert row["per_seed_sps"] == pytest.approx(row["steady_sps"] / 2)


@pytest.mark.integration  # two real processes meeting at a barrier
def test_measure_processes_meets_at_a_barrier_and_reports_sps():
    import dataclasses

    config = dataclasses.replace(
        PRESETS["article"].config, num_envs=2, num_steps=32, hidden_sizes=(4,), num_epochs=1
    )
    row = training.measure_processes(
        config, PRESETS["article"].hparams, num_seeds=2, updates=1, processes=2
    )
    assert set(row) == {"num_seeds", "processes", "compile_s", "steady_sps", "per_seed_sps"}
    assert row["processes"] == 2 and row["compile_s"] > 0 and row["steady_sps"] > 0
    assert row["per_seed_sps"] == pytest.approx(row["steady_sps"] / 2)


def test_missing_peer_venv_is_reported_not_raised(tmp_path):
    (tmp_path / "setup.sh").write_text("")
    row = peers.run_peer(tmp_path, peers.PeerRun("torch", "torch_article.py", ()))
    assert "no venv" in row["error"]


@pytest.mark.slow  # every bench row at a tiny size: one compile per row
def test_suite_renders_tables_and_plots(tmp_path, monkeypatch):
    tiny = suite.Plan(2048, 1, (1, 2), (1, 2), (1, 4), 8, 2, False, 2048, 4096, 2048)
    monkeypatch.setitem(suite.PLANS, "quick", tiny)
    # The rows' own commands are tested where they live (tests/training); here, the tables.
    monkeypatch.setattr(
        training,
        "measure_processes",
        lambda config, hparams, n, updates, processes=None: {
            **training.measure(config, hparams, n, updates),
            "processes": processes,
        },
    )
    fake = {"wall_s": 2.0, "steps": 4096, "sps": 2048.0, "steady_sps": 4000.0}
    monkeypatch.setattr(suite, "_brax_rows", lambda plan: [])
    monkeypatch.setattr(
        scale,
        "command_seed_rows",
        lambda steps, seeds: [{"layout": "jaxppo train, whole commands", "num_seeds": 1,
                               "steady_sps": 900.0, "per_seed_sps": 900.0}],
    )  # fmt: skip
    monkeypatch.setattr(scale, "sweep_row", lambda steps: {**fake, "what": "sweep"})
    monkeypatch.setattr(
        scale,
        "distributed_rows",
        lambda steps: [{**fake, "what": "1 process"}, {**fake, "what": "2", "vs_one_process": 1.0}],
    )
    peers_json = tmp_path / "peers.json"
    peers_json.write_text(
        json.dumps(
            [
                {
                    "system": "article PyTorch (1 thread)",
                    "layout": "1 env x 2048",
                    "steps": 2048,
                    "process_s": 10.0,
                    "compile_s": 0.0,
                    "steady_sps": 300.0,
                },
                {"system": "rejax", "layout": "x", "error": "no venv"},
                {
                    "system": "Stable-Baselines3 PPO (1 thread)",
                    "env": "CartPole-v1",
                    "layout": "8 env x 32",
                    "steps": 2048,
                    "process_s": 9.0,
                    "compile_s": 1.0,
                    "train_s": 6.0,
                    "steady_sps": 340.0,
                    "eval_mean": 500.0,
                    "eval_s": 2.0,
                },
                {"system": "sbx", "env": "CartPole-v1", "layout": "y", "error": "no venv"},
            ]
        )
    )
    text = suite.run("quick", tmp_path / "out", peers_json=peers_json, progress=False)
    assert "| jaxppo | 1 env x 2048 |" in text and "article PyTorch" in text
    assert "Peers not run: rejax" in text
    assert "## CartPole-v1: jaxppo and its peers" in text and "Peers not run: sbx" in text
    for env_id in envs.registered_ids():
        assert f"## Env only: {env_id}" in text
    if not any(
        r["gymnax_sps"]
        for r in json.loads((tmp_path / "out" / "bench_quick.json").read_text())["env_only"]
    ):
        assert "gymnax is not installed (pip install -e '.[bench]')" in text
    for name in (
        "bench_quick.md",
        "bench_quick.json",
        "training_sps_quick.png",
        "scaling_seeds_quick.png",
        "scaling_envs_quick.png",
        "env_only_quick.png",
        "env_only_CartPole-v1_quick.png",
        "cartpole_quick.png",
    ):
        assert (tmp_path / "out" / name).is_file(), name
    saved = json.loads((tmp_path / "out" / "bench_quick.json").read_text())
    assert saved["machine"]["cores"] and saved["machine"]["jax"]
    speedups = [r["jaxppo_speedup"] for r in saved["training"]]
    assert all(np.isfinite(s) for s in speedups)
    ours, sb3 = saved["cartpole"]
    assert ours["system"] == "jaxppo" and sb3["system"].startswith("Stable-Baselines3")
    batch = PRESETS["cartpole"].config.batch_size
    assert ours["steps"] == min(2048, PRESETS["cartpole"].config.total_steps) // batch * batch
    assert ours["process_s"] > 0 and ours["steady_sps"] > 0
    assert ours["eval_episodes"] == 100 and ours["eval_backend"] == "gymnasium"
    assert 1 <= ours["eval_mean"] <= 500 and ours["machine"]["jax"]
    assert ours["process_vs_jaxppo"] == pytest.approx(1.0) and ours["sps_vs_jaxppo"] == 1.0
    assert sb3["train_process_s"] == 7.0  # its in-process evaluation left out
    assert sb3["process_vs_jaxppo"] == pytest.approx(7.0 / ours["train_process_s"])
    assert [r["system"] for r in saved["cartpole_peer_errors"]] == ["sbx"]
    assert {r["env"] for r in saved["env_only"]} == set(envs.registered_ids())
    assert all(r["jaxppo_sps"] > 0 and r["gymnasium_sps"] > 0 for r in saved["env_only"])


def test_table_formats_numbers():
    text = report.table(
        [{"a": 12345.6, "b": 1.234, "c": None}], [("a", "A"), ("b", "B"), ("c", "C")]
    )
    assert "12,346" in text and "1.2" in text and "—" in text


def test_bench_writes_outside_the_committed_results_by_default(monkeypatch, tmp_path, capsys):
    from jaxppo.cli import main
    from jaxppo.harness import suite

    seen = []
    monkeypatch.setattr(suite, "run", lambda mode, out, peers: seen.append(out) or "table")
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--quick"]) == 0
    assert seen[0].parts[0] == "bench-results" and len(seen[0].parts) == 2
    assert f"results in {seen[0]}" in capsys.readouterr().out
    assert main(["bench", "--quick", "--out", "mine"]) == 0
    assert seen[1] == Path("mine")


def test_command_seed_rows_difference_two_run_lengths(monkeypatch):
    """Steady SPS of whole commands: N * S / (wall(2S) - wall(S)), fixed costs cancelling."""
    calls = []

    def whole_process(args, cache_dir):
        steps = int(args[args.index("--total-steps") + 1])
        seeds = int(args[args.index("--num-seeds") + 1])
        calls.append((steps, seeds, cache_dir))
        return {"process_s": 5.0 + seeds * steps / 1000.0}  # 5 s fixed, 1000 SPS per seed

    monkeypatch.setattr(training, "whole_process", whole_process)
    rows = scale.command_seed_rows(2048, seeds=(1, 4))
    assert calls == [(2048, 1, None), (4096, 1, None), (2048, 4, None), (4096, 4, None)]
    assert [r["steady_sps"] for r in rows] == pytest.approx([1000.0, 1000.0])
    assert rows[1]["vs_one_seed_own"] == pytest.approx(1.0)


def test_quick_is_a_first_look_that_says_what_it_leaves_out(tmp_path, monkeypatch):
    """`--quick` runs the headline rows alone (no row is measured here: every measuring
    function is a stand-in recording what it was asked for)."""
    asked = []

    def whole_process(args, cache_dir, run_dir=None):
        asked.append(("process", tuple(args)))
        return {"process_s": 9.0, "steps": 65_536, "compile_s": 4.0, "train_s": 5.0,
                "steady_sps": 50_000.0, "final_return": -900.0}  # fmt: skip

    def measure_processes(config, hparams, n, updates, processes=None):
        asked.append(("seeds", config.seed_layout, n, processes))
        return {"num_seeds": n, "processes": processes, "compile_s": 1.0,
                "steady_sps": 40_000.0 * n, "per_seed_sps": 40_000.0}  # fmt: skip

    def refused(*args, **kwargs):
        raise AssertionError("--quick measured a --full-only row")

    monkeypatch.setattr(training, "whole_process", whole_process)
    monkeypatch.setattr(training, "measure_processes", measure_processes)
    monkeypatch.setattr(training, "measure", refused)
    for name in ("sweep_row", "distributed_rows", "tensorboard_cost", "command_seed_rows"):
        monkeypatch.setattr(scale, name, refused)
    monkeypatch.setattr(suite, "_brax_rows", refused)
    monkeypatch.setattr(
        suite,
        "_classic_rows",
        lambda plan, saved, info, progress: {
            "cartpole": [], "cartpole_peer_errors": [], "env_only": [],
        },
    )  # fmt: skip
    text = suite.run("quick", tmp_path / "out", progress=False)
    # Two layouts, cold then warm; map seeds on one core, then one process per core.
    assert [a[0] for a in asked[:4]] == ["process"] * 4
    cores = len(scale.available_cores())
    expected = [("seeds", "map", 1, 1), ("seeds", "map", 2, 1)]
    if cores == 2:
        expected.append(("seeds", "map", 2, 2))
    assert asked[4:] == expected
    assert "Not measured: `jaxppo bench --full` only" in text
    saved = json.loads((tmp_path / "out" / "bench_quick.json").read_text())
    assert [r["compile_s"] for r in saved["training"]] == [4.0, 4.0]  # the cold process's
    assert "sweep" not in saved and "num_envs" not in saved
    assert (tmp_path / "out" / "scaling_seeds_quick.png").is_file()
    assert not (tmp_path / "out" / "scaling_envs_quick.png").exists()
