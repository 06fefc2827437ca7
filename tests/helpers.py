"""What several test files share: tiny configs that compile in seconds, a briefly trained policy.

Imported as `from tests.helpers import TINY`; derive variants with `dataclasses.replace`.
"""

import builtins
import dataclasses
import functools
from typing import NamedTuple

import jax
import numpy as np

from jaxppo.config import Config
from jaxppo.ppo.update import TrainState, make_train
from jaxppo.presets import PRESETS

# 4 envs x 32 steps = 128-sample updates in 4 minibatches, 2 epochs, 3 updates.
TINY = Config(
    total_steps=3 * 128,
    num_envs=4,
    num_steps=32,
    minibatch_size=32,
    num_epochs=2,
    hidden_sizes=(16, 16),
)

# 8 envs x 32 steps = 256-sample updates, 20 of them: enough chunks for checkpoints and resume.
SMALL = dataclasses.replace(TINY, total_steps=20 * 256, num_envs=8, minibatch_size=64)

# 250-step rollouts cross Pendulum's 200-step time limit once per env.
PAST_TRUNCATION = dataclasses.replace(
    TINY, total_steps=2 * 4 * 250, num_steps=250, minibatch_size=100, num_epochs=1
)


@functools.cache
def trained_fast_preset(total_steps: int, seed: int = 0) -> tuple[Config, TrainState]:
    """The fast preset trained for `total_steps` (cached per process): `(config, state)`."""
    preset = PRESETS["fast"]
    config = dataclasses.replace(preset.config, total_steps=total_steps)
    state, _ = jax.jit(make_train(config))(jax.random.key(seed), preset.hparams)
    return config, state


def batched_reset(env, params, n: int, seed: int = 0):
    """`n` jitted, vmapped resets of `env`: `(obs [n, ...], state with leaves [n])`."""
    keys = jax.random.split(jax.random.key(seed), n)
    return jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)


class Steps(NamedTuple):
    """One step from each of `N` cases, as an env test's side-by-side helper records it: next
    state `[N, S]` float64, observation `[N, O]` float32, reward, terminated, truncated `[N]`."""

    state: np.ndarray
    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


# `jaxppo train` flags of a run that compiles and trains in seconds (add --env, --out, ...).
SMALL_FLAGS = [
    "--total-steps",
    "2048",
    "--num-envs",
    "4",
    "--num-steps",
    "64",
    "--minibatch-size",
    "64",
    "--num-epochs",
    "1",
    "--hidden-sizes",
    "8,8",
    "--no-progress",
]


def hide_package(monkeypatch, package: str) -> None:
    """Makes `import package` (and its submodules) fail, as when its extra is not installed."""
    real_import = builtins.__import__

    def without(name, *args, **kwargs):
        if name == package or name.startswith(package + "."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without)
