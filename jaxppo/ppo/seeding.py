"""Seeds as PRNG keys: every integer in [0, 2^64) names its own stream.

`jax.random.key(seed)` keeps only the low 32 bits of a seed unless x64 is on (so seed 2^32
would alias seed 0). Here a seed's two 32-bit words become the threefry key's two words
directly, which is exactly `jax.random.key(seed)` for every seed below 2^32.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

SEED_LIMIT = 2**64


def key_data_from_seed(seed: int) -> np.ndarray:
    """The threefry key data `[2] uint32` of `seed` (high word, low word)."""
    seed = int(seed)
    if not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"seed must be in [0, 2^64), got {seed}")
    return np.array([seed >> 32, seed & 0xFFFFFFFF], np.uint32)


def key_from_seed(seed: int) -> jax.Array:
    """A typed threefry key for a seed in [0, 2^64)."""
    return jax.random.wrap_key_data(key_data_from_seed(seed), impl="threefry2x32")


def keys_from_seeds(seeds: Sequence[int]) -> jax.Array:
    """Typed keys `[S]`, one per seed."""
    data = np.stack([key_data_from_seed(s) for s in seeds])
    return jax.random.wrap_key_data(data, impl="threefry2x32")
