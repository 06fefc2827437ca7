"""Any gymnasium env behind jaxppo's interface, stepped by gymnasium in Python: `gym:<id>`.

`envs.make("gym:<id>", **kwargs)` names an env of gymnasium's registry: its own ids
(`gym:LunarLander-v3`), one a user's package registers (`gym:my_pkg:MyEnv-v0`, gymnasium's
own "module:id" form, which imports `my_pkg` first), or a class given as an entry point
(`gym:my_pkg.envs:MyEnv`, where `MyEnv` is an attribute of `my_pkg.envs` rather than a
registered id; `jaxppo train --env-entry-point my_pkg.envs:MyEnv` says the same). kwargs go
to `gymnasium.make` (the env's constructor parameters; `max_episode_steps` to its
`TimeLimit`).

Such an env has no jittable dynamics: training runs on the gymnasium backend (gymnasium's own
vector env, stepped in Python, feeding the same jitted update), evaluation on gymnasium.
What this object carries is what the learner is built from: the observation space flattened
into one float32 vector (`gymnasium.wrappers.FlattenObservation`'s, so Dict, Tuple and
Discrete observations work too), the action space (Box, Discrete, or MultiDiscrete, which
gymnasium's MultiBinary becomes), the time limit, the registry's `reward_threshold`, and
whether the env gives legal-action masks (gymnasium's convention, `info["action_mask"]`, as
`Taxi-v4` does: read from one reset). `reset` and `step` refuse in one line.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import Any, NamedTuple

import numpy as np
from flax import struct

from jaxppo.envs import env_modules
from jaxppo.envs.adapted import AdaptedEnv
from jaxppo.envs.env_modules import PREFIX
from jaxppo.envs.kwargs import POSITIVE_INT, checked_value
from jaxppo.envs.spaces import Box, Discrete, MultiDiscrete, Space
from jaxppo.errors import first_line

TIME_LIMIT = "max_episode_steps"


def is_gym_id(env_id: Any) -> bool:
    return isinstance(env_id, str) and env_id.startswith(PREFIX)


@struct.dataclass
class GymParams:
    """The only parameter jaxppo reads of a gymnasium env: its time limit (None: none)."""

    max_episode_steps: int | None = struct.field(pytree_node=False, default=None)


MASK_KEY = "action_mask"  # gymnasium's info key for the legal actions (Taxi's, MaskablePPO's)


class _Probe(NamedTuple):
    observation_space: Box
    action_space: Space
    max_episode_steps: int | None
    reward_threshold: float | None
    has_action_mask: bool  # its reset's info holds `MASK_KEY`


def env_spec(name: str, kwargs: dict[str, Any]):
    """What `gymnasium.make` takes for `name`: the id itself, or an `EnvSpec` of an entry
    point (`module:Attr`, `Attr` not a registered id). ValueError (one line) if neither."""
    import gymnasium

    if ":" not in name:
        return name
    module, _, attr = name.partition(":")
    if not module or module.startswith("."):  # relative to what? nothing: refused, not guessed
        raise ValueError(f"{PREFIX}{name}: {module!r} is not an absolute module name")
    try:
        imported = env_modules.import_named(module)
    except ImportError as e:
        raise ValueError(f"{PREFIX}{name}: cannot import {module!r} ({e})") from None
    except Exception as e:  # the module's own code failed (or is not Python): its error
        raise ValueError(
            f"{PREFIX}{name}: importing {module!r} raised {type(e).__name__}: {first_line(e)}"
        ) from None
    if attr in gymnasium.registry or not hasattr(imported, attr):
        return name  # gymnasium's own "module:id" form: the import registered the id
    target = getattr(imported, attr)
    # Only an env class is built: a received run folder's config.json names the entry point,
    # and any other callable (`os:system`) would be called with its env_kwargs.
    if not (isinstance(target, type) and issubclass(target, gymnasium.Env)):
        raise ValueError(
            f"{PREFIX}{name}: {module}.{attr} is not a gymnasium.Env class; an entry point "
            "names one (MODULE:CLASS)"
        )
    limit = kwargs.get(TIME_LIMIT)
    return gymnasium.envs.registration.EnvSpec(id=attr, entry_point=name, max_episode_steps=limit)


def _spec_and_kwargs(name: str, kwargs: dict[str, Any]):
    """`(id or EnvSpec, the kwargs left for gymnasium.make)`: an entry point's `EnvSpec`
    carries the time limit itself."""
    if "render_mode" in kwargs:  # a window while training; --render asks for rgb_array
        raise ValueError(
            f"{PREFIX}{name}: render_mode is not an env parameter here: jaxppo trains without "
            "rendering and --render draws rgb_array frames"
        )
    if TIME_LIMIT in kwargs:  # gymnasium.make takes -1 or 0 as "no limit" for an id
        checked_value(PREFIX + name, TIME_LIMIT, POSITIVE_INT, kwargs[TIME_LIMIT])
    spec = env_spec(name, kwargs)
    kwargs = dict(kwargs)
    if not isinstance(spec, str):
        kwargs.pop(TIME_LIMIT, None)
    return spec, kwargs


def _space(env_id: str, space) -> Space:
    import gymnasium

    spaces = gymnasium.spaces
    if isinstance(space, spaces.Discrete):
        return Discrete(int(space.n), start=int(space.start))
    if isinstance(space, spaces.Box) and np.issubdtype(space.dtype, np.floating):
        low = np.asarray(space.low, np.float32)
        return Box(low=low, high=np.asarray(space.high, np.float32), dtype=np.float32)
    if isinstance(space, spaces.MultiDiscrete) and space.nvec.ndim == 1:
        return MultiDiscrete(tuple(space.nvec), tuple(space.start), dtype=space.dtype)
    if isinstance(space, spaces.MultiBinary) and len(space.shape) == 1:
        return MultiDiscrete((2,) * space.shape[0], dtype=space.dtype)
    raise ValueError(
        f"{env_id}: jaxppo takes Discrete, float Box, one-dimensional MultiDiscrete and "
        f"MultiBinary action spaces; got {space}"
    )


def make_env(name: str, kwargs: dict[str, Any], **extra):
    """`gymnasium.make` of `gym:<name>` with `kwargs`, observations flattened (`extra`:
    e.g. `render_mode`). ValueError (one line) for an id or a parameter gymnasium refuses."""
    import gymnasium

    # gymnasium warns before it refuses (an outdated version, say): a refusal is one line,
    # so its warnings are shown only when the env was made.
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        spec, kwargs = _spec_and_kwargs(name, kwargs)
        try:
            env = gymnasium.make(spec, **kwargs, **extra)
        except Exception as e:  # gymnasium's errors for bad ids and kwargs are of many kinds
            raise ValueError(
                f"{PREFIX}{name}: gymnasium cannot make it: {first_line(e, type(e).__name__)}"
            ) from None
    for warning in said:
        warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
    return gymnasium.wrappers.FlattenObservation(env)


def make_vec(name: str, kwargs: dict[str, Any], num_envs: int, mode: str, **vector_options):
    """`gymnasium.make_vec` of `gym:<name>`: `num_envs` copies, `mode` "sync" or "async"
    (one process per env), each with its observations flattened."""
    import gymnasium

    spec, kwargs = _spec_and_kwargs(name, kwargs)
    return gymnasium.make_vec(
        spec,
        num_envs=num_envs,
        vectorization_mode=mode,
        wrappers=[gymnasium.wrappers.FlattenObservation],
        **vector_options,
        **kwargs,
    )


def vector_mask(info, n: int) -> np.ndarray | None:
    """`info[MASK_KEY]` of a vector env's call as `[n, M]` bool, or None when its info holds
    none; a MultiDiscrete env's may be gymnasium's tuple of one `[n, nvec[i]]` per dimension,
    concatenated here. An error converting it is the env's (the caller names the call)."""
    mask = info.get(MASK_KEY) if isinstance(info, dict) else None
    if mask is None:
        return None
    if isinstance(mask, tuple | list):
        return np.concatenate([np.asarray(m, bool).reshape(n, -1) for m in mask], -1)
    return np.asarray(mask).astype(bool).reshape(n, -1)


