"""What each `jaxppo` command does with its parsed flags: `run_<command>(args) -> status`."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from jaxppo import envs
from jaxppo.cli.cluster import cluster_from_flags, train_distributed
from jaxppo.cli.fields import flag_type
from jaxppo.config import (
    CONFIG_FIELDS,
    HPARAM_FIELDS,
)
from jaxppo.envs import env_modules
from jaxppo.errors import ConfigError, UsageError
from jaxppo.presets import DEFAULT_PRESET, resolve, starting_preset
from jaxppo.store.sweep_folder import RANKINGS


def run_check(args: argparse.Namespace) -> int:
    from jaxppo.check import suite as check
    from jaxppo.system import compile_cache, threads

    compile_cache.enable()
    threads.start_backend()
    if args.run is not None:
        from jaxppo.analysis.policy import load_run

        load_run(args.run)  # a missing or corrupt run is a one-line error, before any work

    def say(line: str) -> None:  # progress on stderr: the summary alone is stdout
        print(f"jaxppo check: {line}", file=sys.stderr, flush=True)

    mode = args.mode or "full"
    addendum = None
    if mode == "full":  # the article reference, from the harness beside the trainer
        from jaxppo.harness.addendum import ArticleAddendum

        addendum = ArticleAddendum()
    passed, summary = check.run(
        mode, args.out, args.run, args.env_kwargs, env_id=args.env, say=say, addendum=addendum
    )
    print(summary)
    return 0 if passed else 1


def run_bench(args: argparse.Namespace) -> int:
    from jaxppo.harness import suite
    from jaxppo.system import threads

    if args.peers_json is not None and not args.peers_json.is_file():
        raise ConfigError(f"peers JSON {str(args.peers_json)!r} does not exist")
    run = suite.run_classic if args.classic else suite.run
    out = args.out if args.out is not None else suite.default_out_dir()
    threads.start_backend()  # the in-process rows measure the one-thread pool every command has
    print(run(args.mode or "quick", out, args.peers_json))
    print(f"results in {out}")
    return 0


def _train_overrides(args: argparse.Namespace) -> dict[str, Any]:
    overrides = {
        name: getattr(args, name)
        for name in (*CONFIG_FIELDS, *HPARAM_FIELDS)
        if getattr(args, name) is not None
    }
    entry = getattr(args, "env_entry_point", None)
    if entry is not None:  # a gymnasium class as an env: `gym:MODULE:CLASS`
        if ":" not in entry:
            raise UsageError(
                f"jaxppo train: error: --env-entry-point takes MODULE:CLASS, got {entry!r}"
            )
        env = envs.GYM_PREFIX + entry
        if overrides.get("env", env) != env:
            raise UsageError("jaxppo train: error: --env-entry-point names the env; drop --env")
        overrides["env"] = env
    return overrides


def run_train(args: argparse.Namespace) -> int:
    overrides = _train_overrides(args)
    if args.print_config:
        return _print_config(args, overrides)
    resuming = args.resume is not None
    result = _resume_train(args, overrides) if resuming else _new_train(args, overrides)
    if isinstance(result, int):  # a `jax.distributed` job's process: its exit status
        return result
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(result.summary())
    return 0


def _resume_train(args: argparse.Namespace, overrides: dict[str, Any]):
    """`train --resume RUN`: everything from the run folder (a flag that would change the run
    is refused; `--devices`, where it trains, is not). Returns the `TrainResult`, or a
    distributed process's exit status."""
    from jaxppo.system import compile_cache, threads
    from jaxppo.training.trainer import train

    flags = ("--preset", "--config", "--seed", "--num-seeds", "--processes", "--out")
    values = (args.preset, args.config, args.seed, args.num_seeds, args.processes, args.out)
    named = dict(zip(flags, values, strict=True))
    # Every field would change the run but `devices`, where it trains.
    named.update({f"--{k.replace('_', '-')}": v for k, v in overrides.items() if k != "devices"})
    given = [flag for flag, value in named.items() if value is not None]
    if given:
        raise UsageError(
            "jaxppo train: error: --resume takes everything from the run folder; "
            f"drop {', '.join(given)}"
        )
    compile_cache.enable()
    cluster = cluster_from_flags(args)
    if cluster is not None:  # the distributed run resumes over the hosts named
        return train_distributed(args, None, cluster, args.resume)
    threads.start_backend()
    return train(
        None,
        out_dir=args.resume,
        resume=True,
        progress=not args.no_progress,
        log_every=args.log_every,
        devices=overrides.get("devices"),
    )


