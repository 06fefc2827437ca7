"""Checked constructor parameters (gymnasium's make kwargs) for jaxppo's native envs.

Each env declares which parameters it takes and what each must be; `checked_overrides` turns
the kwargs a user gave into sorted `(name, value)` pairs, so the env stays hashable (a valid
static argument of `jit`) and equal physics means an equal env.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any, ClassVar

import jax
import numpy as np

from jaxppo.errors import ConfigError

EnvKwargs = tuple[tuple[str, Any], ...]  # sorted (name, value) pairs: hashable

# What a parameter must be (each rule's text is how the error says it).
POSITIVE_INT = "a positive integer below 2^31"  # a step count: int32 inside the program
INT32_MAX = 2**31 - 1
BOOL = "true or false"
NUMBER = "a finite number"
POSITIVE = "> 0"  # and finite
NON_NEGATIVE = ">= 0"  # and finite


def env_float_dtype() -> np.dtype:
    """The float dtype jax envs compute in: float32, or float64 under x64."""
    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64))


def checked_value(env_id: str, name: str, rule: str, value: Any) -> Any:
    """`value` checked against `rule`, as that rule converts it; ValueError (one line naming
    the env and the parameter) otherwise."""

    def bad(what: str = rule) -> ValueError:
        return ValueError(f"{env_id}: {name} must be {what}, got {value!r}")

    if rule == BOOL:
        if not isinstance(value, bool):
            raise bad()
        return value
    if rule == POSITIVE_INT:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise bad()
        if not 1 <= value <= INT32_MAX:
            raise bad()
        return int(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise bad(NUMBER)
    dtype = env_float_dtype()
    largest = float(np.finfo(dtype).max)
    if abs(float(value)) > largest:  # it would be inf inside the env
        raise bad(f"finite in {dtype.name}, the env's float (|x| <= {largest:.4g})")
    if (rule == POSITIVE and value <= 0) or (rule == NON_NEGATIVE and value < 0):
        raise bad()
    return float(value)


def checked_overrides(
    env_id: str, kwargs: Mapping[str, Any] | Any, defaults: Any, rules: Mapping[str, str]
) -> tuple[tuple[str, Any], ...]:
    """Checked, canonical overrides of the params dataclass `defaults`: sorted `(name, value)`.

    `kwargs` is a mapping or an iterable of pairs; `rules` maps each accepted name to its rule
    (`POSITIVE_INT`, `BOOL`, `NUMBER`, `POSITIVE`, `NON_NEGATIVE`). Values equal to the
    default are dropped.

    Raises:
      ValueError: one line naming the env and the parameter, for an unknown name (listing the
        known ones), a name given twice or a bad value.
    """
    items = list(kwargs.items() if isinstance(kwargs, Mapping) else kwargs)
    known = ", ".join(sorted(rules)) or "none"
    out: dict[str, Any] = {}
    for name, value in items:
        if name not in rules:
            raise ValueError(f"{env_id}: unknown parameter {name!r}; known parameters: {known}")
        if name in out:
            raise ValueError(f"{env_id}: parameter {name!r} is given twice")
        out[name] = checked_value(env_id, name, rules[name], value)
    return tuple(sorted((k, v) for k, v in out.items() if v != getattr(defaults, k)))


def field_names(params_cls: type) -> tuple[str, ...]:
    return tuple(sorted(f.name for f in dataclasses.fields(params_cls)))


class FromKwargs:
    """What a native env built from make kwargs shares (mixed into a frozen dataclass env
    with fields `id` and `overrides`, before `Environment`).

    The class says `params_cls` (its params dataclass, whose defaults are gymnasium's) and
    `kwarg_rules` (the kwargs it takes, each with its rule); `overrides` is normalised on
    construction by `checked_overrides`, and `default_params` applies it.
    """

    params_cls: ClassVar[type]
    kwarg_rules: ClassVar[Mapping[str, str]]

    def __post_init__(self):
        checked = checked_overrides(self.id, self.overrides, self.params_cls(), self.kwarg_rules)
        object.__setattr__(self, "overrides", checked)

    @classmethod
    def from_kwargs(cls, **kwargs):
        return cls(overrides=tuple(kwargs.items()))

    @property
    def default_params(self):
        return self.params_cls(**dict(self.overrides))


# --- env kwargs as a user writes them (a flag's text, a TOML table, a list of pairs) ---------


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


def normalize_env_kwargs(value: Any) -> Any:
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


def all_finite(value: Any) -> bool:
    """No float inside `value` (a number, or a list, tuple or table of them) is nan or inf."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(all_finite(v) for v in value)
    if isinstance(value, dict):
        return all(all_finite(v) for v in value.values())
    return True
