"""XLA flags jaxppo sets by default, before JAX starts its CPU backend.

XLA:CPU compiles with LLVM at -O3. On jaxppo's programs -O2 emits code that runs as fast
(steady SPS within noise, results bit-identical: float semantics are the same, only how
hard LLVM searches) and compiles the update in 15-25% less time, which is a fifth of a
default run. `benchmarks/paired.py --b-env ...` measures it.

The defaults go into `XLA_FLAGS` when `jaxppo` is imported (XLA reads the variable once, when
the backend starts; importing jaxppo after the first JAX computation leaves them unused).
A flag the user set keeps the user's value; `JAXPPO_XLA_DEFAULTS=0` adds none. Peers that
the benchmark runs get the environment as it was before (`original_environ`).
"""

from __future__ import annotations

import os

DEFAULTS = ("--xla_backend_optimization_level=2",)
_OFF = ("0", "off", "false", "no")
# What XLA_FLAGS was before jaxppo's defaults, carried to jaxppo's own child processes.
_BEFORE = "JAXPPO_XLA_FLAGS_BEFORE"
_UNSET = "(unset)"


def _name(flag: str) -> str:
    return flag.split("=", 1)[0]


def with_defaults(flags: str) -> str:
    """`flags` (XLA_FLAGS text) plus each default the text does not already set."""
    given = {_name(f) for f in flags.split()}
    added = [f for f in DEFAULTS if _name(f) not in given]
    return " ".join([*added, flags]).strip()


def apply_defaults() -> None:
    if os.environ.get("JAXPPO_XLA_DEFAULTS", "").lower() in _OFF:
        return
    os.environ.setdefault(_BEFORE, os.environ.get("XLA_FLAGS", _UNSET))
    os.environ["XLA_FLAGS"] = with_defaults(os.environ.get("XLA_FLAGS", ""))


def original_environ() -> dict[str, str]:
    """This process's environment with XLA_FLAGS as it was before jaxppo's defaults."""
    env = dict(os.environ)
    before = env.pop(_BEFORE, None)
    if before == _UNSET:
        env.pop("XLA_FLAGS", None)
    elif before is not None:
        env["XLA_FLAGS"] = before
    return env