def _new_train(args: argparse.Namespace, overrides: dict[str, Any]):
    """`train`: the preset -> file -> flags chain, then one run. Returns the `TrainResult`, or a
    distributed process's exit status."""
    from jaxppo.system import compile_cache, threads
    from jaxppo.training.trainer import train

    config, hparams = resolve(args.preset, args.config, overrides)
    env_modules.trust_named(config.env)  # the user named it: the run may import it again
    config.validate()
    hparams.validate()
    seed = args.seed if args.seed is not None else 0  # RunSpec checks it, before compiling
    num_seeds = args.num_seeds if args.num_seeds is not None else 1
    compile_cache.enable()
    cluster = cluster_from_flags(args)
    if cluster is not None:
        if args.out is None:
            raise UsageError(
                "jaxppo train: error: a distributed run needs --out (the same everywhere)"
            )
        from jaxppo.store.spec import RunSpec

        spec = RunSpec(config.resolved(), hparams, seed, num_seeds).validate()  # before joining
        return train_distributed(args, spec, cluster, args.out)
    threads.start_backend()
    out = args.out
    if out is None:  # named by the preset the run started from, flags or not
        from jaxppo.store.run_folder import default_run_path

        label = starting_preset(args.preset, args.config)
        out = default_run_path(config.env, label, seed, num_seeds)
    return train(
        config,
        hparams,
        seed=seed,
        num_seeds=num_seeds,
        processes=args.processes,
        out_dir=out,
        progress=not args.no_progress,
        log_every=args.log_every,
    )


def _print_config(args: argparse.Namespace, overrides: dict[str, Any]) -> int:
    """`train --print-config`: the resolved config as a TOML file for `--config` (a resumed
    run's own, with `--resume`), validated like a run's; nothing trains or compiles."""
    from jaxppo.config_files import to_toml

    if args.resume is not None:
        from jaxppo.store.run_folder import RunFolder

        spec = RunFolder(args.resume).read_spec()
        config, hparams, source = spec.config, spec.hparams, f"the run {args.resume}"
        preset = None
    else:
        preset = starting_preset(args.preset, args.config)
        config, hparams = resolve(args.preset, args.config, overrides)
        config.validate()
        hparams.validate()
        if args.preset:
            first = f"preset {args.preset}"
        elif args.config is not None:
            first = f"the file's preset, else {DEFAULT_PRESET}"
        else:
            first = f"preset {DEFAULT_PRESET}, the default"
        steps = [first]
        steps += [str(args.config)] if args.config is not None else []
        steps += ["flags " + ", ".join(f"--{k.replace('_', '-')}" for k in overrides)] * bool(
            overrides
        )
        source = ", then ".join(steps)
    header = (
        f"jaxppo train's resolved config ({source}).\n"
        "Train it with: jaxppo train --config FILE (seeds are flags: --seed, --num-seeds)."
    )
    print(to_toml(config, hparams, header, preset), end="")
    return 0


MAX_EVAL_EPISODES = 10_000_000


def run_plot(args: argparse.Namespace) -> int:
    from jaxppo.analysis.compare import compare

    figure, data = compare(args.run_dirs, args.out, args.x)
    print(f"wrote {figure} and {data}")
    return 0


def run_render(args: argparse.Namespace) -> int:
    from jaxppo.analysis.policy import Policy, load_run
    from jaxppo.reference import render
    from jaxppo.store.run_folder import RunFolder
    from jaxppo.store.spec import check_seed

    if args.stochastic:
        raise UsageError(
            "jaxppo eval: error: --render shows the deterministic policy; drop --stochastic"
        )
    check_seed(args.seed)
    render.check_output(args.render)  # refusals before the run is read
    render.check_size(args.render_size)
    # What cannot be drawn at all is said before what to install to draw it.
    render.check_renderable(RunFolder(args.run_dir).read_spec().config.env)
    render.check_dependencies()
    run = load_run(args.run_dir)
    policy = Policy(run.config, run.seed_state(args.render_seed))
    trained = args.render_seed if args.render_seed is not None else run.spec.seeds[0]
    result = render.render_episode(
        run.config,
        policy,
        args.render,
        args.seed,
        args.render_size,
        run_name=args.run_dir.resolve().name,  # `.` names the folder too
        trained_seed=trained,
    )
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(
            f"wrote {result.path}: {result.frames} frames at {result.fps:g} fps; "
            f"episode return {result.episode_return:.1f}"
        )
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from jaxppo.analysis.evaluate import check_eval_budget, evaluate_run, resolve_backend
    from jaxppo.analysis.policy import load_run
    from jaxppo.store.spec import check_seed
    from jaxppo.system import compile_cache, threads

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
    backend = resolve_backend(run.config, args.backend)
    check_eval_budget(run.config, args.episodes, backend)
    compile_cache.enable()
    threads.start_backend()
    report = evaluate_run(
        run, args.episodes, args.seed, backend=backend, stochastic=args.stochastic
    )
    print(json.dumps(report.to_json()) if args.json else report.describe())
    return 0


