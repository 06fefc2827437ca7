"""The jax backend's program: init and one chunk of updates over the run's seeds, compiled.

Compiled programs are kept in memory for the process's life, keyed by what they depend on
(the static config, the number of agents, the chunk length, x64): a second `jaxppo.train`
in a notebook, or a sweep group, whose static config equals an earlier one's (only traced
hyperparameters or seeds differ) runs at once, with no compile.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxppo.config import Config
from jaxppo.ppo.placement import place
from jaxppo.ppo.stacking import over_seeds
from jaxppo.ppo.update import TrainState, make_init, make_run_chunk
from jaxppo.store.spec import RunSpec, member_inputs
from jaxppo.training.program import KeptPrograms, Program

# Init runs once, so its machine code need not be fast: LLVM's -O1 instead of XLA's default
# -O3 spends much less of its compile. Its bits are the same (random draws, a QR, env resets:
# no reduction whose order the level could change; tests/training/test_program_reuse.py
# compares every native env's). The chunk keeps XLA's defaults: at -O1 its reductions round
# differently for some shapes.
INIT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}


class CompiledPair(NamedTuple):
    """A config's compiled programs over a stack of agents."""

    init: Any  # jax.stages.Compiled: (keys [S], hparams [S]) -> TrainState [S]
    chunk: Any  # jax.stages.Compiled: (TrainState [S], count []) -> (state, metrics [S, L])


class ProgramKey(NamedTuple):
    """What a compiled pair depends on: equal keys, equal programs."""

    config: Config
    agents: int
    length: int
    x64: bool


KEPT = KeptPrograms()


def program_functions(config: Config, length: int):
    """`(init, run)`: the run's init over a stack of agents and its chunk of `length`
    updates (input state donated), jitted for the run's devices (`ppo.placement`) and not yet
    traced; `compile_pair` compiles them."""
    init = over_seeds(config, make_init(config), stacked=2)
    chunk = over_seeds(config, make_run_chunk(config, length), stacked=1, shared=1)
    return place(config, init, chunk, TrainState.prefix)


def compile_pair(
    config: Config,
    keys: jax.Array,
    hparams,
    length: int,
    before_compile: Callable[[], None] | None = None,
) -> CompiledPair:
    """Compiles init and one chunk of `length` updates over `keys`' agents (or returns the
    pair an earlier call compiled for the same `ProgramKey`).

    XLA compiles `init` on a second thread while the chunk is traced from the state's shapes
    alone (init's lowered output types, so init is traced once). `before_compile()`, when
    given, is called once both are lowered and before either compiles: a share of a
    multi-process run waits there until process 0 has put the program into the persistent
    cache, so that it loads it rather than compiling it too.
    """
    key = ProgramKey(config, int(keys.shape[0]), length, bool(jax.config.jax_enable_x64))
    return KEPT.get(key, lambda: _compile(config, keys, hparams, length, before_compile))


def _compile(config, keys, hparams, length, before_compile) -> CompiledPair:
    init, run = program_functions(config, length)
    with ThreadPoolExecutor(max_workers=1) as pool:
        init_lowered = init.lower(keys, hparams)
        if before_compile is None:
            init_compiled = pool.submit(init_lowered.compile, INIT_COMPILER_OPTIONS)
        run_lowered = run.lower(init_lowered.out_info, np.int32(length))
        if before_compile is not None:
            before_compile()
            init_compiled = pool.submit(init_lowered.compile, INIT_COMPILER_OPTIONS)
        run_compiled = run_lowered.compile()
        return CompiledPair(init_compiled.result(), run_compiled)


def compile_jax(
    spec: RunSpec, length: int, before_compile: Callable[[], None] | None = None
) -> Program:
    """The run's program: its agents' initial state and the compiled chunk."""
    keys, hparams = member_inputs(spec)
    pair = compile_pair(spec.config, keys, hparams, length, before_compile)
    state = pair.init(keys, hparams)
    return Program(state, lambda s, n: pair.chunk(s, np.int32(n)), lambda: None)
