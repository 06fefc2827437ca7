"""What a training run is: a static `Config`, traced `HyperParams`, and the presets.

`Config` holds everything that shapes the compiled program (sizes, loop counts, switches); it is
frozen and hashable, so one value means one compile. `HyperParams` holds the floats a sweep may
vary; it is a pytree, so `vmap` over a batch of them reuses that one compile.

Every field carries a one-line help text (CleanRL's habit); the CLI and config files are built
from these declarations, so a field is documented in exactly one place.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxppo import envs
from jaxppo.envs import registered_ids

INT32_MAX = 2**31 - 1
SEED_LAYOUTS = ("map", "vmap")
ACTIVATIONS = ("tanh", "relu", "gelu", "elu", "silu")


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and what is allowed."""


def _field(default: Any, help: str, **kwargs) -> Any:
    return dataclasses.field(default=default, metadata={"help": help, **kwargs})


EnvKwargs = tuple[tuple[str, Any], ...]


def _parse_value(text: str) -> Any:
    """A command-line value as int, float or bool where it reads as one, else the string."""
    text = text.strip()
    for parse in (int, float):
        try:
            return parse(text)
        except ValueError:
            pass
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    return text


def parse_env_kwargs(text: str) -> EnvKwargs:
    """`"g=9.81,max_torque=1.5"` -> `(("g", 9.81), ("max_torque", 1.5))`, sorted by name.

    Values become int, float or bool where they read as one. Raises `ConfigError` (naming
    `env_kwargs`) for a pair that is not NAME=VALUE.
    """
    pairs = []
    for part in text.split(","):
        if not part.strip():
            continue
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or not name.isidentifier() or not value.strip():
            raise ConfigError(
                f"env_kwargs must be NAME=VALUE pairs separated by commas (e.g. "
                f"g=9.81,max_torque=1.5); got {part.strip()!r}"
            )
        pairs.append((name, _parse_value(value)))
    return tuple(sorted(pairs, key=lambda kv: kv[0]))


def _normalize_env_kwargs(value: Any) -> Any:
    """A mapping, NAME=VALUE text or iterable of pairs as sorted `(name, value)` pairs.

    Anything else is returned unchanged for `Config.validate` to reject.
    """
    if isinstance(value, str):
        return parse_env_kwargs(value)
    if isinstance(value, Mapping):
        items = list(value.items())
    elif isinstance(value, list | tuple) and all(
        isinstance(kv, list | tuple) and len(kv) == 2 and isinstance(kv[0], str) for kv in value
    ):
        items = [tuple(kv) for kv in value]
    else:
        return tuple(value) if isinstance(value, list) else value
    items = [(k, tuple(v) if isinstance(v, list) else v) for k, v in items]  # keep it hashable
    return tuple(sorted(items, key=lambda kv: str(kv[0])))


