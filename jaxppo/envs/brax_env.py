"""brax's environments behind jaxppo's interface: `envs.make("brax:<name>", **kwargs)`.

Any environment in brax's registry (`brax.envs.get_environment(name, **kwargs)`:
inverted_pendulum, inverted_double_pendulum, reacher, hopper, ...) becomes a jaxppo
`Environment`, the reverse of `brax_adapter` (jaxppo envs as brax `Env`s). Needs the `brax`
extra; without it a `brax:` id is refused by `make` in one line.

What the adapter adds to brax's `reset`/`step`:

* a time limit: `truncated` when the episode reaches `episode_length` steps (default 1000, as
  brax's own training wrappers), counted in the state; `terminated` is brax's `done`;
* gymnasium-style outputs: float32 observations and rewards, bool flags, actions clipped to
  the action space `[-1, 1]^A`: every env in brax 0.14's registry takes actions in that box
  (its actuators' range, or scaled to it by the env, as inverted_pendulum's [-3, 3]);
* a state that is a plain pytree of arrays: brax's `State` flattened into a tuple of leaves
  (the structure is the env's, known statically), so that `VecEnv`'s auto-reset, `lax.scan`
  carries and checkpoints handle it like Pendulum's state whatever pipeline produced it.

The env object stays a frozen, hashable value (`name`, sorted kwarg pairs, `episode_length`);
the brax env itself is built on first use and cached per (name, kwargs).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import numbers
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxppo.envs.adapted import AdaptedEnv
from jaxppo.envs.kwargs import INT32_MAX, POSITIVE_INT
from jaxppo.envs.spaces import Box

PREFIX = "brax:"
INSTALL_HINT = "pip install -e '.[brax]'"
DEFAULT_EPISODE_LENGTH = 1000
BACKENDS = ("generalized", "mjx", "positional", "spring")
# The pipeline jaxppo gave these envs when `backend` was not named, before config.json
# recorded it (format 2): `spring`, the fastest env-only on one CPU core
# (`benchmarks/brax_pipelines.py`). A run folder of that format resolves to it still;
# every newer run gets brax's own default and records it.
FORMAT2_BACKEND = {
    "inverted_pendulum": "spring",
    "inverted_double_pendulum": "spring",
}


# jaxppo's own "solved" lines for brax's tasks (brax sets no thresholds): 95% of the
# inverted pendulum's 1000 steps upright; about brax's published PPO on the double pendulum.
SOLVED_RETURN = {"inverted_pendulum": 950.0, "inverted_double_pendulum": 9300.0}


def is_brax_id(env_id: Any) -> bool:
    return isinstance(env_id, str) and env_id.startswith(PREFIX)


def import_brax_envs(env_id: str = f"{PREFIX}<name>"):
    """`brax.envs`, imported without its import-time chatter.

    mujoco's mjx prints two "Failed to import warp" lines to stdout when the optional warp
    package is absent; they would corrupt `jaxppo train --json`, so they are swallowed, as is
    jaxopt's deprecation warning (brax imports it).

    Raises:
      ValueError: brax is not installed (one line naming the extra).
    """
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="JAXopt", category=DeprecationWarning)
            from brax import envs as brax_envs
    except ImportError:
        raise ValueError(f"{env_id} needs the brax extra: {INSTALL_HINT}") from None
    return brax_envs


@struct.dataclass
class BraxParams:
    """What may vary between copies of a brax env: the time limit (brax's physics is static)."""

    max_episode_steps: int = DEFAULT_EPISODE_LENGTH


@struct.dataclass
class BraxEnvState:
    """brax's `State` as a flat tuple of arrays, plus the steps taken since the last reset.

    `BraxEnv.brax_state(state)` rebuilds brax's `State` (for one env, or a batch).
    """

    leaves: tuple[jax.Array, ...]
    time: jax.Array  # [] int32


class _Built(NamedTuple):
    """A constructed brax env and what jaxppo needs to know about it (static)."""

    env: Any  # brax.envs.Env
    treedef: Any  # structure of its State
    template: tuple[jax.ShapeDtypeStruct, ...]  # shape and dtype of each State leaf
    obs_dim: int
    action_dim: int


def _raw_key(key: jax.Array) -> jax.Array:
    """brax's envs split and draw from old-style uint32 keys; jaxppo passes typed ones."""
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def _known_names() -> str:
    return ", ".join(sorted(import_brax_envs()._envs))  # brax keeps no public list of its registry


@functools.cache
def _build(name: str, kwargs: tuple[tuple[str, Any], ...]) -> _Built:
    """Builds brax's `name` with `kwargs` once per process; ValueError (one line) if it fails."""
    env_id = PREFIX + name
    brax_envs = import_brax_envs(env_id)
    if name not in brax_envs._envs:
        raise ValueError(f"unknown brax env {name!r}; brax's envs: {_known_names()}")
    try:
        with warnings.catch_warnings():
            # mjcf.load warns on every env that brax's own pipelines are unmaintained.
            warnings.filterwarnings("ignore", message="Brax System", category=UserWarning)
            env = brax_envs.get_environment(name, **dict(kwargs))
            shapes = jax.eval_shape(env.reset, jax.random.key_data(jax.random.key(0)))
    except (TypeError, ValueError, KeyError, AttributeError) as e:
        message = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ValueError(f"{env_id}: brax cannot build it with {dict(kwargs)}: {message}") from None
    obs = shapes.obs
    if not isinstance(obs, jax.ShapeDtypeStruct) or len(obs.shape) != 1:
        kind = type(obs).__name__ if not isinstance(obs, jax.ShapeDtypeStruct) else obs.shape
        raise ValueError(f"{env_id}: jaxppo needs one flat observation vector; got {kind}")
    leaves, treedef = jax.tree_util.tree_flatten(shapes)
    return _Built(env, treedef, tuple(leaves), int(obs.shape[0]), int(env.action_size))


def _backend_of(brax_env) -> str | None:
    """The pipeline a built brax env steps with; None for an env without one (brax's test
    env `fast` steps itself and never sets it)."""
    try:
        return brax_env.backend
    except AttributeError:
        return None


def _checked_kwargs(env_id: str, kwargs: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    for key, value in kwargs.items():
        try:
            hash(value)
        except TypeError:
            raise ValueError(
                f"{env_id}: parameter {key}={value!r} must be a number, string or bool"
            ) from None
    backend = kwargs.get("backend")
    if backend is not None and backend not in BACKENDS:
        raise ValueError(f"{env_id}: backend must be one of {', '.join(BACKENDS)}; got {backend!r}")
    return tuple(sorted(kwargs.items()))


def _checked_episode_length(env_id: str, value: Any) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Integral)
        or not 1 <= value <= INT32_MAX
    ):
        raise ValueError(f"{env_id}: episode_length must be {POSITIVE_INT}, got {value!r}")
    return int(value)


