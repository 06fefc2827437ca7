"""Arithmetic that reproduces numpy's float64 rounding inside XLA (for bit-exact twins).

XLA's CPU compiler lets LLVM contract a multiply followed by an add into one fused
multiply-add, which skips the product's rounding; numpy rounds every operation. Neither
`optimization_barrier` nor `reduce_precision` survives XLA's simplifier, but
`copysign(|x|, x)` (an identity for every x, NaN, ±0 and ±inf included) does, and it stands
between the multiply and the add. Every env that promises bit-for-bit parity with gymnasium
under x64 wraps each product that meets an addition in `rounded`; in float32 the fused form is
kept (faster, and no less accurate). The x64 parity tests fail if a future XLA sees through it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def rounded(x: jax.Array) -> jax.Array:
    """`x`, rounded before it is added to anything (a no-op unless `x` is float64)."""
    if x.dtype == jnp.float64:
        return jnp.copysign(jnp.abs(x), x)
    return x
