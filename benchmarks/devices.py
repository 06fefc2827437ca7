"""A run over several devices against one: agents split over the devices, and one agent's
envs split (data parallel), as whole cold processes of the article's workload (16 envs x 128).

Every row is compared with the same agents on one device: agents split must be bit-identical,
data parallel within float32 rounding. On a CPU the devices are forced host devices
(`XLA_FLAGS=--xla_force_host_platform_device_count=N` in each child process), which share
its cores: the rows say what a CPU does with them (correctness, and the cost of the split),
not what accelerators would.

    python benchmarks/devices.py [--total-steps 131072] [--agents 2,4] [--devices 1,2]

Writes `benchmarks/results/devices.md`, `.json` and `.png`, and prints the table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxppo.harness import report
from jaxppo.harness.devices import device_rows, device_table
from jaxppo.system.machine import describe, machine_info

RESULTS = Path(__file__).parent / "results"


def _counts(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in text.split(","))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--total-steps", type=int, default=131_072, help="env steps per agent")
    parser.add_argument("--agents", type=_counts, default=(2, 4), help="agent counts, split")
    parser.add_argument("--devices", type=_counts, default=(1, 2), help="device counts")
    args = parser.parse_args()
    info = machine_info()
    rows = device_rows(args.total_steps, args.agents, args.devices)
    flags = f"--xla_force_host_platform_device_count={max(args.devices)}"
    command = (
        f"python benchmarks/devices.py --total-steps {args.total_steps} "
        f"--agents {','.join(map(str, args.agents))} "
        f"--devices {','.join(map(str, args.devices))}"
    )
    lines = [
        "# Many devices: agents split, and one agent data parallel",
        "",
        f"Machine: {describe(info)}; each child process ran with `XLA_FLAGS={flags}`. "
        f"Written by `{command}`.",
        "",
        f"The article's workload (16 envs x 128 steps, {args.total_steps:,} env steps per "
        "agent), each row one whole cold process (compile cache off). *= one device* compares "
        "every agent's final parameters with the same agents trained on one device. Data "
        "parallel sums its gradients in another order: its parameters part from one "
        "device's by float32 rounding at first, and the parting grows over a run as any "
        "reordering's does, so it is compared by its largest parameter difference and its "
        "return. A CPU's forced devices share its cores: these rows say what a CPU does "
        "with them, not what accelerators would.",
        "",
        device_table(rows),
        "",
        "![steady SPS](devices.png)",
        "",
    ]
    labels = [f"{r['layout']}, {r['agents']} agent(s), {r['devices']} dev" for r in rows]
    report.write_result_files(
        RESULTS,
        "devices",
        lines,
        {"machine": info, "child_xla_flags": flags, "total_steps": args.total_steps, "rows": rows},
        (labels, [r["steady_sps"] for r in rows]),
        f"article workload, {args.total_steps:,} steps per agent: steady SPS, all agents",
        "env steps / s after compiling",
        log=False,
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