@dataclasses.dataclass(frozen=True)
class Config:
    """Static configuration: changing any field recompiles."""

    env: str = _field(
        "Pendulum-v1",
        "environment id (brax:<name>: brax's env <name>, needs the brax extra)",
        choices=(*registered_ids(), f"{envs.BRAX_PREFIX}<name>"),
    )
    env_kwargs: EnvKwargs = _field(
        (),
        "environment parameters as NAME=VALUE pairs, e.g. g=9.81,max_torque=1.5",
        kind="pairs",
    )
    total_steps: int = _field(
        1_000_000, "environment steps to train for (rounded down to whole updates)"
    )
    num_envs: int = _field(1, "parallel environments per update")
    num_steps: int = _field(2048, "rollout length per environment per update")
    minibatch_size: int = _field(64, "samples per minibatch; must divide num_envs * num_steps")
    num_epochs: int = _field(10, "passes over each rollout batch")
    hidden_sizes: tuple[int, ...] = _field((64, 64), "hidden layer widths, e.g. 64,64")
    activation: str = _field("tanh", "hidden activation", choices=ACTIVATIONS)
    shared_backbone: bool = _field(True, "actor and critic share the hidden layers")
    anneal_lr: bool = _field(False, "decay the learning rate linearly to 0 over the run")
    normalize_obs: bool = _field(False, "normalise observations with running mean/variance")
    bootstrap_truncation: bool = _field(
        True, "bootstrap from V(final obs) at time limits (False: treat them as termination)"
    )
    env_backend: str = _field(
        "jax",
        "where rollouts run: jaxppo's jitted env, or gymnasium's own vector env (the reference)",
        choices=("jax", "gymnasium"),
    )
    scan_unroll: int = _field(
        1, "loop iterations XLA unrolls in the rollout, GAE and minibatch scans"
    )
    seed_layout: str = _field(
        "map",
        "how the seeds one process trains share its program: map runs them one after another "
        "inside it (each seed's results bit-identical however many seeds run together; as "
        "fast as vmap on a CPU core), vmap batches them",
        choices=SEED_LAYOUTS,
    )

    def __post_init__(self):
        # A dict (config.json, a TOML table) or NAME=VALUE text becomes hashable pairs.
        object.__setattr__(self, "env_kwargs", _normalize_env_kwargs(self.env_kwargs))

    @property
    def batch_size(self) -> int:
        """Transitions per update: `num_envs * num_steps`."""
        return self.num_envs * self.num_steps

    @property
    def num_minibatches(self) -> int:
        return self.batch_size // self.minibatch_size

    @property
    def num_updates(self) -> int:
        return self.total_steps // self.batch_size

    def validate(self) -> Config:
        """Raises `ConfigError` naming the first invalid field; returns `self` otherwise."""
        for name in (
            "total_steps",
            "num_envs",
            "num_steps",
            "minibatch_size",
            "num_epochs",
            "scan_unroll",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if (
            not isinstance(self.hidden_sizes, tuple)
            or not self.hidden_sizes
            or any(
                not isinstance(h, int) or isinstance(h, bool) or h < 1 for h in self.hidden_sizes
            )
        ):
            raise ConfigError(
                f"hidden_sizes must be one or more positive integers, got {self.hidden_sizes!r}"
            )
        for f in dataclasses.fields(self):
            choices = f.metadata.get("choices")
            if f.name == "env" and envs.is_env_id(self.env):
                continue  # a brax:<name> id is checked by envs.make with the env kwargs
            if choices and getattr(self, f.name) not in choices:
                raise ConfigError(
                    f"{f.name} must be one of {', '.join(choices)}; got {getattr(self, f.name)!r}"
                )
        types = typing.get_type_hints(Config)  # the annotations are strings here
        for f in dataclasses.fields(self):
            if types[f.name] is bool and not isinstance(getattr(self, f.name), bool):
                raise ConfigError(f"{f.name} must be true or false, got {getattr(self, f.name)!r}")
        self._validate_env_kwargs()
        if self.batch_size % self.minibatch_size:
            raise ConfigError(
                f"minibatch_size must divide num_envs * num_steps = {self.batch_size}; "
                f"got {self.minibatch_size}"
            )
        if self.total_steps < self.batch_size:
            raise ConfigError(
                f"total_steps must be at least num_envs * num_steps = {self.batch_size} "
                f"(one update); got {self.total_steps}"
            )
        # The step and gradient-step counters are int32 inside the compiled program; a run
        # beyond them could neither finish nor count (2^31 steps is hours even here).
        if self.total_steps > INT32_MAX:
            raise ConfigError(
                f"total_steps must be at most {INT32_MAX:,}; got {self.total_steps:,}"
            )
        grad_steps = self.num_updates * self.num_epochs * self.num_minibatches
        if grad_steps > INT32_MAX or self.num_epochs * self.batch_size > INT32_MAX:
            raise ConfigError(
                f"num_epochs x minibatches x updates = {grad_steps:,} gradient steps exceeds "
                f"{INT32_MAX:,}; lower num_epochs (got {self.num_epochs:,}) or total_steps"
            )
        if self.scan_unroll > 64:
            raise ConfigError(f"scan_unroll must be at most 64, got {self.scan_unroll}")
        return self

    def _validate_env_kwargs(self) -> None:
        kwargs = self.env_kwargs
        if not isinstance(kwargs, tuple) or not all(
            isinstance(kv, tuple) and len(kv) == 2 and isinstance(kv[0], str) for kv in kwargs
        ):
            raise ConfigError(
                f"env_kwargs must be NAME=VALUE pairs (a table of names), got {kwargs!r}"
            )
        names = [name for name, _ in kwargs]
        if len(set(names)) != len(names):
            raise ConfigError(f"env_kwargs names a parameter twice: {', '.join(names)}")
        try:
            envs.make(self.env, **dict(kwargs))
        except ValueError as e:
            # brax's messages name the env id themselves (a missing extra is not a kwarg's fault).
            raise ConfigError(str(e) if envs.is_brax_id(self.env) else f"env_kwargs: {e}") from None


@struct.dataclass
class HyperParams:
    """Traced hyperparameters: a pytree of floats, vmappable for sweeps."""

    lr: float = _field(3e-4, "Adam learning rate (initial value when annealed)")
    gamma: float = _field(0.99, "discount factor, in [0, 1]")
    gae_lambda: float = _field(0.95, "GAE lambda, in [0, 1]")
    clip_eps: float = _field(0.2, "PPO clip range epsilon, > 0")
    ent_coef: float = _field(0.01, "entropy bonus coefficient, >= 0")
    vf_coef: float = _field(0.5, "value loss coefficient, >= 0")
    max_grad_norm: float = _field(0.5, "clip the global gradient norm to this, > 0")
    reward_scale: float = _field(1.0, "multiply rewards by this before GAE, > 0")

    def validate(self) -> HyperParams:
        """Raises `ConfigError` naming the first invalid field (host-side, concrete values)."""
        rules = {
            "lr": (lambda v: v > 0, "> 0"),
            "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
            "gae_lambda": (lambda v: 0 <= v <= 1, "in [0, 1]"),
            "clip_eps": (lambda v: v > 0, "> 0"),
            "ent_coef": (lambda v: v >= 0, ">= 0"),
            "vf_coef": (lambda v: v >= 0, ">= 0"),
            "max_grad_norm": (lambda v: v > 0, "> 0"),
            "reward_scale": (lambda v: v > 0, "> 0"),
        }
        for name, (ok, allowed) in rules.items():
            value = getattr(self, name)
            # A stacked sweep holds arrays; a config file or flag must give one plain number
            # (a TOML list, `true` or a string is a mistake, not a batch).
            if isinstance(value, bool | str | list | tuple | dict) or value is None:
                raise ConfigError(f"{name} must be a number {allowed}, got {value!r}")
            try:
                values = [float(v) for v in np.ravel(np.asarray(value, dtype=float))]
            except (TypeError, ValueError):
                raise ConfigError(f"{name} must be a number {allowed}, got {value!r}") from None
            if not values or not all(math.isfinite(v) and ok(v) for v in values):
                raise ConfigError(f"{name} must be a finite number {allowed}, got {value!r}")
        return self


def stack_hparams(settings: list[HyperParams]) -> HyperParams:
    """Stacks settings into one `HyperParams` with `[K]` leaves, for `vmap(..., in_axes=0)`."""
    return jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs, jnp.float32), *settings)


