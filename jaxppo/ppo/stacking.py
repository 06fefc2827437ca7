"""A function over a leading seed axis: how a run stacks its agents."""

from __future__ import annotations

from collections.abc import Callable

import jax

from jaxppo.config import Config


def over_seeds(config: Config, fn: Callable, stacked: int, shared: int = 0) -> Callable:
    """`fn` over a leading seed axis of its first `stacked` arguments (the `shared` ones after
    them are the same for every seed), as the config's `seed_layout` says: `lax.map` runs one
    seed after another inside the program, the same code for any number of seeds, so a seed's
    results do not depend on its company; `vmap` batches them."""
    if config.seed_layout == "vmap":
        return jax.vmap(fn, in_axes=(0,) * stacked + (None,) * shared)

    def mapped(*args):
        return jax.lax.map(lambda xs: fn(*xs, *args[stacked:]), args[:stacked])

    return mapped