def _gives_masks(env) -> bool:
    """Whether the env's reset info holds gymnasium's `info["action_mask"]` (one reset, seed
    0). A reset that raises says no here: the run's own first reset reports its error in one
    line, as it does for any env."""
    try:
        _, info = env.reset(seed=0)
    except Exception:
        return False
    return isinstance(info, dict) and MASK_KEY in info


@functools.cache
def _probe(name: str, kwargs: tuple[tuple[str, Any], ...]) -> _Probe:
    import gymnasium

    env_id = PREFIX + name
    env = make_env(name, dict(kwargs))
    try:
        obs_space = env.observation_space
        if not isinstance(obs_space, gymnasium.spaces.Box):
            raise ValueError(f"{env_id}: cannot flatten its observations ({obs_space})")
        size = int(np.prod(obs_space.shape))
        low = np.asarray(obs_space.low, np.float32).reshape(size)
        high = np.asarray(obs_space.high, np.float32).reshape(size)
        action_space = _space(env_id, env.action_space)
        spec = env.spec
        limit = None if spec is None else spec.max_episode_steps
        threshold = None if spec is None else spec.reward_threshold
        return _Probe(
            Box(low=low, high=high, dtype=np.float32),
            action_space,
            None if limit is None else int(limit),
            None if threshold is None else float(threshold),
            _gives_masks(env),
        )
    finally:
        env.close()


