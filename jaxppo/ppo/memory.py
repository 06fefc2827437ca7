"""Will it fit? Memory estimates made before anything is compiled or allocated.

An estimate counts the buffers a run cannot do without (parameters and optimizer state, the
rollout, the epochs' gathered minibatches, activations) with float32 sizes and a safety
factor for XLA's temporaries; it is meant to refuse the absurd (a billion-wide layer, ten
million environments) in one line, not to tune a run that nearly fits.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo import envs
from jaxppo.config import Config
from jaxppo.errors import ConfigError
from jaxppo.ppo.distributions import ActionDistribution, distribution_for
from jaxppo.ppo.networks import CONV_FEATURES, CONV_KERNEL, conv_output_size, torso_grid
from jaxppo.ppo.recurrent import MemoryCell, state_size

FLOAT = 4  # bytes
SAFETY = 2.0  # XLA temporaries, donation double-buffering, host copies of the state
USABLE = 0.8  # of the memory available, leave this share for everything else
GIB = 2**30
# One JAX process's own memory beside its run's buffers (the runtime, XLA, the compiled
# programs, pyplot), a little over what `jaxppo train --preset fast`'s process peaks at.
PROCESS_BYTES = 768 * 2**20


def available_memory() -> int:
    """Bytes of memory available now (MemAvailable; the physical size where unknown)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def num_params(
    obs_dim: int,
    dist: ActionDistribution,
    hidden: tuple[int, ...],
    shared: bool,
    grid: tuple[int, ...] | None = None,
    memory: str = "none",
) -> int:
    """Parameters of the actor-critic (see `ppo.networks`) whose head parameterises `dist`
    (`grid`: with a CNN torso over that `(H, W, C)` observation; `memory`: with that cell)."""
    torso, width = 0, obs_dim
    if grid is not None:
        torso = CONV_KERNEL * CONV_KERNEL * grid[2] * CONV_FEATURES + CONV_FEATURES
        width = conv_output_size(grid)
    cell = cell_params(memory, hidden[-1])
    for h in hidden:
        torso += width * h + h
        width = h
    policy = width * dist.head_size + dist.head_size + dist.log_std_size
    return torso * (1 if shared else 2) + cell + policy + width + 1  # + the value head


def cell_params(memory: str, width: int) -> int:
    """Parameters of a `memory` cell over `width` features (0 for "none"), counted from the
    cell's own shapes (traced abstractly: nothing is allocated)."""
    if memory == "none":
        return 0
    state = jnp.zeros((1, state_size(memory, width)))
    shapes = jax.eval_shape(
        MemoryCell(memory, width).init, jax.random.key(0), state, jnp.zeros((1, width))
    )
    return sum(int(np.prod(x.shape)) for x in jax.tree_util.tree_leaves(shapes))


class _EnvSizes(NamedTuple):
    obs_dim: int
    dist: ActionDistribution
    mask: int  # the legal-action mask's size: 0 for an env without masks
    grid: tuple[int, ...] | None  # a CNN torso's grid


def _env_sizes(config: Config) -> _EnvSizes:
    env = envs.make(config.env, **dict(config.env_kwargs))
    dist = distribution_for(env.action_space)
    mask = dist.mask_size if env.has_action_mask and config.action_mask != "off" else 0
    grid = torso_grid(config.torso, env)
    return _EnvSizes(int(np.prod(env.observation_space.shape)), dist, mask, grid)


class Estimate(NamedTuple):
    """Bytes per part, for one seed (`total` includes the safety factor and all seeds)."""

    params: int
    rollout: int
    minibatches: int
    activations: int
    total: int

    def describe(self) -> str:
        parts = (
            ("parameters and optimizer", self.params),
            ("rollout", self.rollout),
            ("minibatches", self.minibatches),
            ("activations", self.activations),
        )
        name, size = max(parts, key=lambda p: p[1])
        share = size / max(1, sum(part for _, part in parts))
        return f"{_gib(self.total)} (mostly {name}: {share:.0%} of it)"


def _gib(nbytes: float) -> str:
    """A size in GiB with three significant digits (0.0123 GiB, 12.3 GiB, 1.23e+03 GiB)."""
    return f"{nbytes / GIB:.3g} GiB"


def estimate_training(config: Config, num_seeds: int = 1) -> Estimate:
    """The memory a run of `config` with `num_seeds` stacked seeds needs, in bytes (the
    network's head and the rollout's actions and noise sized from the env's distribution)."""
    obs_dim, dist, mask, grid = _env_sizes(config)
    hidden = tuple(config.hidden_sizes)
    p = num_params(obs_dim, dist, hidden, config.shared_backbone, grid, config.memory)
    recurrent = state_size(config.memory, hidden[-1])  # S per env, and its gates per sample
    params = 8 * p * FLOAT  # params, Adam's two moments, grads, updates, host copy, ...
    action = int(np.prod(dist.action_shape, dtype=int))
    noise = int(np.prod(dist.noise_shape(()), dtype=int))
    # (a legal-action mask's bools are counted as floats: an estimate errs high)
    per_sample = 2 * obs_dim + action + noise + mask + 10  # obs, final obs, action, noise, ...
    rollout = (
        config.batch_size * (per_sample + bool(recurrent)) + config.num_envs * recurrent
    ) * FLOAT
    minibatches = config.num_epochs * config.batch_size * (obs_dim + action + mask + 4) * FLOAT
    torsos = 1 if config.shared_backbone else 2
    widest = max(config.minibatch_size, config.num_envs, config.batch_size)  # whole-batch loss
    conv = 0 if grid is None else conv_output_size(grid)  # the convolution's feature maps
    activations = 3 * widest * (sum(hidden) + conv + 4 * recurrent) * torsos * FLOAT
    total = int(SAFETY * num_seeds * (params + rollout + minibatches + activations))
    return Estimate(params, rollout, minibatches, activations, total)


def check_training_fits(config: Config, num_seeds: int = 1, processes: int = 1) -> Estimate:
    """Raises `ConfigError` in one line when the run, its `num_seeds` agents over
    `processes` processes, would not fit in memory."""
    estimate = estimate_training(config, num_seeds)
    limit = int(USABLE * available_memory())
    if estimate.total > limit:
        raise ConfigError(
            f"this run needs about {estimate.describe()} but {_gib(limit)} of memory "
            "is usable here; lower num_envs, num_steps, num_epochs, hidden_sizes or the seeds"
        )
    if estimate.total + processes * PROCESS_BYTES > limit:
        raise ConfigError(
            f"processes: {processes} processes need about {_gib(processes * PROCESS_BYTES)} "
            f"of their own beside the run's {_gib(estimate.total)}, but {_gib(limit)} is "
            "usable here; use fewer --processes"
        )
    return estimate
