"""Each command end to end as the process a user starts. `train`, `eval`, `sweep` and `plot`
run as processes in `test_classic_control.py`; here `bench` and `check`, each at sizes made
tiny by a patched plan (the script below is `python -c`: the patch is the test's, the
command is jaxppo's). What each command computes is tested in process where it lives."""

import json

from tests.launch import jaxppo

_BENCH = """
import sys
from jaxppo.bench import suite
from jaxppo.cli import main
suite.PLANS["quick"] = suite.Plan(2048, 1, (1,), (1,), (1, 4), 8, 2, False, 2048, 4096, 2048,
                                  env_ids=("CartPole-v1",))
suite.run = None  # --classic must not run the whole suite
sys.exit(main(["bench", "--quick", "--classic", "--out", sys.argv[1]]))
"""

_CHECK = """
import sys
from jaxppo.check import suite
from jaxppo.cli import main
suite.PLANS["quick"] = suite.CheckPlan(500, 2, 1000, 10, 20, 4096, 2, 2, False)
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
    assert "## Env only: CartPole-v1" in text  # every env's row: tests/bench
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
    report = (out / "report.md").read_text()
    for section in ("dynamics", "x64", "reset", "evaluation", "learning"):
        assert section in report.lower(), section
    assert (out / "learning_parity.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "eval_parity.png").read_bytes()[:4] == b"\x89PNG"
