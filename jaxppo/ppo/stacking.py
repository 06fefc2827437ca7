"""A function over a leading seed axis: how a run stacks its agents."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import lax

from jaxppo.config import Config


def over_seeds(config: Config, fn: Callable, stacked: int, shared: int = 0) -> Callable:
    """`fn` over a leading seed axis of its first `stacked` arguments (the `shared` ones after
    them are the same for every seed), as the config's `seed_layout` says: `map` runs one
    seed after another inside the program, the same code for any number of seeds, so a seed's
    results do not depend on its company; `vmap` batches them."""
    if config.seed_layout == "vmap":
        return jax.vmap(fn, in_axes=(0,) * stacked + (None,) * shared)

    def mapped(*args):
        seeds, rest = args[:stacked], args[stacked:]
        if jax.tree.leaves(seeds)[0].shape[0] > 1:
            return lax.map(lambda xs: fn(*xs, *rest), seeds)
        return _alone(fn, seeds, rest)

    return mapped


def _alone(fn: Callable, seeds: tuple, rest: tuple):
    """`fn` over a stack of one seed, compiled as `lax.map` compiles a seed among others.

    XLA simplifies an axis of one (a bitcast, a static index) and inlines a loop it knows runs
    once; for some shapes a lone seed's code then fuses, and rounds, as a seed's among others
    does not. So the seed runs in a stack of two whose second row is never computed, under a
    trip count XLA cannot read."""
    stack = jax.tree.map(lambda a: jnp.concatenate([a, jnp.zeros_like(a)]), seeds)

    def one(i):
        return fn(*jax.tree.map(lambda a: lax.dynamic_index_in_dim(a, i, 0, False), stack), *rest)

    def body(i, out):
        return jax.tree.map(lambda o, y: lax.dynamic_update_index_in_dim(o, y, i, 0), out, one(i))

    out = jax.tree.map(lambda s: jnp.zeros((2, *s.shape), s.dtype), jax.eval_shape(one, 0))
    out = lax.fori_loop(0, lax.optimization_barrier(jnp.int32(1)), body, out)
    return jax.tree.map(lambda a: a[:1], out)
