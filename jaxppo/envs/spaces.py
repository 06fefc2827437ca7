"""Box, Discrete and MultiDiscrete spaces that mirror gymnasium's, usable in and out of `jit`."""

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


@dataclasses.dataclass(frozen=True)
class Discrete:
    """`{start, start + 1, ..., start + n - 1}`, as `gymnasium.spaces.Discrete(n, start=start)`.

    Actions are integers; gymnasium hands them to an env as `np.int64`, and jaxppo's envs take
    any integer array (int32 inside `jit`). Frozen and hashable: static configuration.
    """

    n: int
    start: int = 0

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, int | np.integer) or self.n < 1:
            raise ValueError(f"Discrete: n must be a positive integer, got {self.n!r}")
        if isinstance(self.start, bool) or not isinstance(self.start, int | np.integer):
            raise ValueError(f"Discrete: start must be an integer, got {self.start!r}")
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "start", int(self.start))

    dtype = np.dtype(np.int64)  # a class attribute, not a field: gymnasium's dtype

    @property
    def shape(self) -> tuple[int, ...]:
        return ()

    def contains(self, x) -> bool:
        """Host-side membership test with gymnasium's semantics: an integer scalar (Python
        int or a 0-d integer array) in `[start, start + n)`."""
        if isinstance(x, bool):
            return False
        if isinstance(x, int):
            value = x
        else:
            x = np.asarray(x)
            if x.shape != () or not np.issubdtype(x.dtype, np.integer):
                return False
            value = int(x)
        return self.start <= value < self.start + self.n

    def to_gymnasium(self):
        """The equivalent `gymnasium.spaces.Discrete`."""
        import gymnasium

        return gymnasium.spaces.Discrete(self.n, start=self.start)

    def __repr__(self) -> str:
        return (
            f"Discrete({self.n})" if self.start == 0 else f"Discrete({self.n}, start={self.start})"
        )


@dataclasses.dataclass(frozen=True)
class MultiDiscrete:
    """One integer per dimension, dimension `i` in `[start[i], start[i] + nvec[i])`, as
    `gymnasium.spaces.MultiDiscrete(nvec, start=start)` for a one-dimensional `nvec`.

    gymnasium's `MultiBinary(n)` is this space with `nvec = (2,) * n` and `dtype` int8 (its
    dtype): `dtype` is only what an action is handed to gymnasium as. Frozen and hashable.
    """

    nvec: tuple[int, ...]
    start: tuple[int, ...] | None = None
    dtype: np.dtype = np.dtype(np.int64)

    def __post_init__(self):
        nvec = tuple(int(n) for n in np.asarray(self.nvec).reshape(-1))
        if not nvec or min(nvec) < 1 or np.asarray(self.nvec).ndim != 1:
            raise ValueError(f"MultiDiscrete: nvec must be positive integers [D], got {self.nvec}")
        start = (0,) * len(nvec) if self.start is None else tuple(int(s) for s in self.start)
        if len(start) != len(nvec):
            raise ValueError(f"MultiDiscrete: start has {len(start)} entries, nvec {len(nvec)}")
        object.__setattr__(self, "nvec", nvec)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "dtype", np.dtype(self.dtype))

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self.nvec),)

    def contains(self, x) -> bool:
        """Host-side membership test with gymnasium's semantics: integers `[D]` in range."""
        x = np.asarray(x)
        if x.shape != self.shape or not np.issubdtype(x.dtype, np.integer):
            return False
        low = np.asarray(self.start)
        return bool(np.all(x >= low) and np.all(x < low + np.asarray(self.nvec)))

    def to_gymnasium(self):
        """The equivalent `gymnasium.spaces.MultiDiscrete` (or `MultiBinary` for int8 2s)."""
        import gymnasium

        if self.dtype == np.int8 and set(self.nvec) == {2} and not any(self.start):
            return gymnasium.spaces.MultiBinary(len(self.nvec))
        return gymnasium.spaces.MultiDiscrete(
            np.asarray(self.nvec), dtype=self.dtype, start=np.asarray(self.start)
        )

    def __repr__(self) -> str:
        start = f", start={list(self.start)}" if any(self.start) else ""
        return f"MultiDiscrete({list(self.nvec)}{start})"


Space = Box | Discrete | MultiDiscrete


def float_dtype() -> jnp.dtype:
    """The float dtype JAX is running in: float64 under `JAX_ENABLE_X64=1`, else float32."""
    return jnp.dtype(jnp.result_type(float))
