"""What a training run is: a static `Config`, traced `HyperParams`, and the presets.

`Config` holds everything that shapes the compiled program (sizes, loop counts, switches); it is
frozen and hashable, so one value means one compile. `HyperParams` holds the floats a sweep may
vary; it is a pytree, so `vmap` over a batch of them reuses that one compile.

Every field carries a one-line help text (CleanRL's habit); the CLI and config files are built
from these declarations, so a field is documented in exactly one place.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxppo.envs import registered_ids

ACTIVATIONS = ("tanh", "relu", "gelu", "elu", "silu")


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and what is allowed."""


def _field(default: Any, help: str, **kwargs) -> Any:
    return dataclasses.field(default=default, metadata={"help": help, **kwargs})


@dataclasses.dataclass(frozen=True)
class Config:
    """Static configuration: changing any field recompiles."""

    env: str = _field("Pendulum-v1", "environment id", choices=registered_ids())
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
        if not self.hidden_sizes or any(
            not isinstance(h, int) or isinstance(h, bool) or h < 1 for h in self.hidden_sizes
        ):
            raise ConfigError(
                f"hidden_sizes must be one or more positive integers, got {self.hidden_sizes!r}"
            )
        for f in dataclasses.fields(self):
            choices = f.metadata.get("choices")
            if choices and getattr(self, f.name) not in choices:
                raise ConfigError(
                    f"{f.name} must be one of {', '.join(choices)}; got {getattr(self, f.name)!r}"
                )
        for f in dataclasses.fields(self):
            if f.type == "bool" and not isinstance(getattr(self, f.name), bool):
                raise ConfigError(f"{f.name} must be true or false, got {getattr(self, f.name)!r}")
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
        return self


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
            try:
                values = [float(v) for v in jnp.ravel(jnp.asarray(value))]
            except (TypeError, ValueError):
                raise ConfigError(f"{name} must be a number {allowed}, got {value!r}") from None
            if not values or not all(ok(v) for v in values):
                raise ConfigError(f"{name} must be {allowed}, got {value!r}")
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
}
DEFAULT_PRESET = "fast"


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
    """Reads a flat TOML table of field names; raises `ConfigError` when unreadable."""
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
    out.update({name: float(getattr(hparams, name)) for name in HPARAM_FIELDS})
    return out


def from_dict(data: dict[str, Any]) -> tuple[Config, HyperParams]:
    """Inverse of `to_dict`; validates."""
    config, hparams = apply_overrides(Config(), HyperParams(), data)
    return config.validate(), hparams.validate()
