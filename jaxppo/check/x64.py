"""The check's x64 sections in a process of their own (x64 is process-wide): how much they
check, how the check starts and reads that process, and the process itself
(`python -m jaxppo.check.x64`), which prints its sections as one JSON line."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

from jaxppo.check.parity import (
    DEFAULT_ENV_ID,
    Section,
    dynamics,
    evaluation_parity,
    policy_functions,
)


class X64Sizes(NamedTuple):
    """How much the x64 process checks: dynamics cases and episodes, and (given a run) the
    evaluation's injected starts and episodes."""

    num_cases: int
    num_episodes: int
    injected_starts: int
    eval_episodes: int

    def flags(self) -> list[str]:
        """These sizes as `main`'s flags."""
        return [f"--{name.replace('_', '-')}={value}" for name, value in self._asdict().items()]


def start(
    run_dir: Path | None,
    sizes: X64Sizes,
    env_kwargs=(),
    env_id: str = DEFAULT_ENV_ID,
) -> subprocess.Popen:
    """Starts the x64 sections in a process of their own (x64 is process-wide), which runs
    beside this one's float32 sections; `sections` collects them."""
    env = {**os.environ, "JAX_ENABLE_X64": "1"}
    cmd = [sys.executable, "-P", "-m", "jaxppo.check.x64", *([str(run_dir)] if run_dir else [])]
    cmd += ["--env", env_id, *sizes.flags()]
    if env_kwargs:
        cmd += ["--env-kwargs", ",".join(f"{k}={v}" for k, v in env_kwargs)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def sections(proc: subprocess.Popen) -> list[Section]:
    """The started x64 process's sections, once it has finished (one failed section if it
    failed, with its last line of stderr)."""
    stdout, stderr = proc.communicate()
    if proc.returncode != 0:
        tail = stderr.strip().splitlines()[-1:] or ["no output"]
        return [Section("x64 parity", False, {"error": tail[0]})]
    return [Section(**d) for d in json.loads(stdout.strip().splitlines()[-1])]


def main(argv: list[str]) -> None:
    """x64 sections as JSON (run with JAX_ENABLE_X64=1): `python -m jaxppo.check.x64
    [RUN_DIR] --num-cases N --num-episodes N --injected-starts N --eval-episodes N [--env ID]
    [--env-kwargs g=9.81,...]`."""
    import argparse

    from jaxppo.envs.kwargs import parse_env_kwargs

    parser = argparse.ArgumentParser(prog="python -m jaxppo.check.x64")
    parser.add_argument("run_dir", nargs="?")
    for name in X64Sizes._fields:
        parser.add_argument("--" + name.replace("_", "-"), type=int, required=True)
    parser.add_argument("--env", default=DEFAULT_ENV_ID)
    parser.add_argument("--env-kwargs", type=parse_env_kwargs, default=())
    args = parser.parse_args(argv)
    on_env = {"env_kwargs": args.env_kwargs, "env_id": args.env}
    sections = [dynamics(args.num_cases, args.num_episodes, **on_env)]
    if args.run_dir:
        sections.append(
            evaluation_parity(
                policy_functions(args.run_dir),
                num_injected=args.injected_starts,
                num_episodes=args.eval_episodes,
                **on_env,
            )
        )
    for section in sections:
        section.data = {}
    print(json.dumps([dataclasses.asdict(s) for s in sections], default=float))


if __name__ == "__main__":
    main(sys.argv[1:])
