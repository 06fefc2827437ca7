"""Where a preset's first run goes: start-up, then trace, lowering, XLA's HLO passes, kernel
emission and LLVM codegen for init and for the chunk, the program's size, and steady SPS.

    python benchmarks/compile_profile.py --preset fast [--out benchmarks/results]

Runs in this process as a `jaxppo` command does (the backend started with one compute
thread, compile cache off), with the trainer's own functions and compiler options
(`training.jax_program`). Init
and the chunk are compiled one after the other here, so that each phase is measured alone
(the trainer overlaps them). The XLA phases are read from JAX's profiler trace of each
compile: `hlo_passes_s` is the compile less its backend, `emit_s` the thunk and kernel
emission, `codegen_s` LLVM's machine-code generation (spread over the compiler's threads;
wall time here), from a second, profiled compile of the same program. Last, two
`jaxppo.train` calls of the preset: the second, of an equal static config, reuses the
first one's program (its seconds before the first update are reported).

`--prng IMPL` profiles the same run with another of JAX's PRNG implementations (`rbg`,
`unsafe_rbg`; seeds become `jax.random.key(seed, impl=IMPL)`): what a change of jaxppo's
random streams would buy, measured before making it.

Prints a table; `--out DIR` also writes `compile_profile_<preset>[_<prng>].md` and `.json`.
"""

from __future__ import annotations

import time

START = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

os.environ["JAXPPO_COMPILE_CACHE"] = "0"
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jaxppo.system import threads  # noqa: E402

threads.start_backend()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxppo.presets import get_preset  # noqa: E402
from jaxppo.store.spec import RunSpec, member_inputs  # noqa: E402
from jaxppo.system.machine import describe, machine_info  # noqa: E402

try:
    from jaxppo.training.jax_program import program_functions
except ImportError:  # a checkout from before it existed (profiling the code before a change)
    from jaxppo.ppo.stacking import over_seeds
    from jaxppo.ppo.update import make_init, make_run_chunk

    def program_functions(config, length):
        init = over_seeds(config, make_init(config), stacked=2)
        run = jax.jit(over_seeds(config, make_run_chunk(config, length), 1, 1), donate_argnums=0)
        return init, run


try:
    from jaxppo.training.jax_program import INIT_COMPILER_OPTIONS
except ImportError:  # a checkout from before jaxppo chose its own options
    INIT_COMPILER_OPTIONS = {}


from jaxppo.training.program import chunk_length  # noqa: E402

STARTUP_S = time.perf_counter() - START  # interpreter, imports and the backend
# Events of XLA:CPU's compile, by name, on the thread that runs it.
COMPILE, BACKEND = "PjRtCpuClient::Compile", "CpuCompiler::RunBackend"
EMIT, CODEGEN = "ThunkEmitter::EmitEntryComputation", "JitCompiler::Compile"


def _xla_phases(trace_dir: str) -> dict[str, float]:
    """Seconds of XLA's compile phases in the profiler trace under `trace_dir`."""
    (path,) = Path(trace_dir).rglob("*.xplane.pb")
    totals = dict.fromkeys((COMPILE, BACKEND, EMIT, CODEGEN), 0.0)
    for plane in jax.profiler.ProfileData.from_file(str(path)).planes:
        for line in plane.lines:
            for event in line.events:
                if event.name in totals:
                    totals[event.name] += event.duration_ns / 1e9
    return {
        "xla_s": totals[COMPILE],
        "hlo_passes_s": totals[COMPILE] - totals[BACKEND],
        "emit_s": totals[EMIT],
        "codegen_s": totals[CODEGEN],
    }


def _profile(jitted, *args, options=None) -> tuple[dict, object]:
    """Trace, lower and compile `jitted(*args)`, each timed; then the XLA phases of a second,
    profiled compile of the same program (the profiler slows what it records, so the first
    compile's time is the one reported)."""
    t0 = time.perf_counter()
    traced = jitted.trace(*args)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile(options)
    t3 = time.perf_counter()
    profiler_options = jax.profiler.ProfileOptions()
    profiler_options.python_tracer_level = 0  # XLA's own events only
    with tempfile.TemporaryDirectory() as trace_dir:
        jax.clear_caches()  # so that the second compile compiles
        again = jitted.trace(*args).lower()
        jax.profiler.start_trace(trace_dir, profiler_options=profiler_options)
        again.compile(options)
        jax.profiler.stop_trace()
        phases = _xla_phases(trace_dir)
    text = compiled.as_text()
    row = {
        "trace_s": t1 - t0,
        "lower_s": t2 - t1,
        "compile_s": t3 - t2,
        **phases,
        "fusions": text.count("fusion("),
        "while_loops": text.count(" while("),
        "threefry_mentions": text.count("threefry"),
    }
    return row, compiled


