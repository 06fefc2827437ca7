"""Where a run's arrays live when it spans devices (`Config.devices`): one program over a 1-D
mesh of local devices, with `jax.sharding`.

- Agents split (the default): each device trains its share of the run's agents (seeds x
  sweep combinations) under `shard_map`, the same per-agent program as on one device, so
  each agent's bits do not depend on how many devices the run has.
- Data parallel (`Config.data_parallel`): every agent's environments and minibatches split
  over the devices and the rest replicated; XLA's partitioner then reduces the gradients and
  the normaliser's statistics across them inside the compiled update. The arithmetic is one
  device's (the same samples in the same minibatches), summed in another order.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxppo.config import Config

AXIS = "devices"  # the mesh's one axis
# Config fields that say where a run trains, not what it computes: a checkpoint resumes
# under other values (each agent's state is the same on any number of devices).
PLACEMENT_FIELDS = ("devices",)


def device_count(config: Config) -> int:
    """How many local devices a run of `config` spans (`devices` 0: every one)."""
    return config.devices or jax.local_device_count()


def spans_devices(config: Config) -> bool:
    """Whether a run of `config` is placed over a mesh (more than one device)."""
    return device_count(config) > 1


def run_mesh(config: Config) -> Mesh:
    """The 1-D mesh of the first `device_count(config)` local devices."""
    return Mesh(np.array(jax.local_devices()[: device_count(config)]), (AXIS,))


def split(config: Config, tree, axis: int = 0):
    """`tree` with every leaf split over the devices along `axis` when `config` is data
    parallel over several devices (a sharding constraint); `tree` itself otherwise."""
    if not (config.data_parallel and spans_devices(config)):
        return tree
    sharding = NamedSharding(run_mesh(config), P(*(None,) * axis, AXIS))
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, sharding), tree)


def place(
    config: Config, init: Callable, chunk: Callable, state_prefix: Callable
) -> tuple[Callable, Callable]:
    """`(init, chunk)` jitted for the run's devices (the chunk's state donated).

    `init(keys [S], hparams [S]) -> state [S, ...]` and `chunk(state [S, ...], count [])
    -> (state, metrics [S, L])` run over the stacked agents `S`. On one device they are
    jitted as they are; over several, the agents axis is split (`shard_map`), or, data
    parallel, the envs axis of `state.env` (`[S, E, ...]`) while the rest is replicated:
    `state_prefix(rest, env)` is the state's tree with those two shardings
    (`TrainState.prefix`).
    """
    if not spans_devices(config):
        return jax.jit(init), jax.jit(chunk, donate_argnums=0)
    mesh = run_mesh(config)
    if config.data_parallel:
        whole = NamedSharding(mesh, P())
        state = state_prefix(whole, NamedSharding(mesh, P(None, AXIS)))
        return (
            jax.jit(init, in_shardings=(whole, whole), out_shardings=state),
            jax.jit(
                chunk,
                in_shardings=(state, whole),
                out_shardings=(state, whole),
                donate_argnums=0,
            ),
        )
    # Each device's agents are independent: nothing crosses devices, so replication is not
    # tracked (the loops' zero-initialised buffers would otherwise need casts).
    agents, whole = P(AXIS), P()
    split_init = jax.shard_map(
        init, mesh=mesh, in_specs=(agents, agents), out_specs=agents, check_vma=False
    )
    split_chunk = jax.shard_map(
        chunk, mesh=mesh, in_specs=(agents, whole), out_specs=(agents, agents), check_vma=False
    )
    return jax.jit(split_init), jax.jit(split_chunk, donate_argnums=0)
