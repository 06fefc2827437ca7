"""The `jaxppo` command line: train, sweep, eval, plot, bench, check.

Errors a user can make (bad flags, bad values, missing or corrupt files) end the process with
exit status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

from jaxppo._version import __version__
from jaxppo.config import (
    CONFIG_FIELDS,
    DEFAULT_PRESET,
    HPARAM_FIELDS,
    PRESETS,
    Config,
    ConfigError,
    HyperParams,
    apply_overrides,
    get_preset,
    load_toml,
    parse_env_kwargs,
)
from jaxppo.runs.errors import EXIT_USAGE


class UsageError(Exception):
    """A bad command line; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one readable line instead of usage + message
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _parse_bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _parse_sizes(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(","))  # "64,,64" is a typo, not 64,64
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _parse_env_kwargs(text: str) -> tuple:
    try:
        return parse_env_kwargs(text)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


@functools.cache
def _field_types() -> dict[str, Any]:
    """Each field's type, resolved (config.py's annotations are strings)."""
    return {**typing.get_type_hints(Config), **typing.get_type_hints(HyperParams)}


def _flag_type(field: dataclasses.Field):
    kind = _field_types()[field.name]
    if field.metadata.get("kind") == "pairs":
        return _parse_env_kwargs, "NAME=VALUE,..."
    if kind is bool:
        return _parse_bool, "BOOL"
    if kind is int:
        return int, "N"
    if kind is float:
        return float, "X"
    if kind == tuple[int, ...]:
        return _parse_sizes, "N,N"
    return str, "NAME"


def _add_field_flags(parser: argparse.ArgumentParser) -> None:
    groups = (
        ("static config (recompiles)", CONFIG_FIELDS),
        ("hyperparameters (traced)", HPARAM_FIELDS),
    )
    for title, fields in groups:
        group = parser.add_argument_group(title)
        for name, field in fields.items():
            parse, metavar = _flag_type(field)
            help_text = field.metadata["help"]
            if field.metadata.get("choices"):
                help_text += f" ({'|'.join(field.metadata['choices'])})"
            group.add_argument(
                "--" + name.replace("_", "-"),
                dest=name,
                type=parse,
                metavar=metavar,
                default=None,
                help=help_text,
            )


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
        metavar="HOST:PORT",
        help="join a jax.distributed job (with --num-processes and --process-id) whose "
        "process 0 listens there; each process trains its share, process 0 writes the run",
    )
    group.add_argument("--num-processes", type=int, metavar="P", help="processes in the job")
    group.add_argument("--process-id", type=int, metavar="I", help="this process, 0..P-1")
    group.add_argument(
        "--distributed",
        action="store_true",
        help="join a jax.distributed job described by the environment (SLURM and friends)",
    )


