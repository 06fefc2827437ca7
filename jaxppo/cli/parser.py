"""The `jaxppo` command's flags: one per config and hyperparameter field (`cli.fields`: their
help comes from the declarations in `config.py`), plus each command's own."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from jaxppo._version import __version__
from jaxppo.cli.fields import (
    add_sweep_field_flags,
    add_train_field_flags,
    flag_type,
    help_defaults,
    parse_env_kwargs_flag,
)
from jaxppo.config import CONFIG_FIELDS
from jaxppo.errors import UsageError
from jaxppo.presets import DEFAULT_PRESET, PRESETS
from jaxppo.store.sweep_folder import RANKINGS

__all__ = ["build_parser", "flag_type"]

# How long the processes of a jax.distributed job wait for each other to join (JAX's own
# default is 300 s, then a C++ abort): long enough for hosts that start a minute apart.
JOIN_TIMEOUT_S = 60
# How long a process of a running job may go silent (killed, its host down) before the others
# stop (JAX's own default is 100 s).
HEARTBEAT_TIMEOUT_S = 30


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one readable line instead of usage + message
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _parse_address(text: str) -> str:
    """`HOST:PORT` with a port in 1..65535 (IPv6 hosts in brackets: `[::1]:1234`)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(
            f"--coordinator takes HOST:PORT with a port in 1..65535, got {text!r}"
        )
    return text


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return value


def _add_size_flags(parser: argparse.ArgumentParser, quick: str, full: str) -> None:
    """`--quick` / `--full`, exclusive, stored as `args.mode` (None when neither is given)."""
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_const", const="quick", dest="mode", help=quick)
    size.add_argument("--full", action="store_const", const="full", dest="mode", help=full)


