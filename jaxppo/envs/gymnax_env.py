"""gymnax's environments behind jaxppo's interface: `envs.make("gymnax:<name>", **kwargs)`.

Any env of gymnax 1.x's registry (`gymnax.registered_envs`: MinAtar's `Breakout-MinAtar`,
bsuite's `Catch-bsuite`, misc's `FourRooms-misc`, its classic-control ports, ...) becomes a
jaxppo `Environment`, stepped inside the same jitted update as jaxppo's own envs. Needs the
`gymnax` extra; without it a `gymnax:` id is refused by `make` in one line.

What the adapter maps:

* params: gymnax's `EnvParams` of the env are its jaxppo params; kwargs override its fields
  by name (`max_steps_in_episode=500`; jaxppo's usual `max_episode_steps` names the same
  field), an unknown name is refused in one line listing the known ones;
* observations of any shape are stored flattened, as float32 vectors; a rank-3 one
  (MinAtar's 10x10xC grids) is also the env's `observation_grid`, which a CNN torso
  (`torso="auto"` or `"cnn"`) reads unflattened; Discrete and Box action spaces become
  jaxppo's;
* termination and truncation: gymnax's `step_env` reports the env's own end (`terminated`)
  without the time limit, and `is_truncated` the time limit, so a learner bootstraps at
  `max_steps_in_episode` and not at a natural end. The adapter calls `step_env`, never
  gymnax's auto-resetting `step` (`VecEnv` resets, as for every env).

The env object is a frozen, hashable value (`name` and sorted kwarg pairs); gymnax's env is
built on first use and cached per (name, kwargs). gymnasium has no twin of these envs (even
of gymnax's classic-control ports: they are float32 and not verified against gymnasium;
jaxppo's own twins are), so `--backend gymnasium` and `jaxppo check --env` refuse them.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxppo.envs.adapted import AdaptedEnv
from jaxppo.envs.kwargs import BOOL, INT32_MAX, NUMBER, POSITIVE_INT, checked_value
from jaxppo.envs.spaces import Box, Discrete

PREFIX = "gymnax:"
INSTALL_HINT = "pip install -e '.[gymnax]'"
TIME_LIMIT_FIELD = "max_steps_in_episode"  # gymnax's name; `max_episode_steps` is jaxppo's
# The return of gymnax's own PPO checkpoints (gymnax-blines, as gymnax's README lists them):
# the line a jaxppo learning curve and its presets are measured against on these envs.
PUBLISHED_PPO_RETURN = {
    "Catch-bsuite": 1.0,
    "DeepSea-bsuite": 0.0,
    "MemoryChain-bsuite": 0.1,
    "UmbrellaChain-bsuite": 1.0,
    "DiscountingChain-bsuite": 1.1,
    "FourRooms-misc": 1.0,
    "Asterix-MinAtar": 15.0,
    "Breakout-MinAtar": 28.0,
    "Freeway-MinAtar": 58.0,
    "SpaceInvaders-MinAtar": 131.0,
}


def is_gymnax_id(env_id: Any) -> bool:
    return isinstance(env_id, str) and env_id.startswith(PREFIX)


def import_gymnax(env_id: str = f"{PREFIX}<name>"):
    """`gymnax`; ValueError (one line naming the extra) when it is not installed."""
    try:
        import gymnax
    except ImportError:
        raise ValueError(f"{env_id} needs the gymnax extra: {INSTALL_HINT}") from None
    return gymnax


@struct.dataclass
class GymnaxParams:
    """gymnax's params of the env (`inner`, its own `EnvParams` pytree), with the time limit
    under jaxppo's name."""

    inner: Any

    @property
    def max_episode_steps(self) -> jax.Array | int:
        return getattr(self.inner, TIME_LIMIT_FIELD)


class _Built(NamedTuple):
    env: Any  # gymnax.environments.environment.Environment
    params: Any  # its default EnvParams, with the kwargs applied
    obs_shape: tuple[int, ...]  # gymnax's, before flattening
    action_space: Box | Discrete


def _space(env_id: str, space) -> Box | Discrete:
    kind = type(space).__name__
    if kind == "Discrete":
        return Discrete(int(space.n))
    if kind == "Box":
        shape = tuple(int(s) for s in np.shape(np.zeros(space.shape)))
        low = np.broadcast_to(np.asarray(space.low, np.float32), shape)
        high = np.broadcast_to(np.asarray(space.high, np.float32), shape)
        return Box(low=low, high=high, dtype=np.float32)
    raise ValueError(f"{env_id}: jaxppo takes Discrete and Box action spaces; got {kind}")


def _override(env_id: str, params: Any, kwargs: dict[str, Any]) -> Any:
    known = [f.name for f in dataclasses.fields(params)]
    changes = {}
    for name, value in kwargs.items():
        field = TIME_LIMIT_FIELD if name == "max_episode_steps" else name
        if field not in known:
            raise ValueError(
                f"{env_id}: unknown parameter {name!r}; known parameters: {', '.join(known)}"
            )
        if field in changes:
            raise ValueError(f"{env_id}: max_episode_steps and {TIME_LIMIT_FIELD} name one field")
        default = getattr(params, field)
        changes[field] = _checked_value(env_id, name, field, value, default)
    return params.replace(**changes)


def _is_probability(field: str) -> bool:
    """A gymnax parameter named as a probability (`fail_prob`, `slip_probability`): gymnax's
    params carry no ranges, and one outside [0, 1] draws nonsense without an error."""
    return field.endswith(("prob", "probability")) or field.startswith("prob_")


