"""Checkpoints: the whole `TrainState` plus config and versions, written atomically.

Format: one msgpack file (flax serialization) holding `{"format", "versions", "config",
"state"}`. It is written to a temporary file in the same folder, fsynced and renamed over the
old one, so a reader sees either the previous checkpoint or the new one, never half of one;
a temporary file left by a crash is never read.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import flax
import jax
import msgpack
import numpy as np
from flax import serialization

from jaxppo._version import __version__

FORMAT = 1
CHECKPOINT_NAME = "checkpoint.msgpack"


class CheckpointError(RuntimeError):
    """A missing, corrupt or mismatched checkpoint."""


def package_versions() -> dict[str, str]:
    import gymnasium
    import jaxlib
    import numpy
    import optax

    return {
        "jaxppo": __version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
    }


def to_host(state: Any) -> Any:
    """Typed PRNG keys become their raw uint32 data; everything is pulled to numpy."""
    state = jax.tree_util.tree_map(
        lambda x: jax.random.key_data(x) if _is_key(x) else x, state, is_leaf=_is_key
    )
    return jax.device_get(state)


def _is_key(x: Any) -> bool:
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _from_host(restored: Any, target: Any) -> Any:
    return jax.tree_util.tree_map(
        lambda r, t: jax.random.wrap_key_data(r) if _is_key(t) else r,
        restored,
        target,
        is_leaf=_is_key,
    )


def _same_kind(a, b) -> bool:
    a, b = np.dtype(a), np.dtype(b)
    return a == b or (a.kind == b.kind == "f")


def write_atomic(path: Path, data: bytes) -> None:
    """Writes `data` to `path` via a same-folder temporary file and an atomic rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save(run_dir: str | Path, state: Any, config: dict) -> Path:
    """Saves `state` (a TrainState, on device or host) with the flat `config` dict."""
    path = Path(run_dir) / CHECKPOINT_NAME
    payload = {
        "format": FORMAT,
        "versions": package_versions(),
        "config": json.dumps(config, sort_keys=True),
        "state": serialization.to_state_dict(to_host(state)),
    }
    write_atomic(path, serialization.msgpack_serialize(payload))
    return path


def load(run_dir: str | Path, target: Any, config: dict | None = None) -> tuple[Any, dict]:
    """Restores a checkpoint into the structure of `target` (a TrainState of the same config).

    Args:
      run_dir: the run folder holding `checkpoint.msgpack`.
      target: a state with the expected structure (e.g. `jax.eval_shape` of `init`).
      config: if given, the checkpoint's config must equal it.

    Returns:
      `(state, payload)`; `payload` has the saved `config` (dict) and `versions`.

    Raises:
      CheckpointError: missing file, corrupt bytes, other format, other config or structure.
    """
    path = Path(run_dir) / CHECKPOINT_NAME
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {str(path)!r}")
    try:
        payload = serialization.msgpack_restore(path.read_bytes())
        saved_config = json.loads(payload["config"])
        fmt = payload["format"]
        state_dict = payload["state"]
    except (ValueError, KeyError, TypeError, msgpack.exceptions.ExtraData) as e:
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt or truncated ({e})") from None
    except Exception as e:  # msgpack raises several unrelated types on garbage input
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt or truncated ({e})") from None
    if fmt != FORMAT:
        raise CheckpointError(f"checkpoint {str(path)!r} has format {fmt}; expected {FORMAT}")
    if config is not None and saved_config != config:
        diff = sorted(
            k for k in set(config) | set(saved_config) if config.get(k) != saved_config.get(k)
        )
        raise CheckpointError(
            f"checkpoint {str(path)!r} was written for another config "
            f"(fields differ: {', '.join(diff)})"
        )
    host_target = to_host(jax.tree_util.tree_map(lambda x: x, target))
    try:
        restored = serialization.from_state_dict(host_target, state_dict)
        shapes_ok = jax.tree_util.tree_all(
            jax.tree_util.tree_map(
                lambda r, t: r.shape == t.shape and _same_kind(r.dtype, t.dtype),
                restored,
                host_target,
            )
        )
        # A float32 run read under x64 (or back): same values, the precision JAX runs in.
        restored = jax.tree_util.tree_map(
            lambda r, t: np.asarray(r, t.dtype), restored, host_target
        )
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not match the expected state ({e})"
        ) from None
    if not shapes_ok:
        raise CheckpointError(f"checkpoint {str(path)!r} does not match the expected state shapes")
    return _from_host(restored, target), {
        "config": saved_config,
        "versions": payload.get("versions", {}),
    }
