"""Running the peer trainers (scripts in `benchmarks/peers/`, each in its own venv).

The peers are not importable from jaxppo (their pins clash); each runs as a subprocess of its
venv's Python and prints one JSON line. The whole-process wall time is measured here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple


class PeerRun(NamedTuple):
    name: str  # venv folder and script stem
    script: str
    args: tuple[str, ...]


def peer_runs(total_steps: int) -> list[PeerRun]:
    steps = ("--total-steps", str(total_steps))
    return [
        PeerRun("torch", "torch_article.py", steps),
        PeerRun("rejax", "rejax_ppo.py", ("--num-envs", "1", "--num-steps", "2048", *steps)),
        PeerRun("rejax", "rejax_ppo.py", ("--num-envs", "16", "--num-steps", "128", *steps)),
        PeerRun("brax", "brax_ppo.py", ("--num-envs", "1", *steps)),
        PeerRun("brax", "brax_ppo.py", ("--num-envs", "16", *steps)),
        PeerRun("sb3", "sb3_ppo.py", ("--num-envs", "1", "--num-steps", "2048", *steps)),
        PeerRun("sb3", "sb3_ppo.py", ("--num-envs", "16", "--num-steps", "128", *steps)),
        PeerRun("sbx", "sbx_ppo.py", ("--num-envs", "1", "--num-steps", "2048", *steps)),
        PeerRun("sbx", "sbx_ppo.py", ("--num-envs", "16", "--num-steps", "128", *steps)),
    ]


def rejax_flags(config, hparams) -> tuple[str, ...]:
    """`rejax_ppo.py` flags for a jaxppo `Config` and `HyperParams` (concrete floats): what
    rejax can take of them. Not expressible there (its docstring lists rejax's own choices):
    a shared torso, global-norm clipping, reward_scale, truncation bootstrapping."""
    flags = [
        "--env",
        config.env.removeprefix("gymnax:"),  # rejax names gymnax's envs by gymnax's own ids
        "--num-envs",
        str(config.num_envs),
        "--num-steps",
        str(config.num_steps),
        "--minibatch-size",
        str(config.minibatch_size),
        "--num-epochs",
        str(config.num_epochs),
        "--hidden-sizes",
        ",".join(str(h) for h in config.hidden_sizes),
        "--activation",
        config.activation,
    ]
    for name in ("lr", "gamma", "gae_lambda", "clip_eps", "ent_coef", "vf_coef", "max_grad_norm"):
        flags += ["--" + name.replace("_", "-"), repr(float(getattr(hparams, name)))]
    if config.anneal_lr:
        flags.append("--anneal-lr")
    if config.normalize_obs:
        flags.append("--normalize-obs")
    return tuple(flags)


def cartpole_peer_runs(total_steps: int, preset) -> list[PeerRun]:
    """The CartPole-v1 peers: rejax with jaxppo's `preset` (a `config.Preset`) as flags; SB3
    and SBX with rl-zoo's tuned CartPole-v1 hyperparameters (their scripts' own). Each ends
    with 100 deterministic gymnasium episodes (`--eval`)."""
    steps = ("--total-steps", str(total_steps))
    env = ("--env", "CartPole-v1")
    return [
        PeerRun(
            "rejax", "rejax_ppo.py", (*rejax_flags(preset.config, preset.hparams), *steps, "--eval")
        ),
        PeerRun("sb3", "sb3_ppo.py", (*env, *steps, "--eval")),
        PeerRun("sbx", "sbx_ppo.py", (*env, *steps, "--eval")),
    ]


def find_peers_dir(start: Path | None = None) -> Path | None:
    """`benchmarks/peers` of the source checkout (or under the current folder)."""
    candidates = [
        Path.cwd() / "benchmarks" / "peers",
        Path(__file__).resolve().parents[2] / "benchmarks" / "peers",
    ]
    if start is not None:
        candidates.insert(0, start)
    return next((c for c in candidates if (c / "setup.sh").is_file()), None)


def peer_python(peers_dir: Path, name: str) -> Path:
    """The Python of peer `name`'s venv (it may not exist: `setup.sh NAME` builds it)."""
    return peers_dir / ".venvs" / name / "bin" / "python"


def setup_command(peers_dir: Path, name: str) -> str:
    """The command that builds peer `name`'s venv."""
    script = (peers_dir / "setup.sh").resolve()
    cwd = Path.cwd().resolve()
    # Relative to the current folder when it holds the script: a report then names no
    # machine's absolute path.
    shown = script.relative_to(cwd) if script.is_relative_to(cwd) else script
    return f"bash {shown} {name}"


# Run as `python -c _PIN CPUS PROGRAM ARGS...`: pins itself, then becomes PROGRAM (the
# affinity survives exec, so every thread the program starts stays on those CPUs).
_PIN = (
    "import os, sys; os.sched_setaffinity(0, {int(c) for c in sys.argv[1].split(',')}); "
    "os.execv(sys.argv[2], sys.argv[2:])"
)


def pinned(command: list[str], cpus: Iterable[int] | None) -> list[str]:
    """`command`, run on the CPUs `cpus` only (unchanged when None or unsupported here)."""
    if cpus is None or not hasattr(os, "sched_setaffinity"):
        return list(command)
    return [sys.executable, "-c", _PIN, ",".join(str(c) for c in sorted(cpus)), *command]


def run_peer(
    peers_dir: Path, run: PeerRun, timeout_s: float = 3600, cpus: Iterable[int] | None = None
) -> dict:
    """Runs one peer (on the CPUs `cpus` only, if given); returns its JSON row plus
    `process_s`, or a row with `error`."""
    python = peer_python(peers_dir, run.name)
    row = {"system": run.name, "layout": " ".join(run.args)}
    if "--env" in run.args[:-1]:  # rows of another env than the default say which
        row["env"] = run.args[run.args.index("--env") + 1]
    if not python.is_file():
        return {**row, "error": f"no venv (run {setup_command(peers_dir, run.name)})"}
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            pinned([str(python), str(peers_dir / run.script), *run.args], cpus),
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except subprocess.TimeoutExpired:
        return {**row, "error": f"timed out after {timeout_s:.0f} s"}
    process_s = time.perf_counter() - start
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        return {**row, "error": f"exit {proc.returncode}: {tail[0][:200]}"}
    return {
        **json.loads(lines[-1]),
        "process_s": process_s,
        "versions": peer_versions(peers_dir, run.name),
    }


_KEY_PACKAGES = (
    "torch",
    "stable_baselines3",
    "stable-baselines3",
    "sbx-rl",
    "rejax",
    "gymnax",
    "brax",
    "jax",
    "jaxlib",
    "flax",
    "optax",
    "gymnasium",
)


def peer_versions(peers_dir: Path, name: str) -> dict[str, str]:
    """The key package versions of a peer's venv (from the freeze file setup.sh writes)."""
    freeze = peers_dir / ".venvs" / f"{name}.freeze.txt"
    if not freeze.is_file():
        return {}
    pins = dict(
        line.strip().split("==", 1) for line in freeze.read_text().splitlines() if "==" in line
    )
    return {k: v for k, v in pins.items() if k.lower() in _KEY_PACKAGES}
