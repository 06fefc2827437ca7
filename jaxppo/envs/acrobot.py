"""Acrobot-v1 as pure JAX functions, matching `gymnasium/envs/classic_control/acrobot.py`.

The arithmetic follows gymnasium's `AcrobotEnv.step` operation by operation ("book" dynamics,
no torque noise): the state augmented with the torque is integrated over one `dt` by
gymnasium's `rk4` (four evaluations of `_dsdt`, `y0 + dt2 * k1`, ...,
`y0 + dt / 6 * (k1 + 2 k2 + 2 k3 + k4)`, elementwise float64), then the angles are wrapped
by gymnasium's `wrap` (a loop adding or subtracting `2π`, reproduced as a bounded
`lax.while_loop`: a remainder rounds differently) and the velocities clipped by `bound`.
Every float64 product that meets an addition is `rounded` (XLA would fuse it into an FMA).

Squares: gymnasium squares numpy float64 *scalars* (`dtheta2**2`, `d2**2`, ...), which calls
libm's `pow`; glibc's `pow(x, 2)` is not correctly rounded in near-ties (about 1 input in
1,000 differs from `x * x` by an ulp). `pow2` calls the same `pow` through XLA's `power` with
an exponent XLA cannot see as the constant 2 (it would otherwise emit `x * x`). `np.sin` /
`np.cos` of float64 scalars and XLA's agree bit for bit on this platform. So under
`JAX_ENABLE_X64=1`, on CPU, the next state, observation, reward and `terminated` are
gymnasium's bit for bit, with params passed in or closed over by `jit` (then XLA folds them
as constants and would reassociate `(x + c1) + c2`: `rounded` keeps numpy's partial sums).
Only a step whose *state* is a compile-time constant squares by multiplication (XLA's constant
folder does).

The reset: gymnasium draws the four fields from U(low, high) and stores them as float32
(`.astype(np.float32)`); so does jaxppo (the state keeps float_dtype(), float32 values).
gymnasium's reset observation then takes numpy's float32 `sin`/`cos` of that float32 state,
which differ from the rounded float64 ones `observe` returns by one float32 ulp in 0.17% of
reset observations (1% in float32 mode, XLA's float32 `sin`/`cos`); every observation after a
step is computed from float64 on both sides.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxppo.envs import kwargs
from jaxppo.envs.environment import Environment
from jaxppo.envs.numerics import rounded
from jaxppo.envs.spaces import Box, Discrete, float_dtype

# gymnasium's `AVAIL_TORQUE`: action 0, 1, 2 apply -1, 0, +1 to the actuated joint.
AVAIL_TORQUE = (-1.0, 0.0, 1.0)
# `wrap`'s loops run at most this many times each (|θ| up to ~6,000 rad stay bit-exact);
# beyond, a closed-form remainder finishes the wrap (gymnasium would loop for as long as it
# takes, forever at ±inf).
WRAP_MAX_ITERATIONS = 1000


@struct.dataclass
class AcrobotParams:
    """Physics constants, velocity bounds and reset bounds (gymnasium's defaults). A pytree.

    Names are gymnasium's class attributes, lower-cased (`LINK_MASS_1` -> `link_mass_1`);
    `g` is the constant `_dsdt` uses. gymnasium's `LINK_LENGTH_2` only draws the second link,
    and `LINK_MOI` is both links' moment of inertia.
    """

    dt: float = 0.2
    link_length_1: float = 1.0
    link_mass_1: float = 1.0
    link_mass_2: float = 1.0
    link_com_pos_1: float = 0.5
    link_com_pos_2: float = 0.5
    link_moi: float = 1.0
    g: float = 9.8
    max_vel_1: float = 4 * math.pi
    max_vel_2: float = 9 * math.pi
    max_episode_steps: int = 500
    # gymnasium's `reset(options={"low": ..., "high": ...})`: every field ~ U(low, high).
    reset_low: float = -0.1
    reset_high: float = 0.1


@struct.dataclass
class AcrobotState:
    """The full simulator state, in the order of gymnasium's `env.unwrapped.state`."""

    theta1: jax.Array  # [] float, first joint's angle (0: hanging down), wrapped to [-π, π]
    theta2: jax.Array  # [] float, second joint's angle relative to the first, wrapped
    dtheta1: jax.Array  # [] float, in [-max_vel_1, max_vel_1] after any step
    dtheta2: jax.Array  # [] float, in [-max_vel_2, max_vel_2] after any step
    time: jax.Array  # [] int32, steps taken since the last reset


PARAM_NAMES = kwargs.field_names(AcrobotParams)
_DEFAULTS = AcrobotParams()
# gymnasium's constructor takes only `render_mode`: the make kwargs are the time limit alone;
# the physics constants are params only (`AcrobotParams(dt=0.05)`), as gymnasium keeps them
# as plain attributes (`env.unwrapped.dt = 0.05`).
_RULES = {"max_episode_steps": kwargs.POSITIVE_INT}


def pow2(x: jax.Array) -> jax.Array:
    """`x ** 2` as numpy squares a float64 scalar: libm's `pow(x, 2.0)` (float64 only).

    XLA's `power` calls libm's `pow`, but LLVM rewrites a constant exponent 2 into `x * x`;
    the exponent `2 + 0·x` is 2 for every finite `x` and no IEEE-respecting compiler can fold
    it (0·inf is NaN), so `pow` itself is called. `±inf` is handled apart (its `0·x` is NaN).
    In float32 (no bit-exact twin) it is the plain product.
    """
    if x.dtype != jnp.float64:
        return x * x
    return jnp.where(jnp.isinf(x), jnp.inf, jax.lax.pow(x, 2.0 + 0.0 * x))


def wrap(x: jax.Array, low: jax.Array, high: jax.Array) -> jax.Array:
    """gymnasium's `wrap(x, m, M)`: `while x > M: x -= M - m`, then `while x < m: x += M - m`.

    Each subtraction rounds, so this is not a remainder in floating point; the loops are
    reproduced (at most `WRAP_MAX_ITERATIONS` each, then a remainder). NaN passes through.
    """
    diff = high - low

    def loop(x, needs, move):
        def cond(carry):
            x, i = carry
            return jnp.any(needs(x)) & (i < WRAP_MAX_ITERATIONS)

        def body(carry):
            x, i = carry
            return jnp.where(needs(x), move(x), x), i + 1

        x, _ = jax.lax.while_loop(cond, body, (x, jnp.zeros((), jnp.int32)))
        # Only past the bound: gymnasium's loop would go on; finish with a remainder.
        return jnp.where(needs(x), jnp.remainder(x - low, diff) + low, x)

    x = loop(x, lambda v: v > high, lambda v: v - diff)
    return loop(x, lambda v: v < low, lambda v: v + diff)


@dataclasses.dataclass(frozen=True)
class Acrobot(kwargs.FromKwargs, Environment[AcrobotState, AcrobotParams]):
    """Gymnasium's Acrobot-v1 with its 500-step time limit built in as `truncated`.

    `overrides` holds the make kwargs (`max_episode_steps`) as sorted `(name, value)` pairs,
    so the environment stays hashable and a valid static argument of `jit`; `default_params`
    follows them.
    """

    id: str = "Acrobot-v1"
    overrides: tuple[tuple[str, Any], ...] = ()
    params_cls = AcrobotParams
    kwarg_rules = _RULES
    reward_threshold = -100.0  # gymnasium's registry value for Acrobot-v1
    # gymnasium's `torque_noise_max` is 0: the step draws nothing.
    deterministic_step = True  # class attribute, not a field

    @property
    def observation_space(self) -> Box:
        p = self.default_params
        high = np.array([1.0, 1.0, 1.0, 1.0, p.max_vel_1, p.max_vel_2], dtype=np.float32)
        return Box(low=-high, high=high, dtype=np.float32)

    @property
    def action_space(self) -> Discrete:
        return Discrete(3)  # torque -1, 0, +1

    def reset(self, key: jax.Array, params: AcrobotParams) -> tuple[jax.Array, AcrobotState]:
        dtype = float_dtype()
        # One draw of four uniforms, as gymnasium's `np_random.uniform(low, high, size=(4,))`,
        # stored as float32 as gymnasium's `.astype(np.float32)` does.
        low = jnp.asarray(params.reset_low, dtype)
        high = jnp.asarray(params.reset_high, dtype)
        values = jax.random.uniform(key, (4,), dtype, minval=low, maxval=high)
        theta1, theta2, dtheta1, dtheta2 = values.astype(jnp.float32).astype(dtype)
        state = AcrobotState(
            theta1=theta1,
            theta2=theta2,
            dtheta1=dtheta1,
            dtheta2=dtheta2,
            time=jnp.zeros((), jnp.int32),
        )
        return self.observe(state, params), state

    def step(
        self,
        key: jax.Array,
        state: AcrobotState,
        action: jax.Array,
        params: AcrobotParams,
    ) -> tuple[jax.Array, AcrobotState, jax.Array, jax.Array, jax.Array, dict]:
        """One step of gymnasium's `AcrobotEnv.step` (RK4 over `dt`) plus the `TimeLimit`.

        Args:
          key: unused (the dynamics are deterministic); kept for the common interface.
          state: the state before the step.
          action: `[]` integer (int32 or int64) in {0, 1, 2}, indexing `AVAIL_TORQUE` as
            gymnasium does (-1 and -2 index from the end as in Python; beyond, JAX clamps
            where gymnasium raises IndexError).
          params: physics constants.

        Returns:
          `(obs [6] float32, state, reward [], terminated [] bool, truncated [] bool, {})`.
        """
        del key
        dtype = float_dtype()
        f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
        torque = jnp.asarray(AVAIL_TORQUE, dtype)[jnp.reshape(jnp.asarray(action), ())]
        y0 = tuple(f(v) for v in (state.theta1, state.theta2, state.dtheta1, state.dtheta2))

        # gymnasium's `rk4(self._dsdt, s_augmented, [0, dt])`: one interval; the torque (the
        # augmented fifth entry) has derivative 0.0, so `a + h * 0.0` leaves it unchanged.
        dt = f(params.dt)
        dt2 = dt / 2.0
        k1 = _dsdt(y0, torque, params)
        k2 = _dsdt(tuple(y + rounded(dt2 * k) for y, k in zip(y0, k1, strict=True)), torque, params)
        k3 = _dsdt(tuple(y + rounded(dt2 * k) for y, k in zip(y0, k2, strict=True)), torque, params)
        k4 = _dsdt(tuple(y + rounded(dt * k) for y, k in zip(y0, k3, strict=True)), torque, params)
        dt6 = dt / 6.0
        # `2 * k` is exact (a doubling), so an FMA of it rounds as numpy does.
        theta1, theta2, dtheta1, dtheta2 = (
            y + rounded(dt6 * (a + 2 * b + 2 * c + d))
            for y, a, b, c, d in zip(y0, k1, k2, k3, k4, strict=True)
        )

        pi = f(np.pi)
        theta1 = wrap(theta1, -pi, pi)
        theta2 = wrap(theta2, -pi, pi)
        max_vel_1, max_vel_2 = f(params.max_vel_1), f(params.max_vel_2)
        dtheta1 = jnp.clip(dtheta1, -max_vel_1, max_vel_1)  # gymnasium's min(max(x, m), M)
        dtheta2 = jnp.clip(dtheta2, -max_vel_2, max_vel_2)

        time = state.time + 1
        new_state = AcrobotState(
            theta1=theta1, theta2=theta2, dtheta1=dtheta1, dtheta2=dtheta2, time=time
        )
        terminated = self.terminal(new_state)
        reward = jnp.where(terminated, f(0.0), f(-1.0))
        truncated = time >= params.max_episode_steps
        return self.observe(new_state, params), new_state, reward, terminated, truncated, {}

    @staticmethod
    def terminal(state: AcrobotState) -> jax.Array:
        """gymnasium's `_terminal`: the free end above the bar, `-cos θ1 - cos(θ2 + θ1) > 1`."""
        return -jnp.cos(state.theta1) - jnp.cos(state.theta2 + state.theta1) > 1.0

    def observe(self, state: AcrobotState, params: AcrobotParams | None = None) -> jax.Array:
        """`[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]`, in the state's precision, as float32."""
        obs = jnp.stack(
            [
                jnp.cos(state.theta1),
                jnp.sin(state.theta1),
                jnp.cos(state.theta2),
                jnp.sin(state.theta2),
                state.dtheta1,
                state.dtheta2,
            ]
        )
        return obs.astype(jnp.float32)


def _dsdt(s: tuple[jax.Array, ...], a: jax.Array, params: AcrobotParams) -> tuple[jax.Array, ...]:
    """gymnasium's `AcrobotEnv._dsdt` ("book"): `(θ̇1, θ̇2, θ̈1, θ̈2)` (the torque's 0.0 is
    implicit). Its expressions left to right, `(a * b * c)` being `((a * b) * c)`, the
    constants as gymnasium's Python floats (`lc1**2` is libm's `pow` there too)."""
    dtype = s[0].dtype
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    theta1, theta2, dtheta1, dtheta2 = s
    m1, m2 = f(params.link_mass_1), f(params.link_mass_2)
    l1, lc1, lc2 = f(params.link_length_1), f(params.link_com_pos_1), f(params.link_com_pos_2)
    i1 = i2 = f(params.link_moi)
    g = f(params.g)
    half_pi = f(np.pi / 2.0)
    cos2, sin2 = jnp.cos(theta2), jnp.sin(theta2)

    # `((c + x) + I1) + I2`: XLA reassociates a sum of constants `(x + c1) + c2` into
    # `x + (c1 + c2)` when params are compile-time constants (closed over by jit), which
    # rounds differently; `rounded` keeps each partial sum where numpy has it.
    d1 = (
        rounded(
            rounded(
                rounded(m1 * pow2(lc1))
                + rounded(m2 * (pow2(l1) + pow2(lc2) + rounded(2 * l1 * lc2 * cos2)))
            )
            + i1
        )
        + i2
    )
    d2 = rounded(m2 * (pow2(lc2) + rounded(l1 * lc2 * cos2))) + i2
    phi2 = rounded(m2 * lc2 * g * jnp.cos(theta1 + theta2 - half_pi))
    phi1 = (
        rounded(-m2 * l1 * lc2 * pow2(dtheta2) * sin2)
        - rounded(2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin2)
        + rounded((rounded(m1 * lc1) + rounded(m2 * l1)) * g * jnp.cos(theta1 - half_pi))
        + phi2
    )
    ddtheta2 = (
        a + rounded(d2 / d1 * phi1) - rounded(m2 * l1 * lc2 * pow2(dtheta1) * sin2) - phi2
    ) / (rounded(m2 * pow2(lc2)) + i2 - pow2(d2) / d1)
    ddtheta1 = -(rounded(d2 * ddtheta2) + phi1) / d1
    return dtheta1, dtheta2, ddtheta1, ddtheta2
