"""JAX's persistent compilation cache, on by default for the command line and the Python API.

A second run of the same config then loads the compiled update from disk instead of
compiling it again. Set `JAXPPO_COMPILE_CACHE=0` to turn it off, or to a folder to move it
(default `~/.cache/jaxppo/xla`). From Python (`jaxppo.train`, `jaxppo.make_train`) a cache
folder the caller gave JAX already (`jax_compilation_cache_dir`) is kept as it is.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax


def cache_dir() -> Path | None:
    setting = os.environ.get("JAXPPO_COMPILE_CACHE", "")
    if setting.lower() in ("0", "off", "false", "no"):
        return None
    if setting:
        return Path(setting).expanduser()
    return Path.home() / ".cache" / "jaxppo" / "xla"


def enable() -> Path | None:
    """Points JAX's persistent cache at `cache_dir()`; returns it (None when disabled)."""
    path = cache_dir()
    if path is None:
        return None
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    # Cache even quick compiles: a run compiles only a few programs, all worth keeping.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def enable_unless_configured() -> Path | None:
    """`enable()`, unless JAX already has a cache folder (the caller's own choice, or an
    earlier call's): then that folder stays, and is returned."""
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    return enable()
