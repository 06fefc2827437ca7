"""The jax backend's program: init and one chunk of updates over the run's seeds, compiled."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import jax
import numpy as np

from jaxppo.ppo.stacking import over_seeds
from jaxppo.ppo.update import make_init, make_run_chunk
from jaxppo.store.spec import RunSpec, member_inputs
from jaxppo.training.program import Program


def compile_jax(spec: RunSpec, length: int) -> Program:
    """Compiles init and one chunk of `length` updates, over the run's seeds.

    The chunk is traced from the state's shapes alone, so that XLA compiles `init` on a
    second thread meanwhile.
    """
    config = spec.config
    keys, hparams = member_inputs(spec)
    init = over_seeds(config, make_init(config), stacked=2)
    chunk = make_run_chunk(config, length)
    run = jax.jit(over_seeds(config, chunk, stacked=1, shared=1), donate_argnums=0)
    with ThreadPoolExecutor(max_workers=1) as pool:
        init_compiled = pool.submit(lambda: jax.jit(init).lower(keys, hparams).compile())
        count = np.int32(length)
        run_compiled = run.lower(jax.eval_shape(init, keys, hparams), count).compile()
        state = init_compiled.result()(keys, hparams)
    return Program(state, lambda s, n: run_compiled(s, np.int32(n)), lambda: None)
