"""Many seeds (or hyperparameter settings) at once, on every CPU core.

One seed's training loop keeps one core busy; `vmap` alone adds little on a CPU because the
batched program still runs on one core. XLA can expose each core as its own CPU device
(`XLA_FLAGS=--xla_force_host_platform_device_count=N`, set before JAX starts), and sharding
the seed axis over those devices runs one slice of the vmapped seeds per core.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 python my_sweep.py
"""

from __future__ import annotations

import os
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxppo.config import Config, HyperParams
from jaxppo.update import TrainState, UpdateMetrics, make_train

DEVICE_FLAG = "--xla_force_host_platform_device_count"


def cpu_device_flags(count: int | None = None) -> str:
    """`XLA_FLAGS` with one CPU device per core (or `count`), keeping any other flags."""
    count = count or os.cpu_count() or 1
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith(DEVICE_FLAG)]
    return " ".join([*flags, f"{DEVICE_FLAG}={count}"])


def make_train_seeds(
    config: Config, in_axes: tuple[int | None, int | None] = (0, None)
) -> Callable[[jax.Array, HyperParams], tuple[TrainState, UpdateMetrics]]:
    """`train(keys [S], hparams) -> (states, metrics)` with leading axis `[S]`, jitted, with
    the batch axis sharded over all local devices (`S` must be a multiple of their number).

    `in_axes` as for `vmap`: `(0, None)` for seeds, `(None, 0)` for hyperparameter settings
    (stack them with `jaxppo.stack_hparams`), `(0, 0)` for both together.
    """
    devices = np.asarray(jax.local_devices())
    mesh = Mesh(devices, ("batch",))
    batched = NamedSharding(mesh, PartitionSpec("batch"))
    replicated = NamedSharding(mesh, PartitionSpec())
    vmapped = jax.vmap(make_train(config), in_axes=in_axes)
    shard = lambda axis: batched if axis == 0 else replicated  # noqa: E731
    jitted = jax.jit(
        vmapped, in_shardings=(shard(in_axes[0]), shard(in_axes[1])), out_shardings=batched
    )

    def train(keys, hparams):
        size = keys.shape[0] if in_axes[0] == 0 else jax.tree_util.tree_leaves(hparams)[0].shape[0]
        if size % len(devices):
            raise ValueError(f"the batch of {size} must be a multiple of {len(devices)} devices")
        return jitted(keys, hparams)

    return train


def seed_keys(seeds: int | list[int]) -> jax.Array:
    """Typed keys `[S]` for seeds `0..S-1` (or the given seeds), as `jax.random.key(seed)`."""
    seeds = range(seeds) if isinstance(seeds, int) else seeds
    return jnp.stack([jax.random.key(s) for s in seeds])
