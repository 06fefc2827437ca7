"""What several test files share: tiny configs that compile in seconds, a briefly trained policy.

Imported as `from tests.helpers import TINY`; derive variants with `dataclasses.replace`.
"""

import builtins
import csv
import dataclasses
import functools
import os
import shutil
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np
import pytest

from jaxppo.config import Config
from jaxppo.ppo.update import TrainState, make_train
from jaxppo.presets import DEFAULT_PRESET, PRESETS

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


# The envs a per-env test runs on in the default suite: one Box and one Discrete env. The
# others run in the slow tier (`--runslow`, which CI runs), so every env is still covered.
DEFAULT_TIER_ENVS = ("Pendulum-v1", "CartPole-v1")


def env_params(env_ids, default=DEFAULT_TIER_ENVS) -> list:
    """`env_ids` as pytest parameters, those not in `default` marked `slow`."""
    slow = pytest.mark.slow
    return [pytest.param(e, id=e, marks=() if e in default else slow) for e in env_ids]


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


def as_steps(out, fields: tuple[str, ...]) -> Steps:
    """`reference.bridge`'s `StepOutputs` as `Steps` (state rows in `fields`' order); an
    injected case starts its episode, so no step of it is truncated."""
    state = np.stack([np.asarray(out.state[f], np.float64) for f in fields], axis=-1)
    no_truncation = np.zeros(len(out.reward), bool)
    return Steps(state, np.asarray(out.obs), out.reward, out.terminated, no_truncation)


def state_batch(state_cls, fields: tuple[str, ...], states: dict, time=None):
    """A batch of `state_cls` with `fields` from `states` (`field -> [N]`), in the env's float
    dtype, and its step counter `time` (default 0)."""
    from jaxppo.envs.spaces import float_dtype

    n = len(states[fields[0]])
    time = np.zeros(n, np.int32) if time is None else time
    values = {f: jax.numpy.asarray(states[f], float_dtype()) for f in fields}
    return state_cls(**values, time=jax.numpy.asarray(time, np.int32))


def stored_cases(cases):
    """The cases as jaxppo stores them (float32-rounded without x64, unchanged with it), so
    that both sides start from the same numbers."""
    from jaxppo.reference import bridge

    return cases if jax.config.jax_enable_x64 else bridge.float32_cases(cases)


_SIZES = ("total_steps", "num_envs", "num_steps", "minibatch_size", "num_epochs", "hidden_sizes")
# What `jaxppo train` starts from when no preset is named.
DEFAULT_CONFIG = PRESETS[DEFAULT_PRESET].config


def flags_of(config: Config) -> list[str]:
    """The `jaxppo train` flags of `config` and `--no-progress`: what a subprocess test
    passes to train exactly what an in-process test builds from the same `Config`. The sizes
    are always given (a preset on the same line must not change them); other fields when
    they differ from the default preset's, which the command starts from."""
    flags = []
    for field in dataclasses.fields(Config):
        value = getattr(config, field.name)
        if value == getattr(DEFAULT_CONFIG, field.name) and field.name not in _SIZES:
            continue
        if isinstance(value, bool) or not isinstance(value, int | str | tuple):
            raise TypeError(f"flags_of: no flag form for {field.name}={value!r}")
        text = ",".join(map(str, value)) if isinstance(value, tuple) else str(value)
        flags += ["--" + field.name.replace("_", "-"), text]
    return [*flags, "--no-progress"]


# The run the process-level tests start, kill, resume and attack, and the in-process tests
# that share its program: the default preset at 40 updates of 512 steps, trained in 20
# chunks of 2 (a checkpoint after each), that compiles and trains in seconds.
TINY_RUN = dataclasses.replace(
    DEFAULT_CONFIG,
    total_steps=40 * 512,
    num_envs=4,
    num_steps=128,
    minibatch_size=128,
    num_epochs=1,
    hidden_sizes=(8,),
)
TINY_RUN_FLAGS = flags_of(TINY_RUN)
TINY_RUN_UPDATES = TINY_RUN.num_updates

# `jaxppo train` flags of a run that compiles and trains in seconds (add --env, --out, ...).
SMALL_FLAGS = flags_of(
    dataclasses.replace(
        DEFAULT_CONFIG,
        total_steps=2048,
        num_envs=4,
        num_steps=64,
        minibatch_size=64,
        num_epochs=1,
        hidden_sizes=(8, 8),
    )
)


# `jaxppo train` flags of the multi-seed tests (add --num-seeds, --processes, --out), and
# what makes that run last long enough to be signalled or read while it trains.
SEEDS_FLAGS = [
    "--preset", "article", "--total-steps", "2048", "--num-envs", "8", "--num-steps", "32",
    "--minibatch-size", "64", "--num-epochs", "2", "--hidden-sizes", "16,16", "--no-progress",
]  # fmt: skip
SLOW_SEEDS_FLAGS = ["--total-steps", "153600", "--hidden-sizes", "64,64", "--num-epochs", "8"]

# `jaxppo sweep` flags of combinations that train in seconds (add the swept values).
SWEEP_FLAGS = [
    "--preset", "article", "--total-steps", "2048", "--num-envs", "8", "--num-steps", "32",
    "--minibatch-size", "64", "--num-epochs", "1", "--hidden-sizes", "8", "--no-progress",
]  # fmt: skip


def copy_run(run: Path, dst: Path) -> Path:
    """A copy of the run folder `run` at `dst`, links kept as links (for a test that damages
    or extends a shared run)."""
    shutil.copytree(run, dst, symlinks=True)
    return dst


def metric_updates(run: Path) -> list[int]:
    """The `update` column of `run`'s metrics.csv."""
    with (run / "metrics.csv").open() as f:
        return [int(r["update"]) for r in csv.DictReader(f)]


def timeless_rows(run: Path) -> list[dict]:
    """`run`'s metrics.csv rows, in file order, without their wall-clock column: what an
    uninterrupted run and a resumed one must agree on."""
    with (run / "metrics.csv").open() as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def checkpoint_update(run: Path) -> int:
    """The update `run`'s checkpoint holds."""
    from jaxppo.analysis.policy import load_run

    return load_run(run).update


def share_pid(run: Path, share: int) -> int | None:
    """The pid of the process training `share` of the multi-process run `run` (read from
    /proc), or None."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        if b"jaxppo.training.share" in argv and str(run).encode() in argv:
            if argv[argv.index(b"--share") + 1] == str(share).encode():
                return int(entry)
    return None


def hide_package(monkeypatch, package: str) -> None:
    """Makes `import package` (and its submodules) fail, as when its extra is not installed."""
    real_import = builtins.__import__

    def without(name, *args, **kwargs):
        if name == package or name.startswith(package + "."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without)