def _checked_value(env_id: str, name: str, field: str, value: Any, default: Any) -> Any:
    """`value` of the default's kind, by the native envs' rules (`envs.kwargs`): a bool for a
    bool field, a positive int32 for the time limit, an integer for another integer field, a
    finite number for a float one (arrays and other kinds are not overridable)."""
    if isinstance(default, bool | np.bool_):
        return checked_value(env_id, name, BOOL, value)
    if field == TIME_LIMIT_FIELD:
        return checked_value(env_id, name, POSITIVE_INT, value)
    if isinstance(default, numbers.Integral | np.integer):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{env_id}: {name} must be an integer, got {value!r}")
        if not -INT32_MAX - 1 <= value <= INT32_MAX:  # gymnax's integers are int32
            raise ValueError(f"{env_id}: {name} must be an int32 integer, got {value!r}")
        return int(value)
    if isinstance(default, numbers.Real | np.floating):
        number = checked_value(env_id, name, NUMBER, value)
        if _is_probability(field) and not 0.0 <= number <= 1.0:
            raise ValueError(
                f"{env_id}: {name} is a probability: it must be in [0, 1], got {value!r}"
            )
        return number
    raise ValueError(f"{env_id}: parameter {name} ({type(default).__name__}) cannot be set")


@functools.cache
def _build(name: str, kwargs: tuple[tuple[str, Any], ...]) -> _Built:
    env_id = PREFIX + name
    gymnax = import_gymnax(env_id)
    if name not in gymnax.registered_envs:
        raise ValueError(
            f"unknown gymnax env {name!r}; gymnax's envs: {', '.join(gymnax.registered_envs)}"
        )
    env, params = gymnax.make(name)
    params = _override(env_id, params, dict(kwargs))
    obs = jax.eval_shape(env.reset_env, jax.random.key(0), params)[0]
    if not isinstance(obs, jax.ShapeDtypeStruct):
        raise ValueError(f"{env_id}: jaxppo needs one observation array; got {type(obs).__name__}")
    return _Built(env, params, tuple(obs.shape), _space(env_id, env.action_space(params)))


@dataclasses.dataclass(frozen=True)
class GymnaxEnv(AdaptedEnv[Any, GymnaxParams]):
    """gymnax's env `name` as a jaxppo `Environment` (see the module docstring)."""

    PREFIX = PREFIX
    build = staticmethod(_build)  # `make("gymnax:<name>", **params)` builds it, cached

    @property
    def gymnax_env(self):
        """The underlying gymnax `Environment`."""
        return self.built.env

    @property
    def default_params(self) -> GymnaxParams:
        return GymnaxParams(self.built.params)

    @property
    def observation_space(self) -> Box:
        size = math.prod(self.built.obs_shape)
        high = np.full((size,), np.inf, np.float32)
        return Box(low=-high, high=high, dtype=np.float32)

    @property
    def observation_grid(self) -> tuple[int, ...] | None:
        shape = self.built.obs_shape
        return shape if len(shape) == 3 else None

    @property
    def action_space(self) -> Box | Discrete:
        return self.built.action_space

    @property
    def solved_return(self) -> tuple[float, str] | None:
        value = PUBLISHED_PPO_RETURN.get(self.name)
        return None if value is None else (value, f"gymnax-blines' PPO ({value:g})")

    def _flat(self, obs: jax.Array) -> jax.Array:
        return jnp.reshape(jnp.asarray(obs, jnp.float32), (-1,))

    def observe(self, state: Any, params: GymnaxParams) -> jax.Array:
        """gymnax's observation of `state` (its `observe`, with a fixed key), flattened."""
        return self._flat(self.gymnax_env.observe(jax.random.key(0), state, None, params.inner))

    def reset(self, key: jax.Array, params: GymnaxParams) -> tuple[jax.Array, Any]:
        obs, state = self.gymnax_env.reset_env(key, params.inner)
        return self._flat(obs), state

    def step(
        self, key: jax.Array, state: Any, action: jax.Array, params: GymnaxParams
    ) -> tuple[jax.Array, Any, jax.Array, jax.Array, jax.Array, dict]:
        """One gymnax transition (`step_env`, no reset) and its time limit.

        Returns:
          `(obs [prod(obs_shape)] float32, state, reward [] float32, terminated [] bool,
          truncated [] bool, {})`; gymnax's info (env-specific entries) is dropped.
        """
        env, inner = self.gymnax_env, params.inner
        if isinstance(self.action_space, Box):
            action = jnp.reshape(jnp.asarray(action, jnp.float32), self.action_space.shape)
        obs, state, reward, terminated, _ = env.step_env(key, state, action, inner)
        truncated = jnp.logical_and(env.is_truncated(state, inner), jnp.logical_not(terminated))
        reward = jnp.asarray(reward, jnp.float32).reshape(())
        flags = jnp.asarray(terminated, bool).reshape(()), jnp.asarray(truncated, bool).reshape(())
        return self._flat(obs), state, reward, *flags, {}


def make_gymnax(env_id: str, **kwargs) -> GymnaxEnv:
    """`envs.make`'s branch for `gymnax:<name>` ids; ValueError (one line) if anything is
    wrong."""
    if env_id == PREFIX:
        raise ValueError(
            f"gymnax ids name a gymnax env after the prefix, e.g. {PREFIX}Catch-bsuite"
        )
    import_gymnax(env_id)  # the missing extra first
    return GymnaxEnv.from_id(env_id, **kwargs)