def _add_scale_flags(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("processes and hosts")
    group.add_argument(
        "--processes",
        type=int,
        metavar="K",
        help="processes sharing the agents, one pinned per core (default: as many as the "
        "cores allow while splitting the agents evenly, and one per million env steps of "
        "work; 1: this process only)",
    )
    group.add_argument(
        "--coordinator",
        type=_parse_address,
        metavar="HOST:PORT",
        help="join a jax.distributed job (with --num-processes and --process-id) whose "
        "process 0 listens there (on that interface only); each process trains its share, "
        "process 0 writes the run",
    )
    group.add_argument("--num-processes", type=int, metavar="P", help="processes in the job")
    group.add_argument("--process-id", type=int, metavar="I", help="this process, 0..P-1")
    group.add_argument(
        "--distributed",
        action="store_true",
        help="join a jax.distributed job described by the environment (SLURM and friends)",
    )
    group.add_argument(
        "--join-timeout",
        type=int,
        default=JOIN_TIMEOUT_S,
        metavar="S",
        help=f"seconds to wait for every process of a jax.distributed job to join (default "
        f"{JOIN_TIMEOUT_S})",
    )
    group.add_argument(
        "--heartbeat-timeout",
        type=int,
        default=HEARTBEAT_TIMEOUT_S,
        metavar="S",
        help="seconds a process of a running jax.distributed job may go silent (killed, its "
        f"host down) before the others stop, in one line (default {HEARTBEAT_TIMEOUT_S})",
    )


def _add_trust_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trust-env-module",
        action="store_true",
        help="import the env module a run or sweep folder names (gym:MODULE:...) from the "
        "working directory or the folder too; without it, only from installed packages",
    )


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The `jaxppo` parser; the command line about to be parsed, `argv`, picks the defaults
    `--help` shows (`cli.fields.help_defaults`: `train --preset cartpole --help` shows
    cartpole's; None: the default preset's)."""
    defaults = help_defaults(argv or ())
    parser = _Parser(
        prog="jaxppo",
        description="PPO in pure JAX, fast on a CPU: jaxppo's own envs, brax's, gymnax's and "
        "any gymnasium env.",
    )
    parser.add_argument("--version", action="version", version=f"jaxppo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    _add_train(sub, defaults)
    _add_sweep(sub, defaults)
    _add_eval(sub)
    _add_plot(sub)
    _add_bench(sub)
    _add_check(sub)
    return parser


def _add_train(sub, defaults) -> None:
    """`jaxppo train`: a run from a preset, a TOML file and one flag per field."""
    train = sub.add_parser("train", help="train an agent (Pendulum-v1, default preset)")
    train.add_argument(
        "--preset",
        default=None,
        metavar="NAME",
        help=f"starting point: {' | '.join(f'{k}: {v.summary}' for k, v in PRESETS.items())} "
        f"(default {DEFAULT_PRESET})",
    )
    train.add_argument("--config", type=Path, metavar="FILE.toml", help="TOML file of field values")
    train.add_argument(
        "--seed", type=int, default=None, help="first seed, in [0, 2^64) (default 0)"
    )
    train.add_argument(
        "--num-seeds",
        type=int,
        default=None,
        metavar="N",
        help="train seeds SEED..SEED+N-1 together in one compile (default 1)",
    )
    train.add_argument(
        "--json", action="store_true", help="print the summary as JSON (also in summary.json)"
    )
    _add_scale_flags(train)
    train.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="run folder (default runs/<env>__<preset>__<seed>__<timestamp>)",
    )
    train.add_argument(
        "--resume", type=Path, metavar="RUN_DIR", help="continue a run from its checkpoint"
    )
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    train.add_argument(
        "--log-every",
        type=_positive_int,
        metavar="N",
        help="print one line every N updates: update, env steps, recent return, policy and "
        "value loss, entropy, SPS (with --processes 1)",
    )
    train.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved config (preset, then --config, then flags) as TOML for "
        "--config, and exit without training",
    )
    train.add_argument(
        "--env-entry-point",
        metavar="MODULE:CLASS",
        help="train a gymnasium env class no registry names (the same as --env "
        "gym:MODULE:CLASS): MODULE is imported, CLASS(**env_kwargs) built by gymnasium.make",
    )
    _add_trust_flag(train)
    add_train_field_flags(train, defaults)


def _add_sweep(sub, defaults) -> None:
    """`jaxppo sweep`: a grid or random search of fields x seeds, ranked."""
    sweep = sub.add_parser(
        "sweep",
        help="train a grid (or random search) of hyperparameters x seeds, ranked",
        description="Traced hyperparameters take a,b,c (a grid) or lo:hi (with --random K; "
        "log-uniform when 0 < lo and hi/lo >= 10, else uniform); all their combinations x "
        "seeds share one compile. Static fields take a,b (hidden sizes: 64,64/128,128): one "
        "compile per static combination, run one after another.",
    )
    sweep.add_argument("--preset", default=None, metavar="NAME", help="starting point")
    sweep.add_argument("--config", type=Path, metavar="FILE.toml", help="TOML file of values")
    sweep.add_argument("--seed", type=int, default=None, help="first seed (default 0)")
    sweep.add_argument("--num-seeds", type=int, default=None, metavar="N", help="seeds (default 4)")
    sweep.add_argument("--random", type=int, metavar="K", help="sample K combinations")
    sweep.add_argument(
        "--rank",
        choices=RANKINGS,
        default=None,
        help="rank combinations by their seeds' final returns: interquartile mean (default), "
        "worst seed, or mean",
    )
    sweep.add_argument(
        "--out", type=Path, metavar="DIR", help="the sweep folder (default runs/sweep__<timestamp>)"
    )
    sweep.add_argument(
        "--resume",
        type=Path,
        metavar="DIR",
        help="finish an interrupted sweep: resume its started runs, train the rest, write the "
        "reports (everything else comes from DIR/sweep.json)",
    )
    sweep.add_argument(
        "--json",
        action="store_true",
        help="print the ranked results as JSON (also in DIR/results.json)",
    )
    sweep.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    sweep.add_argument("--processes", type=int, metavar="K", help="as for train")
    sweep.add_argument(
        "--env", metavar="ID", help="the env every combination trains (default: the preset's)"
    )
    sweep.add_argument(
        "--env-kwargs",
        type=parse_env_kwargs_flag,
        metavar="NAME=VALUE,...",
        help="the env's parameters, for every combination",
    )
    _add_trust_flag(sweep)
    add_sweep_field_flags(sweep, defaults)


def _add_eval(sub) -> None:
    """`jaxppo eval`: a trained run's policy, evaluated or rendered."""
    ev = sub.add_parser("eval", help="evaluate a trained run's policy")
    ev.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="a folder written by jaxppo train"
    )
    ev.add_argument("--episodes", type=int, default=100, help="episodes to run (default 100)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the episodes' resets (default 0)")
    ev.add_argument(
        "--backend",
        choices=("jax", "gymnasium"),
        default=None,
        help="jaxppo's env or gymnasium.make (default jax; gymnasium for a gym:<id> run)",
    )
    ev.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
    ev.add_argument("--json", action="store_true", help="print the result as JSON")
    _add_trust_flag(ev)
    render = ev.add_argument_group("one rendered episode (instead of the evaluation)")
    render.add_argument(
        "--render",
        type=Path,
        metavar="FILE.gif|FILE.mp4",
        help="write one deterministic episode, drawn by gymnasium, starting from --seed",
    )
    render.add_argument(
        "--render-seed",
        type=int,
        default=None,
        metavar="K",
        help="which trained seed of a multi-seed run to show (default: the first)",
    )
    render.add_argument(
        "--render-size",
        type=int,
        default=None,
        metavar="PX",
        help="frame width in pixels (default: as gymnasium renders, 500 for Pendulum)",
    )


