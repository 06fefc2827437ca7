"""Checkpoints: every seed's `TrainState` plus config and versions, checksummed, atomic.

File layout: an 8-byte magic, the SHA-256 of the body, then the body: one msgpack map (flax
serialization) holding `{"format", "versions", "config", "update", "state"}`, where `state`
has a leading seed axis `[S, ...]`. It is written through `files.write_atomic`, so a
reader sees the previous checkpoint or the new one, never half of one; the checksum makes a
flipped byte a refused checkpoint (kept in place for inspection) instead of a corrupt policy.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path
from typing import Any

import flax
import jax
import numpy as np
from flax import serialization

from jaxppo._version import __version__
from jaxppo.errors import CheckpointError, ConfigError, RunFolderError
from jaxppo.ppo.placement import PLACEMENT_FIELDS
from jaxppo.ppo.stacking import over_seeds
from jaxppo.ppo.update import TrainState, make_init
from jaxppo.store.files import read_bounded, write_atomic
from jaxppo.store.spec import RunSpec, member_inputs

FORMAT = 2  # 2: checksummed, seed axis; 1 (unchecksummed, one seed) is no longer read
MAGIC = b"JXPPOCK2"
_DIGEST = 32


@functools.cache  # every checkpoint records them; asking imports packages, once is enough
def package_versions() -> dict[str, str]:
    import gymnasium
    import jaxlib
    import optax

    return {
        "jaxppo": __version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
    }


def _is_key(x: Any) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def to_host(state: Any) -> Any:
    """Typed PRNG keys become their raw uint32 data; everything is pulled to numpy."""
    state = jax.tree_util.tree_map(
        lambda x: jax.random.key_data(x) if _is_key(x) else x, state, is_leaf=_is_key
    )
    return jax.device_get(state)


def _host_spec(x: Any) -> jax.ShapeDtypeStruct:
    """Shape and dtype a leaf has on the host (a typed key's raw uint32 data)."""
    if _is_key(x):
        return jax.eval_shape(jax.random.key_data, x)
    return jax.ShapeDtypeStruct(np.shape(x), np.dtype(x.dtype))


def _same_kind(a: np.dtype, b: np.dtype) -> bool:
    return a == b or (a.kind == b.kind == "f")


def encode(state: Any, config: dict, update: int) -> bytes:
    body = serialization.msgpack_serialize(
        {
            "format": FORMAT,
            "versions": package_versions(),
            "config": json.dumps(config, sort_keys=True),
            "update": int(update),
            "state": serialization.to_state_dict(to_host(state)),
        }
    )
    return MAGIC + hashlib.sha256(body).digest() + body


def save(path: str | Path, state: Any, config: dict, update: int) -> Path:
    """Writes `state` (a stacked TrainState, on device or host) atomically to `path`."""
    path = Path(path)
    data = encode(state, config, update)
    try:
        write_atomic(path, data)
    except OSError as e:
        raise CheckpointError(f"cannot write checkpoint {str(path)!r}: {e.strerror or e}") from None
    return path


def _size_limit(expected: Any) -> int:
    """The most bytes a checkpoint of the state `expected` (`ShapeDtypeStruct`s) can take:
    its arrays at up to 8 bytes a value (a float64 run read in float32), plus the config,
    versions and msgpack framing."""
    values = sum(int(np.prod(leaf.shape)) for leaf in jax.tree_util.tree_leaves(expected))
    return 8 * values + (1 << 20)


def _decode(path: Path, limit: int) -> dict:
    try:
        data = read_bounded(path, limit)
    except RunFolderError as e:
        raise CheckpointError(str(e)) from None
    if not data.startswith(MAGIC):
        raise CheckpointError(
            f"checkpoint {str(path)!r} is not a jaxppo format-{FORMAT} checkpoint "
            "(wrong header; kept as it is)"
        )
    digest, body = data[len(MAGIC) : len(MAGIC) + _DIGEST], data[len(MAGIC) + _DIGEST :]
    if hashlib.sha256(body).digest() != digest:
        raise CheckpointError(
            f"checkpoint {str(path)!r} is corrupt (checksum mismatch); kept for inspection"
        )
    try:
        payload = serialization.msgpack_restore(body)
        payload["config"] = json.loads(payload["config"])
        for name in ("format", "update", "state"):
            payload[name]  # noqa: B018 -- presence check
    except Exception as e:  # msgpack raises several unrelated types on garbage input
        raise CheckpointError(f"checkpoint {str(path)!r} is unreadable ({e})") from None
    return payload


def _as_current(saved: Any, path: Path) -> Any:
    """The config a checkpoint saved, as this version writes it: read like a config.json of
    its format, so that fields added since (their defaults mean "as before") and an older
    format number do not make an older run's checkpoint "another config"."""
    try:
        return RunSpec.from_json(saved, f"checkpoint {str(path)!r}'s config").to_json()
    except ConfigError:
        return saved  # reported as the config that differs, below


def _without_placement(config: Any) -> Any:
    """A run's flat config without the fields that say where it trains (`PLACEMENT_FIELDS`):
    an agent's state does not depend on them, so a run resumes on another device count."""
    if not isinstance(config, dict):
        return config
    return {k: v for k, v in config.items() if k not in PLACEMENT_FIELDS}


def _with_absent_nones(template: Any, saved: Any) -> Any:
    """`saved` (a state dict) with every key the `template`'s state dict holds as None but
    `saved` lacks put back as None: a field added to the state since (an action mask's, a
    recurrent state's), which a run without that feature leaves None, is absent from the
    checkpoints older versions wrote, and those still load."""
    if not isinstance(template, dict) or not isinstance(saved, dict):
        return saved
    merged = {k: _with_absent_nones(template.get(k), v) for k, v in saved.items()}
    merged.update({k: None for k, v in template.items() if v is None and k not in saved})
    return merged


def load(path: str | Path, target: Any, config: dict | None = None) -> tuple[Any, dict]:
    """Restores the checkpoint at `path` into the structure of `target`.

    Args:
      path: the checkpoint file.
      target: the expected (stacked) state: arrays or `jax.ShapeDtypeStruct`s, e.g. from
        `jax.eval_shape` of the vmapped init.
      config: if given, the checkpoint's config must equal it.

    Returns:
      `(state, payload)`; `payload` has the saved `config` (dict), `update` and `versions`.

    Raises:
      CheckpointError: missing, corrupt (checksum), other format, config or structure.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {str(path)!r}")
    expected = jax.tree_util.tree_map(_host_spec, target, is_leaf=_is_key)
    payload = _decode(path, _size_limit(expected))
    if payload["format"] != FORMAT:
        raise CheckpointError(
            f"checkpoint {str(path)!r} has format {payload['format']}; expected {FORMAT}"
        )
    if config is not None:  # where the run trains is not what it computes
        config, saved = _without_placement(config), _without_placement(payload["config"])
        if saved != config:
            saved = _without_placement(_as_current(saved, path))
    if config is not None and saved != config:
        diff = sorted(k for k in set(config) | set(saved) if config.get(k) != saved.get(k))
        raise CheckpointError(
            f"checkpoint {str(path)!r} was written for another config "
            f"(fields differ: {', '.join(diff)})"
        )
    try:
        saved_state = _with_absent_nones(serialization.to_state_dict(expected), payload["state"])
        restored = serialization.from_state_dict(expected, saved_state)
        pairs = list(
            zip(
                jax.tree_util.tree_leaves(restored),
                jax.tree_util.tree_leaves(expected),
                strict=True,
            )
        )
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not match the expected state ({e})"
        ) from None
    if not all(
        isinstance(r, np.ndarray | np.generic)
        and r.shape == s.shape
        and _same_kind(np.dtype(r.dtype), np.dtype(s.dtype))
        for r, s in pairs
    ):
        raise CheckpointError(f"checkpoint {str(path)!r} does not match the expected state shapes")
    # A float32 run read under x64 (or back): same values, the precision JAX runs in.
    restored = jax.tree_util.tree_map(lambda r, s: np.asarray(r, s.dtype), restored, expected)
    state = jax.tree_util.tree_map(
        lambda r, t: jax.random.wrap_key_data(r) if _is_key(t) else r,
        restored,
        target,
        is_leaf=_is_key,
    )
    return state, {k: payload.get(k) for k in ("config", "update", "versions")}


def state_template(spec: RunSpec) -> TrainState:
    """Shapes and dtypes of a run's stacked state (what its checkpoint holds); no compute."""
    config = spec.config
    keys, hparams = member_inputs(spec)
    template = jax.eval_shape(over_seeds(config, make_init(config), stacked=2), keys, hparams)
    if not config.backend_traits().envs_in_state:  # the host holds the environments' state
        template = template.replace(env=template.env._replace(env_state=()))
    return template