@dataclasses.dataclass(frozen=True)
class Preset:
    """A named pair of static config and hyperparameters."""

    config: Config
    hparams: HyperParams
    summary: str


# The recipe of the brax presets (see them below).
_BRAX_CONFIG = Config(
    env="brax:inverted_pendulum",
    total_steps=2_000_000,
    num_envs=64,
    num_steps=64,
    minibatch_size=512,
    num_epochs=4,
    shared_backbone=False,
    anneal_lr=True,
    normalize_obs=True,
)
_BRAX_HPARAMS = HyperParams(lr=1e-3, gamma=0.99, gae_lambda=0.9, ent_coef=0.0, reward_scale=0.1)

PRESETS: dict[str, Preset] = {
    "article": Preset(
        Config(),
        HyperParams(),
        "the article's workload: 1 env x 2048 steps, 64-sample minibatches, 10 epochs, 1M steps",
    ),
    "fast": Preset(
        # Tuned on a 2-core CPU: 64 x 64 keeps every update one large batch; 4 epochs of
        # 512-sample minibatches halve the gradient FLOPs of the article's 10 x 64; a smaller
        # discount, scaled rewards and normalised observations make the critic easy to fit.
        Config(
            total_steps=500_000,
            num_envs=64,
            num_steps=64,
            minibatch_size=512,
            num_epochs=4,
            anneal_lr=True,
            normalize_obs=True,
        ),
        HyperParams(lr=2e-3, gamma=0.95, ent_coef=0.0, reward_scale=0.1),
        "solve Pendulum-v1 in the least wall time on a CPU",
    ),
    # brax's envs need the brax extra (pip install -e '.[brax]'). Tuned on a 2-core CPU from
    # the fast preset: separate actor and critic (the shared torso left one seed in three
    # drifting into the rail's end at ~550 steps), 2M steps, GAE lambda 0.9; every seed of
    # 0-2 then keeps the pole up (deterministic return >= 986 of 1000).
    "brax-inverted-pendulum": Preset(
        _BRAX_CONFIG,
        _BRAX_HPARAMS,
        "balance brax's inverted_pendulum for its 1000 steps (a mean return >= 950)",
    ),
    # The same recipe: ~9,340 of brax's inverted_double_pendulum's ~9,360 after 0.35M steps
    # (brax's published PPO: about 9,300 after 20M); 1M steps is a margin.
    "brax-inverted-double-pendulum": Preset(
        dataclasses.replace(
            _BRAX_CONFIG, env="brax:inverted_double_pendulum", total_steps=1_000_000
        ),
        _BRAX_HPARAMS,
        "balance brax's inverted_double_pendulum (about 9,340 of 9,360) in about a minute",
    ),
    # gymnasium's classic control (the presets' 5-seed results: benchmarks/results/
    # classic_control.md, written by benchmarks/classic_control.py).
    # rl-zoo's tuned PPO for CartPole-v1 (8 envs x 32 steps, one 256-sample minibatch, 20
    # epochs, lr 1e-3 annealed, gamma 0.98, lambda 0.8, no entropy bonus, 100k steps), less its
    # annealed clip range (jaxppo's clip is constant): every seed of 0-4 balances all 500 steps.
    "cartpole": Preset(
        Config(
            env="CartPole-v1",
            total_steps=100_000,
            num_envs=8,
            num_steps=32,
            minibatch_size=256,
            num_epochs=20,
            anneal_lr=True,
        ),
        HyperParams(lr=1e-3, gamma=0.98, gae_lambda=0.8, ent_coef=0.0),
        "balance CartPole-v1 for its 500 steps (gymnasium's threshold 475) in seconds",
    ),
    # The fast preset's batch shape (16 x 128, 512-sample minibatches, 4 epochs), lr 2.5e-3
    # annealed, rewards scaled by 0.1, raw observations (the two recipes tried with normalised
    # ones stayed at -500). Every seed of 0-4 swings up in about 80 steps (threshold -100).
    "acrobot": Preset(
        Config(
            env="Acrobot-v1",
            total_steps=300_000,
            num_envs=16,
            num_steps=128,
            minibatch_size=512,
            num_epochs=4,
            anneal_lr=True,
        ),
        HyperParams(lr=2.5e-3, reward_scale=0.1),
        "swing Acrobot-v1's tip above the bar in about 80 steps (gymnasium's threshold -100)",
    ),
    # MountainCar-v0 is the known hard case of PPO's dithering exploration: uniformly random
    # actions reach the flag in 0 of 20,000 episodes of 200 steps (1 in 4,000 of 1,000
    # steps), so the learner never sees a reward other than -1. rl-zoo's PPO recipe (16 x 16,
    # normalised observations, lambda 0.98, no entropy bonus, 1M steps) is kept as the
    # preset; it reaches -200 on every seed (benchmarks/results/classic_control.md).
    "mountain-car": Preset(
        Config(
            env="MountainCar-v0",
            total_steps=1_000_000,
            num_envs=16,
            num_steps=16,
            minibatch_size=64,
            num_epochs=4,
            normalize_obs=True,
        ),
        HyperParams(gae_lambda=0.98, ent_coef=0.0),
        "rl-zoo's PPO recipe for MountainCar-v0; PPO's exploration does not reach the flag",
    ),
    # What did it: normalised observations. Gaussian noise of std 1 reaches the flag in about
    # 1.5% of random episodes; with raw observations (velocity ~0.07, position ~1) the policy
    # learns to stop pushing (return 0) before it credits those, with normalised ones every
    # seed of 0-4 learns to swing (about 93). The entropy bonus is a margin (without it two
    # seeds tried still solved).
    "mountain-car-continuous": Preset(
        Config(
            env="MountainCarContinuous-v0",
            total_steps=1_000_000,
            num_envs=32,
            num_steps=256,
            minibatch_size=1024,
            num_epochs=4,
            normalize_obs=True,
        ),
        HyperParams(lr=1e-3),
        "drive MountainCarContinuous-v0 up the hill (gymnasium's threshold 90)",
    ),
}
DEFAULT_PRESET = "fast"
# The preset that trains each native env (what `jaxppo check --env ID` trains and compares).
ENV_PRESETS = {
    "Pendulum-v1": "fast",
    "CartPole-v1": "cartpole",
    "Acrobot-v1": "acrobot",
    "MountainCar-v0": "mountain-car",
    "MountainCarContinuous-v0": "mountain-car-continuous",
}


