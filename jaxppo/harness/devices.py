"""The `devices` rows: a run over 1 and over more devices, as whole cold processes, each
compared with the same agents on one device.

- agents split: `--num-seeds A --devices D`; equal means every agent's parameters are
  bit-identical to the one-device run's.
- data parallel: one agent, `--devices D --data-parallel`; its parameters' largest
  difference from the one-device run is recorded (float32 rounding: sums in another order).

On a CPU the devices are forced host devices (`XLA_FLAGS`) sharing its cores, so the rows
record what a CPU does with them, not what accelerators would.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from jaxppo.harness import report
from jaxppo.harness.scale import json_summary


def _flags(total_steps: int) -> list[str]:
    return ["--preset", "article", "--num-envs", "16", "--num-steps", "128",
            "--total-steps", str(total_steps), "--no-progress", "--json"]  # fmt: skip


def _train(args: list[str], devices: int, out: str) -> tuple[dict, np.ndarray, float]:
    """`(summary, parameters [A, P], wall s)` of one cold `jaxppo train` process."""
    from jaxppo.analysis.policy import load_run

    env = {
        **os.environ,
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
        "JAXPPO_COMPILE_CACHE": "0",  # cold: the compile counts
    }
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "jaxppo", "train", *args, "--out", out],
        capture_output=True, text=True, env=env, timeout=3600,
    )  # fmt: skip
    wall = time.perf_counter() - start
    if proc.returncode:
        raise RuntimeError(f"jaxppo train failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json_summary(proc.stdout), np.asarray(load_run(out).state.params), wall


def device_rows(
    total_steps: int, agents: tuple[int, ...] = (2, 4), devices: tuple[int, ...] = (1, 2)
) -> list[dict]:
    """One row per layout x device count x agents (`total_steps` env steps per agent)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("agents split", a, d) for a in agents for d in devices]
        cases += [("data parallel", 1, d) for d in devices]
        reference: dict[tuple[str, int], np.ndarray] = {}
        for i, (layout, count, where) in enumerate(cases):
            args = [*_flags(total_steps), "--num-seeds", str(count), "--devices", str(where)]
            if layout == "data parallel" and where > 1:
                args.append("--data-parallel")
            summary, params, wall = _train(args, max(devices), f"{tmp}/{i}")
            reference.setdefault((layout, count), params)  # the first device count: one
            same = reference[(layout, count)]
            rows.append(
                {
                    "layout": layout,
                    "devices": where,
                    "agents": count,
                    "wall_s": wall,
                    "compile_s": summary["compile_s"],
                    "steady_sps": summary["steady_sps"],
                    "sps": summary["total_env_steps"] / wall,
                    "agents_per_s": count / wall,
                    "bit_identical": bool(np.array_equal(params, same)),
                    "max_abs_diff": float(np.max(np.abs(params - same))),
                    "final_return": summary["final_return"],
                }
            )
    return rows


def device_table(rows: list[dict]) -> str:
    """The rows as Markdown (a parameter difference in two significant digits: it spans
    orders of magnitude)."""
    shown = [{**r, "max_abs_diff": f"{r['max_abs_diff']:.2g}"} for r in rows]
    return report.table(
        shown,
        [
            ("layout", "layout"),
            ("devices", "devices"),
            ("agents", "agents"),
            ("wall_s", "whole process s"),
            ("compile_s", "compile s"),
            ("steady_sps", "steady SPS"),
            ("agents_per_s", "agents / s"),
            ("final_return", "final return (IQM)"),
            ("bit_identical", "= one device, bit for bit"),
            ("max_abs_diff", "max abs Δ param"),
        ],
    )
