"""gymnax's envs in one jit: jaxppo's gymnax presets against rejax's PPO on the same env.

For each of jaxppo's gymnax presets (`gymnax-catch`, `gymnax-four-rooms`, `gymnax-breakout`),
one whole `jaxppo train --preset P` process (compilation cache off) and one whole rejax process with
the preset's hyperparameters as far as rejax takes them (`jaxppo.harness.peers.rejax_flags`;
`benchmarks/peers/rejax_ppo.py` lists what it cannot take), on the same env and steps. The
return is each side's own evaluation after training: jaxppo's `jaxppo eval RUN` (100
deterministic episodes on jaxppo's env), rejax's own final evaluation (128 stochastic
episodes): gymnasium has no twin of these envs to play both in. rejax 0.1.3 has no
convolutional torso, so MinAtar's grids reach its MLPs flattened; for `gymnax-breakout` a third
row trains jaxppo with `--torso mlp` too, so the table separates the torso from the trainer.

    bash benchmarks/peers/setup.sh rejax
    python benchmarks/gymnax_bench.py

Writes `benchmarks/results/gymnax_bench.md`, `.json` and `.png` and prints the table.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from jaxppo.harness import report
from jaxppo.harness.peers import PeerRun, find_peers_dir, rejax_flags, run_peer
from jaxppo.presets import get_preset
from jaxppo.system.machine import describe, machine_info

RESULTS = Path(__file__).parent / "results"
PRESETS = ("gymnax-catch", "gymnax-four-rooms", "gymnax-breakout")
# The presets whose grids jaxppo reads with a CNN: also trained with `--torso mlp`, as rejax's.
GRID_PRESETS = ("gymnax-breakout",)


def _jaxppo(*args: str) -> str:
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": "0"}
    command = [sys.executable, "-m", "jaxppo", *args]
    return subprocess.run(command, capture_output=True, text=True, env=env, check=True).stdout


def jaxppo_row(preset: str, work: Path, *flags: str) -> dict:
    run = work / (preset + "".join(flags))
    start = time.perf_counter()
    summary = json.loads(
        _jaxppo("train", "--preset", preset, *flags, "--json", "--no-progress", "--out", str(run))
    )
    process_s = time.perf_counter() - start
    evaluation = json.loads(_jaxppo("eval", str(run), "--json"))["per_seed"][0]
    return {
        "system": " ".join(("jaxppo", *flags)),
        "steps": summary["env_steps"],
        "process_s": process_s,
        "compile_s": summary["compile_s"],
        "steady_sps": summary["steady_sps"],
        "return": evaluation["mean_return"],
        "return_of": "100 deterministic episodes, jaxppo's env",
    }


def rejax_row(preset: str, peers: Path) -> dict:
    p = get_preset(preset)
    steps = ("--total-steps", str(p.config.total_steps))
    row = run_peer(
        peers, PeerRun("rejax", "rejax_ppo.py", (*rejax_flags(p.config, p.hparams), *steps))
    )
    if "error" in row:
        return row
    return {
        **row,
        "return": row["final_eval_return"],
        "return_of": "rejax's own final evaluation (128 stochastic episodes)",
    }


def main() -> None:
    info = machine_info()
    work = Path(tempfile.mkdtemp(prefix="jaxppo-gymnax-bench-"))
    peers = find_peers_dir()
    rows = []
    for preset in PRESETS:
        env = get_preset(preset).config.env
        ours = jaxppo_row(preset, work)
        group = [ours]
        if preset in GRID_PRESETS:
            group.append(jaxppo_row(preset, work, "--torso", "mlp"))
        group.append(rejax_row(preset, peers))
        for row in group:
            row.update(preset=preset, env=env)
            if "error" not in row:
                row["process_vs_jaxppo"] = row["process_s"] / ours["process_s"]
                row["sps_vs_jaxppo"] = ours["steady_sps"] / row["steady_sps"]
        rows += group
    ok = [r for r in rows if "error" not in r]
    columns = [
        ("env", "env"),
        ("system", "system"),
        ("steps", "env steps"),
        ("process_s", "whole process s"),
        ("process_vs_jaxppo", "x jaxppo's"),
        ("compile_s", "compile s"),
        ("steady_sps", "steady SPS"),
        ("sps_vs_jaxppo", "jaxppo is x faster (steady)"),
        ("return", "return after training"),
    ]
    errors = [f"{r['system']} on {r['env']}: {r['error']}" for r in rows if "error" in r]
    lines = [
        "# gymnax's envs: jaxppo's presets and rejax's PPO (whole processes)",
        "",
        f"Machine: {describe(info)}. Written by `python benchmarks/gymnax_bench.py`.",
        "",
        "jaxppo: `jaxppo train --preset P` (compilation cache off), return of `jaxppo eval "
        "RUN` (100 deterministic episodes on jaxppo's env). rejax 0.1.3 (its own venv, gymnax "
        "0.0.9): the same preset's hyperparameters as far as rejax takes them, return of its "
        "own final evaluation (128 stochastic episodes).",
        "",
        report.table(ok, columns),
        "",
        *([f"Not run: {'; '.join(errors)}", ""] if errors else []),
        "![whole process](gymnax_bench.png)",
        "",
    ]
    report.write_result_files(
        RESULTS,
        "gymnax_bench",
        lines,
        {"machine": info, "rows": rows},
        (
            [f"{r['system']} {r['env'].removeprefix('gymnax:')}" for r in ok],
            [r["process_s"] for r in ok],
        ),
        "gymnax envs, whole process",
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