def _sweep_fields(args: argparse.Namespace) -> tuple[dict, dict]:
    """The swept values the flags give: `(traced, static)`, field name -> values."""
    from jaxppo.training import sweep

    traced, static = {}, {}
    for name in HPARAM_FIELDS:
        text = getattr(args, name, None)
        if text is not None:
            traced[name] = sweep.parse_hparam_values(name, text)
    for name, field in CONFIG_FIELDS.items():
        text = getattr(args, name, None)
        if text is None:
            continue
        parse, _ = flag_type(field)
        parts = text.split("/") if name == "hidden_sizes" else text.split(",")
        try:
            static[name] = [parse(part) for part in parts]
        except argparse.ArgumentTypeError as e:
            raise ConfigError(f"--{name.replace('_', '-')}: {e}") from None
        except ValueError:
            raise ConfigError(
                f"--{name.replace('_', '-')} takes comma-separated values, got {text!r}"
            ) from None
    return traced, static


def _refuse_flags_with_resume(args: argparse.Namespace) -> None:
    given = [
        f"--{name.replace('_', '-')}"
        for name in (
            "preset",
            "config",
            "seed",
            "num_seeds",
            "random",
            "rank",
            "out",
            "processes",
            "env",
            "env_kwargs",
            *HPARAM_FIELDS,
            *CONFIG_FIELDS,
        )  # fmt: skip
        if getattr(args, name, None) is not None
    ]
    if given:
        raise UsageError(
            "jaxppo sweep: error: --resume takes everything from the sweep folder's "
            f"sweep.json; drop {', '.join(dict.fromkeys(given))}"
        )


def run_sweep(args: argparse.Namespace) -> int:
    import sys

    from jaxppo.analysis import sweep_report
    from jaxppo.store.spec import check_seed
    from jaxppo.system import compile_cache, threads
    from jaxppo.training import sweep, sweep_run

    # With --json, stdout holds the JSON alone: the progress lines go to stderr.
    say = (lambda line: print(line, file=sys.stderr)) if args.json else print
    if args.resume is not None:
        _refuse_flags_with_resume(args)
        out = args.resume
        compile_cache.enable()
        threads.start_backend()
        report = sweep_run.resume(out, not args.no_progress, say)
    else:
        fixed = {k: getattr(args, k) for k in ("env", "env_kwargs") if getattr(args, k) is not None}
        config, hparams = resolve(args.preset, args.config, fixed)
        env_modules.trust_named(config.env)  # the user named it: its runs may import it again
        traced, static = _sweep_fields(args)
        if not traced and not any(len(values) > 1 for values in static.values()):
            raise UsageError(
                "jaxppo sweep: error: name at least one field to sweep, e.g. --lr 1e-4,3e-4"
            )
        seed = check_seed(args.seed if args.seed is not None else 0)
        num_seeds = args.num_seeds if args.num_seeds is not None else 4
        groups = sweep.plan(config, hparams, traced, static, args.random, seed)
        rank = args.rank if args.rank is not None else RANKINGS[0]
        plan = sweep_run.make_plan(groups, hparams, seed, num_seeds, args.processes, rank)
        out = args.out if args.out is not None else sweep_run.default_sweep_dir()
        compile_cache.enable()
        threads.start_backend()
        report = sweep_run.start(plan, out, not args.no_progress, say)
    if args.json:
        print(json.dumps(sweep_report.to_json(report, str(out))))
        return 0
    swept = "swept " + sweep_report.size_text(len(report.results), report.num_seeds)
    table = f"table: {out / 'sweep.md'}"
    best = report.best
    if best is None:
        print(f"{swept}; {report.no_best}; {table}")
        return 0
    from jaxppo.analysis.stats import describe_iqm

    finished = sum(math.isfinite(f) for f in best.finals)  # the seeds the IQM is over
    seeds = f"worst seed {sweep_report.worst_text(best)}"
    if report.threshold is not None:
        reached = best.reached(report.threshold.value)
        seeds += f", {reached} of {len(best.finals)} seeds >= {report.threshold.value:g}"
    print(
        f"{swept}; best by {report.rank_by}: {best.label()} (final return "
        f"{describe_iqm(best.iqm, best.low, best.high, finished)}; {seeds}); {table}; "
        f"best config: {out / 'best.toml'}"
    )
    return 0