@dataclasses.dataclass(frozen=True)
class BraxEnv(AdaptedEnv[BraxEnvState, BraxParams]):
    """brax's env `name` as a jaxppo `Environment` (see the module docstring).

    `kwargs` are the sorted `(name, value)` pairs given to `brax.envs.get_environment`
    (`backend` among them), so the env is hashable and a valid static argument of `jit`.
    """

    episode_length: int = DEFAULT_EPISODE_LENGTH
    PREFIX = PREFIX
    build = staticmethod(_build)
    # brax's `step(state, action)` takes no key, so the step never uses jaxppo's.
    deterministic_step = True

    def __post_init__(self):
        object.__setattr__(self, "kwargs", _checked_kwargs(self.id, dict(self.kwargs)))
        object.__setattr__(
            self, "episode_length", _checked_episode_length(self.id, self.episode_length)
        )

    @classmethod
    def from_id(cls, env_id: str, **kwargs) -> BraxEnv:
        """`make("brax:<name>", episode_length=..., backend=..., **brax_kwargs)`.

        Builds (and caches) brax's env, so bad kwargs fail here, in one line. Without a
        `backend`, the env gets brax's own default pipeline (what
        `brax.envs.get_environment(name)` builds), named in its kwargs.
        """
        name = env_id[len(PREFIX) :]
        episode_length = kwargs.pop("episode_length", DEFAULT_EPISODE_LENGTH)
        env = cls(name, tuple(kwargs.items()), episode_length)
        env.built  # noqa: B018 -- build now: errors belong to make, not to the first trace
        chosen = _backend_of(env.brax_env)
        if "backend" not in kwargs and chosen is not None:  # named, so that a run records it
            kwargs["backend"] = chosen
            env = cls(name, tuple(kwargs.items()), episode_length)
        return env

    @property
    def brax_env(self):
        """The underlying brax `Env`."""
        return self.built.env

    @property
    def default_params(self) -> BraxParams:
        return BraxParams(max_episode_steps=self.episode_length)

    @property
    def observation_space(self) -> Box:
        high = np.full((self.built.obs_dim,), np.inf, np.float32)
        return Box(low=-high, high=high, dtype=np.float32)

    @property
    def action_space(self) -> Box:
        high = np.ones((self.built.action_dim,), np.float32)
        return Box(low=-high, high=high, dtype=np.float32)

    @property
    def solved_return(self) -> tuple[float, str] | None:
        value = SOLVED_RETURN.get(self.name)
        return None if value is None else (value, f"solved ({value:g}, jaxppo's line)")

    def observe(self, state: BraxEnvState, params: BraxParams | None = None) -> jax.Array:
        """brax's observation held in the state (brax computes it in `reset`/`step`)."""
        return jnp.asarray(self.brax_state(state).obs, jnp.float32)

    def brax_state(self, state: BraxEnvState):
        """brax's `State` held in `state`."""
        return jax.tree_util.tree_unflatten(self.built.treedef, state.leaves)

    def _leaves(self, brax_state) -> tuple[jax.Array, ...]:
        """brax's state flattened, each leaf with the shape and dtype of reset's."""
        built = self.built
        leaves, treedef = jax.tree_util.tree_flatten(brax_state)
        if treedef != built.treedef:
            raise ValueError(
                f"{self.id}: brax's step changed the structure of its state "
                f"({treedef} after reset's {built.treedef}); jaxppo cannot carry it"
            )
        out = []
        for leaf, spec in zip(leaves, built.template, strict=True):
            leaf = jnp.asarray(leaf)
            if leaf.dtype != spec.dtype:  # e.g. a Python-float reward of 1.0
                leaf = leaf.astype(spec.dtype)
            out.append(jnp.broadcast_to(leaf, spec.shape))
        return tuple(out)

    def reset(self, key: jax.Array, params: BraxParams) -> tuple[jax.Array, BraxEnvState]:
        del params
        brax_state = self.brax_env.reset(_raw_key(key))
        state = BraxEnvState(self._leaves(brax_state), jnp.zeros((), jnp.int32))
        return jnp.asarray(brax_state.obs, jnp.float32), state

    def step(
        self, key: jax.Array, state: BraxEnvState, action: jax.Array, params: BraxParams
    ) -> tuple[jax.Array, BraxEnvState, jax.Array, jax.Array, jax.Array, dict]:
        """One brax step plus the time limit.

        Args:
          key: unused (brax's step draws nothing); kept for the common interface.
          action: `[A]`, clipped to `[-1, 1]`.

        Returns:
          `(obs [O] float32, state, reward [] float32, terminated [] bool, truncated [] bool,
          brax's metrics)`.
        """
        del key
        space = self.action_space
        action = jnp.reshape(jnp.asarray(action, jnp.float32), space.shape)
        action = jnp.clip(action, space.low, space.high)
        brax_state = self.brax_env.step(self.brax_state(state), action)
        time = state.time + 1
        next_state = BraxEnvState(self._leaves(brax_state), time)
        obs = jnp.asarray(brax_state.obs, jnp.float32)
        reward = jnp.asarray(brax_state.reward, jnp.float32).reshape(())
        terminated = jnp.asarray(brax_state.done).reshape(()) > 0.5
        truncated = time >= params.max_episode_steps
        return obs, next_state, reward, terminated, truncated, dict(brax_state.metrics)


