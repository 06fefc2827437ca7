"""The `jaxppo` command line: `jaxppo train`, `jaxppo eval`.

Errors a user can make (bad flags, bad values, missing or corrupt files) end the process with
exit status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from jaxppo._version import __version__
from jaxppo.config import (
    CONFIG_FIELDS,
    DEFAULT_PRESET,
    HPARAM_FIELDS,
    PRESETS,
    ConfigError,
    apply_overrides,
    get_preset,
    load_toml,
)

EXIT_USAGE = 2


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
        return tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _flag_type(field: dataclasses.Field):
    kind = str(field.type)
    if kind == "bool":
        return _parse_bool, "BOOL"
    if kind == "int":
        return int, "N"
    if kind == "float":
        return float, "X"
    if kind.startswith("tuple"):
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
    train.add_argument("--seed", type=int, default=None, help="PRNG seed (default 0)")
    train.add_argument(
        "--out", type=Path, metavar="DIR", help="run folder (default runs/<timestamp>)"
    )
    train.add_argument(
        "--resume", type=Path, metavar="RUN_DIR", help="continue a run from its checkpoint"
    )
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _add_field_flags(train)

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
    bench = sub.add_parser("bench", help="measure steps per second (jaxppo and its peers)")
    _add_size_flags(
        bench,
        quick="small sizes, no peers, about two minutes (default)",
        full="the article's 1M-step workload, with every installed peer",
    )
    bench.add_argument(
        "--out",
        type=Path,
        default=Path("benchmarks/results"),
        metavar="DIR",
        help="where tables, JSON and plots go (default benchmarks/results)",
    )
    bench.add_argument(
        "--peers-json",
        type=Path,
        metavar="FILE",
        help="reuse peer rows saved by benchmarks/run_peers.py",
    )
    check = sub.add_parser("check", help="verify parity with gymnasium (report + plots)")
    _add_size_flags(
        check,
        quick="small learning budget, about three minutes",
        full="the full check (default)",
    )
    check.add_argument(
        "--run",
        type=Path,
        metavar="RUN_DIR",
        help="the policy to check (default: train the fast preset first)",
    )
    check.add_argument(
        "--out",
        type=Path,
        default=Path("check"),
        metavar="DIR",
        help="where report.md and the plots go (default check/)",
    )
    return parser


def run_check(args: argparse.Namespace) -> int:
    from jaxppo.check import suite as check
    from jaxppo.system import compile_cache

    compile_cache.enable()
    if args.run is not None:
        from jaxppo.runs.policy import load_run

        load_run(args.run)  # a missing or corrupt run is a one-line error, before any work
    passed, summary = check.run(args.mode or "full", args.out, args.run)
    print(summary)
    return 0 if passed else 1


def run_bench(args: argparse.Namespace) -> int:
    from jaxppo.bench import suite

    if args.peers_json is not None and not args.peers_json.is_file():
        raise ConfigError(f"peers JSON {str(args.peers_json)!r} does not exist")
    print(suite.run(args.mode or "quick", args.out, args.peers_json))
    return 0


def _train_overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {
        name: getattr(args, name)
        for name in (*CONFIG_FIELDS, *HPARAM_FIELDS)
        if getattr(args, name) is not None
    }


def run_train(args: argparse.Namespace) -> int:
    from jaxppo.system import compile_cache
    from jaxppo.runs.trainer import train

    compile_cache.enable()
    overrides = _train_overrides(args)
    if args.resume is not None:
        if overrides or args.preset or args.config or args.seed is not None or args.out:
            raise UsageError(
                "jaxppo train: error: --resume takes everything from the run folder; "
                "pass no other run options"
            )
        result = train(None, out_dir=args.resume, resume=True, progress=not args.no_progress)  # type: ignore[arg-type]
    else:
        preset = get_preset(args.preset or DEFAULT_PRESET)
        config, hparams = preset.config, preset.hparams
        if args.config is not None:
            config, hparams = apply_overrides(config, hparams, load_toml(args.config))
        config, hparams = apply_overrides(config, hparams, overrides)
        config.validate()
        hparams.validate()
        result = train(
            config, hparams, seed=args.seed or 0, out_dir=args.out, progress=not args.no_progress
        )
    print(result.summary())
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from jaxppo.system import compile_cache
    from jaxppo.runs.evaluate import evaluate_gymnasium, evaluate_jax
    from jaxppo.runs.policy import Policy, load_run

    compile_cache.enable()

    if args.episodes < 1:
        raise ConfigError(f"episodes must be a positive integer, got {args.episodes}")
    config, _, _, state = load_run(args.run_dir)
    policy = Policy(config, state, stochastic=args.stochastic, seed=args.seed)
    act = policy.act_fn
    if args.backend == "jax":
        from jaxppo.ppo.update import make_components

        env = make_components(config).env
        result = evaluate_jax(act, policy.params, policy.obs_stats, env, args.episodes, args.seed)
    else:
        result = evaluate_gymnasium(
            act, policy.params, policy.obs_stats, config.env, args.episodes, args.seed
        )
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        mode = "stochastic" if args.stochastic else "deterministic"
        print(
            f"{config.env} on {result.backend}, {mode}: mean return {result.mean:.1f} "
            f"± {result.std:.1f} over {result.returns.size} episodes"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    from jaxppo.runs.checkpoint import CheckpointError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 0
        return {
            "train": run_train,
            "eval": run_eval,
            "bench": run_bench,
            "check": run_check,
        }[args.command](args)
    except UsageError as e:
        print(e, file=sys.stderr)
        return EXIT_USAGE
    except (ConfigError, CheckpointError) as e:
        print(f"jaxppo: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(
            "jaxppo: interrupted; the last checkpoint is kept (resume with "
            "jaxppo train --resume RUN_DIR)",
            file=sys.stderr,
        )
        return 130
    except Exception as e:  # noqa: BLE001 -- a diverged run is reported, not dumped
        from jaxppo.runs.trainer import TrainingDiverged

        if isinstance(e, TrainingDiverged):
            print(f"jaxppo: error: {e}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())
