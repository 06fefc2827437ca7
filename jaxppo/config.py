"""What a training run is: a static `Config` and traced `HyperParams` (presets: `presets.py`).

`Config` holds everything that shapes the compiled program (sizes, loop counts, switches); it is
frozen and hashable, so one value means one compile. `HyperParams` holds the floats a sweep may
vary; it is a pytree, so `vmap` over a batch of them reuses that one compile.

Every field carries a one-line help text (CleanRL's habit); the CLI and config files are built
from these declarations, so a field is documented in exactly one place.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any

import jax
import numpy as np
from flax import struct

from jaxppo import envs
from jaxppo.backend_traits import BACKEND_TRAITS, BACKENDS, BackendTraits  # noqa: F401 (config's names)
from jaxppo.envs import registered_ids
from jaxppo.envs.kwargs import all_finite, normalize_env_kwargs
from jaxppo.errors import ConfigError

INT32_MAX = 2**31 - 1
SEED_LAYOUTS = ("map", "vmap")
ACTIVATIONS = ("tanh", "relu", "gelu", "elu", "silu")
ALL_DEVICES = 0  # `devices`: every local device the run finds


def _field(default: Any, help: str, **kwargs) -> Any:
    return dataclasses.field(default=default, metadata={"help": help, **kwargs})


EnvKwargs = tuple[tuple[str, Any], ...]


@dataclasses.dataclass(frozen=True)
class Config:
    """Static configuration: changing any field recompiles."""

    env: str = _field(
        "Pendulum-v1",
        "environment id (brax:<name> and gymnax:<name>: that package's env <name>, needs its "
        "extra; gym:<id>: any gymnasium env, stepped by gymnasium in Python)",
        choices=(
            *registered_ids(),
            f"{envs.BRAX_PREFIX}<name>",
            f"{envs.GYMNAX_PREFIX}<name>",
            f"{envs.GYM_PREFIX}<id>",
        ),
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
    torso: str = _field(
        "auto", "cnn: a convolution over grid observations first; auto: cnn for an env "
        "with grid observations (MinAtar's), mlp otherwise", choices=("auto", "mlp", "cnn"),
    )  # fmt: skip
    memory: str = _field(
        "none", "a recurrent cell after the hidden layers (its width the last one's), trained "
        "on whole rollouts from their stored state", choices=("none", "gru", "lstm"),
    )  # fmt: skip
    action_mask: str = _field(
        "auto", "auto: never take an action the env's legal-action mask forbids (gym: envs: "
        "info['action_mask']); off: ignore the masks", choices=("auto", "off"),
    )  # fmt: skip
    anneal_lr: bool = _field(False, "decay the learning rate linearly to 0 over the run")
    normalize_obs: bool = _field(False, "normalise observations with running mean/variance")
    bootstrap_truncation: bool = _field(
        True, "bootstrap from V(final obs) at time limits (False: treat them as termination)"
    )
    env_backend: str = _field(
        "auto",
        "where rollouts run: jaxppo's jitted env, or gymnasium's own vector env (the reference); "
        "auto: gymnasium's for a gym: id, which only gymnasium can step, jax's otherwise",
        choices=("auto", *BACKENDS),
    )
    gym_vector: str = _field(
        "sync",
        "how the gymnasium backend steps its envs: sync, one after another in this process, "
        "or async, one process per env (gymnasium's AsyncVectorEnv)",
        choices=("sync", "async"),
    )
    scan_unroll: int = _field(
        1, "loop iterations XLA unrolls in the rollout, GAE and minibatch scans"
    )
    devices: int = _field(
        1, "local devices the run's agents split over, one program (jax.sharding); all: "
        "every one", kind="count_or_all",
    )  # fmt: skip
    data_parallel: bool = _field(
        False, "split each agent's environments and minibatches over the devices instead, "
        "its gradients and statistics reduced across them", kind="switch",
    )  # fmt: skip
    seed_layout: str = _field(
        "map",
        "how the seeds one process trains share its program: map runs them one after another "
        "inside it (each seed's results bit-identical however many seeds run together; as "
        "fast as vmap on a CPU core), vmap batches them",
        choices=SEED_LAYOUTS,
    )

    def __post_init__(self):
        # A dict (config.json, a TOML table) or NAME=VALUE text becomes hashable pairs; nothing
        # else happens here (no env is built: a Config is a value).
        object.__setattr__(self, "env_kwargs", normalize_env_kwargs(self.env_kwargs))

    def resolved(self) -> Config:
        """This config with the env's defaults made explicit: the one step a run takes, once,
        before it records its config. `env_backend="auto"` becomes the backend it means, and
        for a `brax:` id without a `backend` kwarg brax's own pipeline is named (config.json
        then records what the run trained on; this builds the brax env). A resolved config
        resolves to itself."""
        backend = self.resolved_backend()
        kwargs = self.env_kwargs
        if isinstance(self.env, str) and isinstance(kwargs, tuple):
            kwargs = envs.recorded_kwargs(self.env, kwargs)
        if (backend, kwargs) == (self.env_backend, self.env_kwargs):
            return self
        return dataclasses.replace(self, env_backend=backend, env_kwargs=kwargs)

    def replace(self, **changes: Any) -> Config:
        """A copy with `changes` (field name -> value) applied, validated: an unknown name or
        an invalid result is a `ConfigError` naming the field (`dataclasses.replace` would
        raise a TypeError, or accept the bad value until something compiles)."""
        unknown = sorted(set(changes) - set(CONFIG_FIELDS))
        if unknown:
            raise ConfigError(
                f"unknown Config field {unknown[0]!r}; known fields: {', '.join(CONFIG_FIELDS)}"
            )
        return dataclasses.replace(self, **_coerced(changes)).validate()

    def resolved_backend(self) -> str:
        """The backend this config trains on: `env_backend`, with `auto` resolved (builds
        nothing)."""
        if self.env_backend != "auto":
            return self.env_backend
        return "gymnasium" if envs.is_gym_id(self.env) else "jax"

    def backend_traits(self) -> BackendTraits:
        """What the backend this config trains on is (`BACKEND_TRAITS`)."""
        return BACKEND_TRAITS[self.resolved_backend()]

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
        self._validate_sizes()
        self._validate_choices()
        self._validate_env_kwargs()
        self._validate_backend()
        self._validate_budget()
        self._validate_memory()
        self._validate_devices()
        return self

    def _validate_devices(self) -> None:
        """A device count (0: all) on a backend that can use them (`training.devices`: more)."""
        value = self.devices
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ConfigError(f"devices must be a positive integer or all, got {value!r}")
        if value != 1 and not self.backend_traits().envs_in_state:
            raise ConfigError(
                "devices needs env_backend jax: gymnasium's steps its envs on the host"
            )
        if self.data_parallel and value == 1:
            raise ConfigError("data_parallel splits an agent over devices: set devices (N or all)")

    def _validate_memory(self) -> None:
        """A recurrent policy trains on whole env sequences through one shared torso."""
        if self.memory == "none":
            return
        needs = None
        if self.minibatch_size % self.num_steps:
            needs = f"minibatch_size a multiple of num_steps ({self.num_steps}): whole rollouts"
        elif not self.shared_backbone:
            needs = "shared_backbone true: one torso and one cell for actor and critic"
        elif not self.backend_traits().envs_in_state:
            needs = "env_backend jax: gymnasium's backend steps its envs outside the program"
        if needs:
            raise ConfigError(f"memory={self.memory!r} needs {needs}")

    def _validate_sizes(self) -> None:
        """Every count a positive integer, the hidden sizes one or more of them."""
        counts = ("total_steps", "num_envs", "num_steps", "minibatch_size", "num_epochs")
        for name in (*counts, "scan_unroll"):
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

    def _validate_choices(self) -> None:
        """Every field with choices holds one of them, every bool field a bool."""
        for f in dataclasses.fields(self):
            choices = f.metadata.get("choices")
            if f.name == "env" and envs.is_env_id(self.env):
                continue  # a brax:<name> id is checked by envs.make with the env kwargs
            if choices and getattr(self, f.name) not in choices:
                hint = envs.gym_hint(self.env) if f.name == "env" else ""
                raise ConfigError(
                    f"{f.name} must be one of {', '.join(choices)}; got "
                    f"{getattr(self, f.name)!r}{hint}"
                )
        types = typing.get_type_hints(Config)  # the annotations are strings here
        for f in dataclasses.fields(self):
            if types[f.name] is bool and not isinstance(getattr(self, f.name), bool):
                raise ConfigError(f"{f.name} must be true or false, got {getattr(self, f.name)!r}")

    def _validate_backend(self) -> None:
        """The backend can step the env, and `gym_vector` belongs to the backend that has it."""
        if self.env_backend == "jax" and envs.is_gym_id(self.env):
            raise ConfigError(
                f"env_backend: {self.env} is stepped by gymnasium in Python; it trains on the "
                "gymnasium backend only (env_backend auto or gymnasium, not jax)"
            )
        if self.gym_vector == "async" and self.backend_traits().envs_in_state:
            raise ConfigError(
                "gym_vector='async' is how the gymnasium backend steps its envs; this run "
                f"steps {self.env} in jax (env_backend='jax'): drop it, or train a gym: env"
            )

    def _validate_budget(self) -> None:
        """The batch splits into minibatches, the run is at least one update, and its step
        and gradient-step counters fit the compiled program's int32."""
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
        for name, value in kwargs:  # config.json records them: JSON has no nan or inf
            if not all_finite(value):
                raise ConfigError(f"env_kwargs: {name} must be finite, got {value!r}")
        try:
            envs.make(self.env, **dict(kwargs))
        except ValueError as e:
            # These messages name the env id themselves (a missing extra is not a kwarg's fault).
            named = (
                envs.is_brax_id(self.env) or envs.is_gymnax_id(self.env) or envs.is_gym_id(self.env)
            )
            raise ConfigError(str(e) if named else f"env_kwargs: {e}") from None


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
    """Stacks settings into one `HyperParams` with float32 `[K]` leaves, for
    `vmap(..., in_axes=0)`. They are numpy arrays: built eagerly with jnp, each leaf would
    compile a small program of its own before the run's."""
    return jax.tree_util.tree_map(lambda *xs: np.asarray(xs, np.float32), *settings)


CONFIG_FIELDS = {f.name: f for f in dataclasses.fields(Config)}
HPARAM_FIELDS = {f.name: f for f in dataclasses.fields(HyperParams)}


def _coerced(config_updates: dict[str, Any]) -> dict[str, Any]:
    """Config updates as the fields hold them: a TOML or JSON list of sizes becomes a tuple
    (a list would make the config unhashable, so every jit of it would fail)."""
    out = dict(config_updates)
    sizes = out.get("hidden_sizes")
    if isinstance(sizes, list):
        out["hidden_sizes"] = tuple(sizes)
    if out.get("devices") == "all":  # as a config file may say it
        out["devices"] = ALL_DEVICES
    return out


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
    config_updates = _coerced({k: v for k, v in overrides.items() if k in CONFIG_FIELDS})
    hparam_updates = {k: v for k, v in overrides.items() if k in HPARAM_FIELDS}
    return dataclasses.replace(config, **config_updates), hparams.replace(**hparam_updates)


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