def preset_for_env(env_id: str) -> str:
    """The name of the preset that trains `env_id` (ConfigError for an env without one)."""
    try:
        return ENV_PRESETS[env_id]
    except KeyError:
        raise ConfigError(
            f"env: no preset trains {env_id}; envs with one: {', '.join(ENV_PRESETS)}"
        ) from None


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"preset must be one of {', '.join(PRESETS)}; got {name!r}") from None


CONFIG_FIELDS = {f.name: f for f in dataclasses.fields(Config)}
HPARAM_FIELDS = {f.name: f for f in dataclasses.fields(HyperParams)}


def apply_overrides(
    config: Config, hparams: HyperParams, overrides: dict[str, Any]
) -> tuple[Config, HyperParams]:
    """Returns copies with `overrides` (field name -> value) applied; unknown names are errors."""
    unknown = sorted(set(overrides) - set(CONFIG_FIELDS) - set(HPARAM_FIELDS))
    if unknown:
        raise ConfigError(
            f"unknown field {unknown[0]!r}; known fields: "
            + ", ".join([*CONFIG_FIELDS, *HPARAM_FIELDS])
        )
    config_updates = {k: v for k, v in overrides.items() if k in CONFIG_FIELDS}
    if "hidden_sizes" in config_updates:
        sizes = config_updates["hidden_sizes"]
        config_updates["hidden_sizes"] = tuple(sizes) if isinstance(sizes, list | tuple) else sizes
    hparam_updates = {k: v for k, v in overrides.items() if k in HPARAM_FIELDS}
    return dataclasses.replace(config, **config_updates), hparams.replace(**hparam_updates)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Reads a flat TOML table of field names (plus an `[env_kwargs]` table of env parameters);
    raises `ConfigError` when unreadable."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"config file {str(path)!r} is not readable TOML: {e}") from None
    return {k.replace("-", "_"): v for k, v in data.items()}


def to_dict(config: Config, hparams: HyperParams) -> dict[str, Any]:
    """A flat, JSON-ready view of both (the format of `config.json` and config files)."""
    out = dataclasses.asdict(config)
    out["hidden_sizes"] = list(config.hidden_sizes)
    out["env_kwargs"] = dict(config.env_kwargs)
    out.update({name: float(getattr(hparams, name)) for name in HPARAM_FIELDS})
    return out


def from_dict(data: dict[str, Any]) -> tuple[Config, HyperParams]:
    """Inverse of `to_dict`; validates."""
    config, hparams = apply_overrides(Config(), HyperParams(), data)
    return config.validate(), hparams.validate()
