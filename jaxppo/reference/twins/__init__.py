"""gymnasium's twin of each native jaxppo env (`get(env_id)`), one module per env."""

from __future__ import annotations

import importlib

from jaxppo.envs.native import NATIVE_ENVS, NativeEnv
from jaxppo.reference.twins.base import Cases, Tolerances, Twin, concat_cases


def _twin_of(entry: NativeEnv) -> Twin:
    """The twin `entry` names (`module.Class` of this package, never a module from outside)."""
    module, name = entry.twin.rsplit(".", 1)
    twin = getattr(importlib.import_module(f"{__name__}.{module}"), name)()
    if twin.env_id != entry.id:
        raise TypeError(f"{entry.twin} is the twin of {twin.env_id}, not of {entry.id}")
    return twin


_TWINS: dict[str, Twin] = {entry.id: _twin_of(entry) for entry in NATIVE_ENVS}


def get(env_id: str) -> Twin:
    """The twin of `env_id`.

    Raises:
      KeyError: for an env without a twin (callers refuse it in one line).
    """
    return _TWINS[env_id]


def has_twin(env_id: str) -> bool:
    return env_id in _TWINS


def ids() -> tuple[str, ...]:
    return tuple(sorted(_TWINS))


__all__ = ["Cases", "Tolerances", "Twin", "concat_cases", "get", "has_twin", "ids"]