def _cluster(args: argparse.Namespace):
    """The `jax.distributed` job the flags describe (None when training locally)."""
    from jaxppo.runs.distributed import Cluster

    given = [args.coordinator, args.num_processes, args.process_id]
    if args.distributed:
        if any(v is not None for v in given):
            raise UsageError(
                "jaxppo train: error: --distributed reads the job from the environment; "
                "drop --coordinator, --num-processes and --process-id"
            )
        return Cluster(None, None, None)
    if all(v is None for v in given):
        return None
    if any(v is None for v in given):
        raise UsageError(
            "jaxppo train: error: --coordinator, --num-processes and --process-id go together"
        )
    if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
        raise ConfigError(
            f"process-id must be in [0, num-processes - 1] and num-processes >= 1; got "
            f"{args.process_id} of {args.num_processes}"
        )
    return Cluster(args.coordinator, args.num_processes, args.process_id)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="jaxppo", description="PPO for continuous control in pure JAX, fast on a CPU."
    )
    parser.add_argument("--version", action="version", version=f"jaxppo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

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
        "--out", type=Path, metavar="DIR", help="run folder (default runs/<timestamp>)"
    )
    train.add_argument(
        "--resume", type=Path, metavar="RUN_DIR", help="continue a run from its checkpoint"
    )
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _add_field_flags(train)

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
    sweep.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    sweep.add_argument("--num-seeds", type=int, default=4, metavar="N", help="seeds (default 4)")
    sweep.add_argument("--random", type=int, metavar="K", help="sample K combinations")
    sweep.add_argument("--out", type=Path, metavar="DIR", help="default sweeps/<timestamp>")
    sweep.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    sweep.add_argument("--processes", type=int, metavar="K", help="as for train")
    sweep.add_argument(
        "--env", metavar="ID", help="the env every combination trains (default: the preset's)"
    )
    sweep.add_argument(
        "--env-kwargs",
        type=_parse_env_kwargs,
        metavar="NAME=VALUE,...",
        help="the env's parameters, for every combination",
    )
    for title, fields in (
        ("hyperparameters (traced)", HPARAM_FIELDS),
        ("static config", CONFIG_FIELDS),
    ):
        group = sweep.add_argument_group(title)
        for name, field in fields.items():
            if name in ("env", "env_backend", "env_kwargs"):
                continue
            group.add_argument(
                "--" + name.replace("_", "-"),
                dest=name,
                metavar="VALUES",
                help=field.metadata["help"],
            )

    ev = sub.add_parser("eval", help="evaluate a trained run's policy")
    ev.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="a folder written by jaxppo train"
    )
    ev.add_argument("--episodes", type=int, default=100, help="episodes to run (default 100)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the episodes' resets (default 0)")
    ev.add_argument(
        "--backend",
        choices=("jax", "gymnasium"),
        default="jax",
        help="jaxppo's env or gymnasium.make (default jax)",
    )
    ev.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
    ev.add_argument("--json", action="store_true", help="print the result as JSON")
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
    plot = sub.add_parser("plot", help="compare runs' learning curves in one figure")
    plot.add_argument(
        "run_dirs", type=Path, nargs="+", metavar="RUN_DIR", help="folders written by jaxppo train"
    )
    plot.add_argument(
        "--x",
        choices=("steps", "time"),
        default="steps",
        help="against environment steps per seed, or wall time (default steps)",
    )
    plot.add_argument(
        "--out",
        type=Path,
        default=Path("curves.png"),
        metavar="FILE.png",
        help="the figure (default curves.png); its data goes next to it as .csv",
    )
    bench = sub.add_parser("bench", help="measure steps per second (jaxppo and its peers)")
    _add_size_flags(
        bench,
        quick="small sizes, no peers, four to six minutes (default)",
        full="the article's 1M-step workload, with every installed peer",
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
    check = sub.add_parser("check", help="verify parity with gymnasium (report + plots)")
    _add_size_flags(
        check,
        quick="small learning budget, about three minutes",
        full="the full check (default), with the article reference (needs the torch peer venv)",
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
        type=_parse_env_kwargs,
        default=(),
        metavar="NAME=VALUE,...",
        help="check this system: " + CONFIG_FIELDS["env_kwargs"].metadata["help"],
    )
    return parser


def run_check(args: argparse.Namespace) -> int:
    from jaxppo.check import suite as check
    from jaxppo.system import compile_cache

    compile_cache.enable()
    if args.run is not None:
        from jaxppo.runs.policy import load_run

        load_run(args.run)  # a missing or corrupt run is a one-line error, before any work
    passed, summary = check.run(
        args.mode or "full", args.out, args.run, args.env_kwargs, env_id=args.env
    )
    print(summary)
    return 0 if passed else 1


def run_bench(args: argparse.Namespace) -> int:
    from jaxppo.bench import suite

    if args.peers_json is not None and not args.peers_json.is_file():
        raise ConfigError(f"peers JSON {str(args.peers_json)!r} does not exist")
    run = suite.run_classic if args.classic else suite.run
    out = args.out if args.out is not None else suite.default_out_dir()
    print(run(args.mode or "quick", out, args.peers_json))
    print(f"results in {out}")
    return 0


def _train_overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {
        name: getattr(args, name)
        for name in (*CONFIG_FIELDS, *HPARAM_FIELDS)
        if getattr(args, name) is not None
    }


def run_train(args: argparse.Namespace) -> int:
    from jaxppo.runs.run_folder import check_seed
    from jaxppo.runs.trainer import train
    from jaxppo.system import compile_cache

    overrides = _train_overrides(args)
    if args.resume is not None:
        given = [
            flag
            for flag, value in (
                ("--preset", args.preset),
                ("--config", args.config),
                ("--seed", args.seed),
                ("--num-seeds", args.num_seeds),
                ("--processes", args.processes),
                ("--out", args.out),
                *((f"--{name.replace('_', '-')}", v) for name, v in overrides.items()),
            )
            if value is not None
        ]
        if given:
            raise UsageError(
                "jaxppo train: error: --resume takes everything from the run folder; "
                f"drop {', '.join(given)}"
            )
        compile_cache.enable()
        result = train(None, out_dir=args.resume, resume=True, progress=not args.no_progress)
    else:
        preset = get_preset(args.preset or DEFAULT_PRESET)
        config, hparams = preset.config, preset.hparams
        if args.config is not None:
            config, hparams = apply_overrides(config, hparams, load_toml(args.config))
        config, hparams = apply_overrides(config, hparams, overrides)
        config.validate()
        hparams.validate()
        seed = check_seed(args.seed if args.seed is not None else 0)
        num_seeds = args.num_seeds if args.num_seeds is not None else 1
        compile_cache.enable()
        cluster = _cluster(args)
        if cluster is not None:
            return _train_distributed(args, config, hparams, seed, num_seeds, cluster)
        result = train(
            config,
            hparams,
            seed=seed,
            num_seeds=num_seeds,
            processes=args.processes,
            out_dir=args.out,
            progress=not args.no_progress,
        )
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(result.summary())
    return 0


def _train_distributed(args, config, hparams, seed, num_seeds, cluster) -> int:
    """One process of a `jax.distributed` job: its share of the agents into
    `OUT/shards/<process id>`; process 0 writes the merged run and prints the summary.
    Started again with the same flags, every process resumes its share."""
    from jaxppo.runs.distributed import joined, run_distributed
    from jaxppo.runs.run_folder import RunFolder, RunSpec
    from jaxppo.runs.trainer import check_trainable

    if args.out is None:
        raise UsageError("jaxppo train: error: a distributed run needs --out (the same everywhere)")
    RunSpec(config, hparams, seed, num_seeds).validate()  # bad input fails before joining
    folder = RunFolder(args.out)
    with joined(cluster) as (index, count):
        spec = RunSpec(config, hparams, seed, num_seeds, processes=count).validate()
        check_trainable(spec, resume=False)
        if index != 0:
            run_distributed(folder, spec)
            return 0
        with folder.lock():
            if not folder.holds_run():
                folder.create(spec)
            elif folder.read_spec() != spec:
                raise ConfigError(
                    f"{str(folder.path)!r} holds another run; a distributed run resumes when "
                    "started again with the same flags"
                )
            result = run_distributed(folder, spec)
    print(json.dumps(result.to_json()) if args.json else result.summary())
    return 0


MAX_EVAL_EPISODES = 10_000_000


def run_plot(args: argparse.Namespace) -> int:
    from jaxppo.runs.compare import compare

    figure, data = compare(args.run_dirs, args.out, args.x)
    print(f"wrote {figure} and {data}")
    return 0


def run_render(args: argparse.Namespace) -> int:
    from jaxppo.reference import render
    from jaxppo.runs.policy import Policy, load_run
    from jaxppo.runs.run_folder import check_seed

    if args.stochastic:
        raise UsageError(
            "jaxppo eval: error: --render shows the deterministic policy; drop --stochastic"
        )
    check_seed(args.seed)
    render.check_output(args.render)  # refusals before the run is read
    render.check_size(args.render_size)
    render.check_dependencies()
    run = load_run(args.run_dir)
    render.check_renderable(run.config.env)
    policy = Policy(run.config, run.seed_state(args.render_seed))
    result = render.render_episode(run.config, policy, args.render, args.seed, args.render_size)
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(
            f"wrote {result.path}: {result.frames} frames at {result.fps:g} fps; "
            f"episode return {result.episode_return:.1f}"
        )
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from jaxppo.runs.evaluate import evaluate_run
    from jaxppo.runs.policy import load_run
    from jaxppo.runs.run_folder import check_seed
    from jaxppo.system import compile_cache

    if args.render is not None:
        return run_render(args)
    for flag, value in (("--render-seed", args.render_seed), ("--render-size", args.render_size)):
        if value is not None:
            raise UsageError(f"jaxppo eval: error: {flag} goes with --render")
    if not 1 <= args.episodes <= MAX_EVAL_EPISODES:
        raise ConfigError(
            f"episodes must be an integer in [1, {MAX_EVAL_EPISODES:,}], got {args.episodes}"
        )
    check_seed(args.seed)
    run = load_run(args.run_dir)
    if args.backend == "gymnasium" and args.episodes > 100_000:
        raise ConfigError(
            "episodes must be at most 100,000 with --backend gymnasium (its Python loop runs "
            f"about 10k steps/s); got {args.episodes}"
        )
    compile_cache.enable()
    report = evaluate_run(
        run, args.episodes, args.seed, backend=args.backend, stochastic=args.stochastic
    )
    print(json.dumps(report.to_json()) if args.json else report.describe())
    return 0


def run_sweep(args: argparse.Namespace) -> int:
    from jaxppo.runs import sweep
    from jaxppo.runs.run_folder import check_seed
    from jaxppo.system import compile_cache

    preset = get_preset(args.preset or DEFAULT_PRESET)
    config, hparams = preset.config, preset.hparams
    if args.config is not None:
        config, hparams = apply_overrides(config, hparams, load_toml(args.config))
    fixed = {k: getattr(args, k) for k in ("env", "env_kwargs") if getattr(args, k) is not None}
    config, hparams = apply_overrides(config, hparams, fixed)
    traced, static = {}, {}
    for name in HPARAM_FIELDS:
        text = getattr(args, name, None)
        if text is not None:
            traced[name] = sweep.parse_hparam_values(name, text)
    for name, field in CONFIG_FIELDS.items():
        text = getattr(args, name, None)
        if text is None:
            continue
        parse, _ = _flag_type(field)
        parts = text.split("/") if name == "hidden_sizes" else text.split(",")
        try:
            static[name] = [parse(part) for part in parts]
        except argparse.ArgumentTypeError as e:
            raise ConfigError(f"--{name.replace('_', '-')}: {e}") from None
        except ValueError:
            raise ConfigError(
                f"--{name.replace('_', '-')} takes comma-separated values, got {text!r}"
            ) from None
    if not traced and not any(len(values) > 1 for values in static.values()):
        raise UsageError(
            "jaxppo sweep: error: name at least one field to sweep, e.g. --lr 1e-4,3e-4"
        )
    check_seed(args.seed)
    groups = sweep.plan(config, hparams, traced, static, args.random, args.seed)
    out = args.out if args.out is not None else sweep.default_sweep_dir()
    compile_cache.enable()
    rows = sweep.run(
        groups, hparams, out, args.seed, args.num_seeds, args.processes, not args.no_progress
    )
    best = rows[0]
    values = ", ".join(f"{k}={v:g}" for k, v in best.combo.items())
    print(
        f"swept {len(rows)} combinations x {args.num_seeds} seeds; best: {best.group} {values} "
        f"(final return IQM {best.iqm:.1f}, 95% CI [{best.low:.1f}, {best.high:.1f}]); "
        f"table: {out / 'sweep.md'}; best config: {out / 'best.toml'}"
    )
    return 0


def _install_sigterm() -> None:
    """SIGTERM (a cluster's or a user's `kill`) takes the Ctrl-C path: the run stops at the
    next chunk boundary's check, keeps its checkpoint and says how to resume."""
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def main(argv: list[str] | None = None) -> int:
    """Runs one command; every expected failure is one line on stderr, never a traceback.

    Exit status: 0 success, 1 a failed run (diverged, a failed check, an OS error such as a
    full disk), 2 bad input (flags, values, files), 130 interrupted.
    """
    _install_sigterm()
    return report_errors(lambda: _dispatch(argv))


def report_errors(work: Callable[[], int]) -> int:
    """`runs.errors.report_errors`, plus the command line's own usage errors."""
    from jaxppo.runs.errors import report_errors as report_run_errors

    def usage_checked() -> int:
        try:
            return work()
        except UsageError as e:
            print(e, file=sys.stderr)
            return EXIT_USAGE

    return report_run_errors(usage_checked)


def _dispatch(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return {
        "train": run_train,
        "sweep": run_sweep,
        "eval": run_eval,
        "bench": run_bench,
        "check": run_check,
        "plot": run_plot,
    }[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
