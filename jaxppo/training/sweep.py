"""Hyperparameter sweeps, planned: a grid or random search of traced values, per static group.

Traced hyperparameters (`lr`, `ent_coef`, ...) of all combinations train together in one run
folder (the combinations are its `RunSpec.sweep`), so a grid of 3 x 2 values x 4 seeds is one
compiled program spread over the cores. Static fields (`num_envs`, `hidden_sizes`, ...) change
the program: each static combination is a group, its own run, trained one after another
(`sweep_run`).
"""

from __future__ import annotations

import itertools
import math
from typing import Any, NamedTuple

import numpy as np

from jaxppo.config import Config, HyperParams, apply_overrides
from jaxppo.errors import ConfigError
from jaxppo.store.spec import Combo


class Range(NamedTuple):
    """`lo:hi` of a randomly searched hyperparameter."""

    low: float
    high: float

    @property
    def log_uniform(self) -> bool:
        """Positive ranges spanning a decade or more are searched on a log scale."""
        return self.low > 0 and self.high / self.low >= 10

    def sample(self, rng: np.random.Generator) -> float:
        if self.log_uniform:
            return float(np.exp(rng.uniform(np.log(self.low), np.log(self.high))))
        return float(rng.uniform(self.low, self.high))


class Group(NamedTuple):
    """One static combination and the traced combinations trained with it."""

    label: str  # its run folder's name: "num_envs=16" ("all" when nothing static is swept)
    config: Config
    combos: tuple[Combo, ...]  # `((),)` when nothing traced is swept
    static: tuple[tuple[str, Any], ...]  # the swept static fields and this group's values


def parse_hparam_values(name: str, text: str) -> list[float] | Range:
    """`a,b,c` (a grid's values) or `lo:hi` (a range for `--random`)."""
    try:
        if ":" in text:
            low, high = (float(part) for part in text.split(":"))
            if not (math.isfinite(low) and math.isfinite(high)) or low >= high:
                raise ValueError
            return Range(low, high)
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise ConfigError(
            f"--{name.replace('_', '-')} takes comma-separated numbers or a range lo:hi with "
            f"lo < hi, got {text!r}"
        ) from None


def plan(
    base: Config,
    hparams: HyperParams,
    traced: dict[str, list[float] | Range],
    static: dict[str, list[Any]],
    random: int | None = None,
    seed: int = 0,
) -> list[Group]:
    """The sweep's groups: the grid (or `random` samples) of traced values, per static combo.

    Every combination is validated here, before anything compiles.
    """
    for name, values in (*traced.items(), *static.items()):
        if isinstance(values, Range):
            continue
        seen = [v for i, v in enumerate(values) if v in values[:i]]
        if seen:  # two groups (or combinations) would write one folder, or train twice
            raise ConfigError(f"{name} lists {_text(seen[0])} twice; give each value once")
    ranges = [name for name, v in traced.items() if isinstance(v, Range)]
    if ranges and random is None:
        raise ConfigError(f"a range ({ranges[0]}=lo:hi) needs --random K; a grid takes a,b,c")
    names = list(traced)
    if random is None:
        combos = [
            tuple(zip(names, values, strict=True)) for values in itertools.product(*traced.values())
        ]
    else:
        if random < 1:
            raise ConfigError(f"random must be a positive integer, got {random}")
        rng = np.random.default_rng(seed)
        combos = [
            tuple(
                (n, v.sample(rng) if isinstance(v, Range) else float(rng.choice(v)))
                for n, v in traced.items()
            )
            for _ in range(random)
        ]
    combos = [tuple(sorted(c)) for c in combos] if names else [()]
    for combo in combos:
        hparams.replace(**dict(combo)).validate()
    fixed = {k: v[0] for k, v in static.items() if len(v) == 1}  # a plain override
    base, _ = apply_overrides(base, hparams, fixed)
    swept = {k: v for k, v in static.items() if len(v) > 1}
    groups = []
    for values in itertools.product(*swept.values()):
        overrides = dict(zip(swept, values, strict=True))
        config, _ = apply_overrides(base, hparams, overrides)
        config.validate()
        label = ",".join(f"{k}={_text(v)}" for k, v in overrides.items()) or "all"
        groups.append(Group(label, config, tuple(combos), tuple(overrides.items())))
    return groups


def _text(value: Any) -> str:
    if isinstance(value, tuple):
        return "x".join(str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)
