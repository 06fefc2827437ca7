"""How long the test suite takes here: runs `pytest --durations=25` (plus any arguments given,
e.g. `--runslow -m slow` for the long tier) and writes `benchmarks/results/test_durations.md`
(or `test_durations_<name>.md` with `--name`): the machine, the command, its wall time, the
summary line and the 25 slowest steps.

    python benchmarks/test_durations.py
    python benchmarks/test_durations.py --name slow -- --runslow -m slow

Exits with pytest's own status, so a failing or empty suite is not a figure.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from jaxppo.system.machine import describe, machine_info  # noqa: E402

SUMMARY = re.compile(r"^=* ?(\d+ (passed|failed).*) in [\d.]+s.*$")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", default="", help="results/test_durations_<name>.md")
    parser.add_argument("pytest_args", nargs="*", help="after --: arguments for pytest")
    args = parser.parse_args()
    command = [sys.executable, "-m", "pytest", "--durations=25", "-q", "-p", "no:cacheprovider"]
    command += args.pytest_args
    start = time.perf_counter()
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - start
    lines = done.stdout.splitlines()
    summary = next((m.group(1) for m in map(SUMMARY.match, reversed(lines)) if m), "no summary")
    slowest = [line for line in lines if re.match(r"^\d+\.\d+s (call|setup|teardown) ", line)]
    shown = " ".join(["pytest", "--durations=25", *args.pytest_args])
    text = "\n".join(
        [
            f"# Test suite: `{shown}`",
            "",
            f"Machine: {describe(machine_info())}",
            "",
            f"Command: `python benchmarks/test_durations.py"
            f"{' --name ' + args.name if args.name else ''}"
            f"{' -- ' + ' '.join(args.pytest_args) if args.pytest_args else ''}`, "
            "from the repository root, in the environment it ran in.",
            "",
            f"Wall time: {wall / 60:.1f} minutes; pytest's summary: {summary}; exit status "
            f"{done.returncode}.",
            "",
            "The 25 slowest steps:",
            "",
            "```",
            *slowest[:25],
            "```",
            "",
        ]
    )
    name = f"test_durations_{args.name}.md" if args.name else "test_durations.md"
    out = REPO / "benchmarks" / "results" / name
    out.write_text(text)
    print(text)
    print(f"wrote {out.relative_to(REPO)}")
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