@dataclasses.dataclass(frozen=True)
class GymnasiumEnv(AdaptedEnv[None, GymParams]):
    """gymnasium's env `name` as seen by jaxppo's learner (see the module docstring)."""

    PREFIX = PREFIX
    build = staticmethod(_probe)  # gymnasium's env made once, closed, and its spaces read

    @property
    def reward_threshold(self) -> float | None:  # type: ignore[override]
        return self.built.reward_threshold

    @property
    def default_params(self) -> GymParams:
        return GymParams(self.built.max_episode_steps)

    @property
    def observation_space(self) -> Box:
        return self.built.observation_space

    @property
    def action_space(self) -> Space:
        return self.built.action_space

    @property
    def has_action_mask(self) -> bool:  # type: ignore[override]
        return self.built.has_action_mask

    def make(self, **extra):
        """One gymnasium env (observations flattened); `extra` e.g. `render_mode`."""
        return make_env(self.name, dict(self.kwargs), **extra)

    def make_vec(self, num_envs: int, mode: str = "sync", **vector_options):
        """gymnasium's vector env of `num_envs` (observations flattened)."""
        return make_vec(self.name, dict(self.kwargs), num_envs, mode, **vector_options)

    def _python_only(self):
        raise ValueError(
            f"{self.id} is stepped by gymnasium in Python: it has no jittable reset or step "
            "(train it on the gymnasium backend, evaluate it on gymnasium)"
        )

    def reset(self, key, params):
        self._python_only()

    def observe(self, state, params):
        self._python_only()

    def step(self, key, state, action, params):
        self._python_only()


def make_gym(env_id: str, **kwargs) -> GymnasiumEnv:
    """`envs.make`'s branch for `gym:<id>`; ValueError (one line) if anything is wrong."""
    if env_id == PREFIX:
        raise ValueError(f"gym ids name a gymnasium env after the prefix, e.g. {PREFIX}CartPole-v1")
    return GymnasiumEnv.from_id(env_id, **kwargs)
