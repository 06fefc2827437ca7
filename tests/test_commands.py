"""Each command end to end as the process a user starts: `train`, `eval`, `sweep` and `plot`
at the size of the shared finished run (whose program they load from the run's compile
cache), `bench` and `check` at sizes made tiny by a patched plan and preset (the script is
`python -c`: the patch is the test's, the command is jaxppo's). What each command computes
is tested in process where it lives."""

import json

from tests.helpers import TINY_RUN_FLAGS
from tests.launch import jaxppo


def test_train_eval_sweep_and_plot_as_processes(tmp_path, finished_run):
    run, sweep = tmp_path / "run", tmp_path / "sweep"
    done = jaxppo("train", *TINY_RUN_FLAGS, "--out", run)
    assert done.returncode == 0, done.stderr
    assert "trained 20,480 steps" in done.stdout and (run / "curve.png").is_file()
    done = jaxppo("eval", run, "--backend", "gymnasium", "--episodes", "3", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert [(r["seed"], r["episodes"]) for r in report["per_seed"]] == [(0, 3)]
    done = jaxppo(
        "sweep",
        *TINY_RUN_FLAGS,
        "--lr",
        "1e-3",
        "--num-seeds",
        "1",
        "--processes",
        "1",
        "--out",
        sweep,
    )
    assert done.returncode == 0, done.stderr
    assert "swept 1 combination x 1 seed; best by iqm: lr=0.001" in done.stdout
    assert (sweep / "sweep.md").is_file() and (sweep / "best.toml").is_file()
    (sweep_run,) = (sweep / "runs").iterdir()
    done = jaxppo("plot", run, sweep_run, "--out", tmp_path / "curves.png")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "curves.png").read_bytes()[:4] == b"\x89PNG"


_BENCH = """
import sys
from jaxppo.harness import suite
from jaxppo.cli import main
suite.PLANS["quick"] = suite.Plan(2048, 1, (1,), (1,), (1, 4), 8, 2, False, 2048, 4096, 2048,
                                  env_ids=("CartPole-v1",))
suite.run = None  # --classic must not run the whole suite
sys.exit(main(["bench", "--quick", "--classic", "--out", sys.argv[1]]))
"""

_CHECK = """
import dataclasses, sys
from jaxppo import presets
from jaxppo.check import suite
from jaxppo.cli import main
from jaxppo.check.x64 import X64Sizes
from tests.helpers import TINY_RUN
suite.PLANS["quick"] = suite.CheckPlan(500, 2, 1000, 10, 20, None, 2, 2,
                                       x64=X64Sizes(100, 2, 5, 10))
# Learning parity trains the env's preset for its own budget: the shared run's config, whose
# program the run's cache holds.
name = presets.preset_for_env("Pendulum-v1")
presets.PRESETS[name] = dataclasses.replace(presets.PRESETS[name], config=TINY_RUN)
sys.exit(main(["check", "--quick", "--run", sys.argv[1], "--out", sys.argv[2]]))
"""


def test_bench_as_a_process_writes_its_tables_and_plots(tmp_path):
    out = tmp_path / "bench"
    proc = jaxppo(out, code=_BENCH)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"results in {out}" in proc.stdout
    text = (out / "classic_quick.md").read_text()
    assert text.startswith("# jaxppo bench --quick --classic")
    assert "## CartPole-v1: jaxppo and its peers" in text and "## Training" not in text
    assert "## Env only: CartPole-v1" in text  # every env's row: tests/harness
    assert (out / "classic_cartpole_quick.png").read_bytes()[:4] == b"\x89PNG"
    assert not (out / "bench_quick.md").exists()
    saved = json.loads((out / "classic_quick.json").read_text())
    assert saved["cartpole"][0]["system"] == "jaxppo" and saved["machine"]["cores"]


def test_check_as_a_process_writes_its_report(tmp_path, finished_run):
    out = tmp_path / "check"
    proc = jaxppo(finished_run, out, code=_CHECK)
    # Two seeds of one update each decide no learning parity: the verdict is not the subject.
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert "jaxppo check: learning parity: 2 seeds on each backend ..." in proc.stderr  # progress
    report = (out / "report.md").read_text()
    for section in ("dynamics", "x64", "reset", "evaluation", "learning"):
        assert section in report.lower(), section
    assert (out / "learning_parity.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "eval_parity.png").read_bytes()[:4] == b"\x89PNG"