def make_brax(env_id: str, **kwargs) -> BraxEnv:
    """`envs.make`'s branch for `brax:<name>` ids; ValueError (one line) for anything wrong."""
    if env_id == PREFIX:
        raise ValueError(
            f"brax ids name a brax env after the prefix, e.g. {PREFIX}inverted_pendulum"
        )
    import_brax_envs(env_id)  # the missing extra first: it is the error to fix first
    return BraxEnv.from_id(env_id, **kwargs)


def format2_kwargs(env_id: Any, kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env kwargs a format-1/2 config.json meant: with the pipeline those versions gave
    an env of `FORMAT2_BACKEND` whose `backend` was not named (they did not record it)."""
    if not is_brax_id(env_id) or "backend" in kwargs:
        return kwargs
    backend = FORMAT2_BACKEND.get(env_id[len(PREFIX) :])
    return kwargs if backend is None else {**kwargs, "backend": backend}


def recorded_kwargs(env_id: str, kwargs: tuple[tuple[str, Any], ...]):
    """`kwargs` (sorted pairs) with the pipeline named: brax's default for the env when no
    `backend` is given, so that config.json records what the run trained on. Unchanged when
    the env cannot be built (validation says why)."""
    given = dict(kwargs)
    if "backend" in given or len(given) != len(kwargs):  # named, or a duplicate to refuse
        return kwargs
    try:
        built = dict(make_brax(env_id, **given).kwargs)
    except ValueError:
        return kwargs
    if "backend" not in built:
        return kwargs
    return tuple(sorted({**given, "backend": built["backend"]}.items()))


__all__ = [
    "BACKENDS",
    "BraxEnv",
    "BraxEnvState",
    "BraxParams",
    "FORMAT2_BACKEND",
    "format2_kwargs",
    "is_brax_id",
    "make_brax",
]