def _add_plot(sub) -> None:
    """`jaxppo plot`: runs' learning curves in one figure."""
    plot = sub.add_parser("plot", help="compare runs' learning curves in one figure")
    plot.add_argument(
        "run_dirs",
        type=Path,
        nargs="+",
        metavar="RUN_DIR",
        help="folders written by jaxppo train, or by jaxppo sweep (each of its runs)",
    )
    plot.add_argument(
        "--x",
        choices=("steps", "time"),
        default="steps",
        help="against environment steps per agent, or seconds since the run began (default steps)",
    )
    plot.add_argument(
        "--out",
        type=Path,
        default=Path("curves.png"),
        metavar="FILE.png",
        help="the figure (default curves.png); its data goes next to it as .csv",
    )
    _add_trust_flag(plot)


def _add_bench(sub) -> None:
    """`jaxppo bench`: steps per second, jaxppo's and its peers'."""
    bench = sub.add_parser("bench", help="measure steps per second (jaxppo and its peers)")
    _add_size_flags(
        bench,
        quick="a first look: the headline rows at small sizes, no peers (default)",
        full="every row, the article's 1M-step workload, with every installed peer",
    )
    bench.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="where tables, JSON and plots go (default bench-results/<timestamp>; the "
        "repository's own figures are written with --out benchmarks/results)",
    )
    bench.add_argument(
        "--peers-json",
        type=Path,
        metavar="FILE",
        help="reuse peer rows saved by benchmarks/run_peers.py",
    )
    bench.add_argument(
        "--classic",
        action="store_true",
        help="only the classic-control rows: CartPole-v1 against its peers, env-only "
        "throughput of every native env (classic_<mode>.md)",
    )


def _add_check(sub) -> None:
    """`jaxppo check`: parity with gymnasium, as a report and plots."""
    check = sub.add_parser(
        "check",
        help="verify parity with gymnasium (report + plots)",
        description="With neither --quick nor --full, the full check runs.",
    )
    _add_size_flags(
        check,
        quick="smaller budgets (100k learning steps per seed, fewer cases and resets)",
        full="the default: the presets' whole learning budgets, and for Pendulum-v1 the "
        "article reference when the torch peer venv exists (else reported as not run)",
    )
    check.add_argument(
        "--run",
        type=Path,
        metavar="RUN_DIR",
        help="the policy to check (default: train the env's preset first)",
    )
    check.add_argument(
        "--env",
        default="Pendulum-v1",
        metavar="ID",
        help="the env to check against its gymnasium twin (default Pendulum-v1)",
    )
    check.add_argument(
        "--out",
        type=Path,
        default=Path("check"),
        metavar="DIR",
        help="where report.md and the plots go (default check/)",
    )
    check.add_argument(
        "--env-kwargs",
        type=parse_env_kwargs_flag,
        default=(),
        metavar="NAME=VALUE,...",
        help="check this system: " + CONFIG_FIELDS["env_kwargs"].metadata["help"],
    )
    _add_trust_flag(check)
