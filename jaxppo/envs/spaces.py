"""Box spaces that mirror gymnasium's, usable inside and outside `jit`."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Box:
    """A box in R^n with the same `low`, `high`, `shape` and `dtype` as `gymnasium.spaces.Box`.

    The bounds are numpy arrays (host constants), so the space is static configuration and
    never a traced value. Equality and hashing go by value so that an environment holding a
    space stays a valid static argument for `jit`.
    """

    low: np.ndarray
    high: np.ndarray
    dtype: np.dtype = np.dtype(np.float32)

    def __post_init__(self):
        dtype = np.dtype(self.dtype)
        low = np.asarray(self.low, dtype=dtype)
        high = np.broadcast_to(np.asarray(self.high, dtype=dtype), low.shape).copy()
        if np.any(low > high):
            raise ValueError(f"Box: low must be <= high, got low={low}, high={high}")
        object.__setattr__(self, "dtype", dtype)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.low.shape

    def contains(self, x) -> bool:
        """Host-side membership test with gymnasium's semantics (shape and bounds)."""
        x = np.asarray(x)
        return bool(x.shape == self.shape and np.all(x >= self.low) and np.all(x <= self.high))

    def to_gymnasium(self):
        """The equivalent `gymnasium.spaces.Box`."""
        import gymnasium

        return gymnasium.spaces.Box(low=self.low, high=self.high, dtype=self.dtype)

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, Box)
            and self.dtype == other.dtype
            and self.shape == other.shape
            and np.array_equal(self.low, other.low)
            and np.array_equal(self.high, other.high)
        )

    def __hash__(self) -> int:
        return hash((self.dtype.str, self.shape, self.low.tobytes(), self.high.tobytes()))

    def __repr__(self) -> str:
        return f"Box({self.low}, {self.high}, {self.shape}, {self.dtype})"


def float_dtype() -> jnp.dtype:
    """The float dtype JAX is running in: float64 under `JAX_ENABLE_X64=1`, else float32."""
    return jnp.dtype(jnp.result_type(float))