def _use_prng(impl: str) -> None:
    """Seeds become `jax.random.key(seed, impl=impl)` keys (this process only)."""
    import jax.numpy as jnp

    from jaxppo.store import spec as spec_module

    jax.config.update("jax_default_prng_impl", impl)
    spec_module.keys_from_seeds = lambda seeds: jnp.stack(
        [jax.random.key(int(s), impl=impl) for s in seeds]
    )


def _second_train(chosen) -> dict:
    """Two `jaxppo.train` calls in this process with equal static configs (the second with
    another seed and entropy coefficient, as a notebook's next cell): the second's seconds
    before its first update (`compile_s`) and whole call."""
    from jaxppo.training.trainer import train

    with tempfile.TemporaryDirectory() as out:
        train(chosen.config, chosen.hparams, 0, Path(out) / "first", progress=False)
        start = time.perf_counter()
        second = train(
            chosen.config,
            chosen.hparams.replace(ent_coef=chosen.hparams.ent_coef + 0.01),
            1,
            Path(out) / "second",
            progress=False,
        )
        return {
            "second_train_compile_s": second.compile_s,
            "second_train_total_s": time.perf_counter() - start,
        }


def profile(preset: str, prng: str) -> dict:
    if prng != "threefry2x32":
        _use_prng(prng)
    chosen = get_preset(preset)
    spec = RunSpec(chosen.config, chosen.hparams, 0, 1, ()).validate()
    config = spec.config
    keys, hparams = member_inputs(spec)
    length = chunk_length(config.num_updates)
    init, run = program_functions(config, length)
    init_row, init_compiled = _profile(jax.jit(init), keys, hparams, options=INIT_COMPILER_OPTIONS)
    chunk_row, chunk_compiled = _profile(run, jax.eval_shape(init, keys, hparams), np.int32(length))
    state = init_compiled(keys, hparams)
    state, _ = chunk_compiled(state, np.int32(length))  # the first chunk: warms the program
    jax.block_until_ready(state)
    steady_start, updates = time.perf_counter(), 0
    while updates + length <= config.num_updates - length:
        state, _ = chunk_compiled(state, np.int32(length))
        updates += length
    jax.block_until_ready(state)
    steady_s = time.perf_counter() - steady_start
    return {
        **_second_train(chosen),
        "preset": preset,
        "prng": prng,
        "machine": machine_info(),
        "startup_s": STARTUP_S,
        "init": init_row,
        "chunk": chunk_row,
        "steady_sps": updates * config.batch_size / steady_s if updates else float("nan"),
        "steady_env_steps": updates * config.batch_size,
    }


PRNG_IMPLS = ("threefry2x32", "rbg", "unsafe_rbg")
PHASES = (
    ("trace_s", "trace s"),
    ("lower_s", "lowering s"),
    ("compile_s", "compile s"),
    ("xla_s", "XLA compile s (profiled)"),
    ("hlo_passes_s", "XLA HLO passes s"),
    ("emit_s", "kernel emission s"),
    ("codegen_s", "LLVM codegen s"),
    ("fusions", "fusions"),
    ("while_loops", "while loops"),
    ("threefry_mentions", "threefry mentions"),
)


def report(result: dict) -> list[str]:
    lines = [
        f"# Compile profile: preset {result['preset']}, PRNG {result['prng']}",
        "",
        f"Machine: {describe(result['machine'])}",
        "",
        f"Command: `python benchmarks/compile_profile.py --preset {result['preset']} --prng "
        f"{result['prng']}`. "
        "Init and the chunk compiled one after the other, compile cache off.",
        "",
        f"Start-up (interpreter, imports, backend): {result['startup_s']:.2f} s; steady SPS "
        f"after compiling: {result['steady_sps']:,.0f} over {result['steady_env_steps']:,} "
        "env steps.",
        "",
        "A second `jaxppo.train` in the same process, of an equal static config (another "
        f"seed and ent_coef): {result['second_train_compile_s']:.2f} s before its first update, "
        f"{result['second_train_total_s']:.2f} s in all.",
        "",
        "| phase | init | chunk |",
        "| --- | --- | --- |",
    ]
    for key, label in PHASES:
        a, b = result["init"][key], result["chunk"][key]
        fmt = "{:,}" if isinstance(a, int) else "{:.2f}"
        lines.append(f"| {label} | {fmt.format(a)} | {fmt.format(b)} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--prng", default="threefry2x32", choices=PRNG_IMPLS)
    parser.add_argument("--out", type=Path, help="also write compile_profile_<preset>.md/.json")
    args = parser.parse_args()
    result = profile(args.preset, args.prng)
    lines = report(result)
    print("\n".join(lines))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        name = f"compile_profile_{args.preset}"
        if args.prng != "threefry2x32":
            name += f"_{args.prng}"
        (args.out / f"{name}.md").write_text("\n".join(lines) + "\n")
        (args.out / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
