"""Pendulum-v1 as pure JAX functions, matching `gymnasium/envs/classic_control/pendulum.py`.

The arithmetic follows gymnasium's operation by operation, including its dtypes under numpy 2:
the action stays in its own dtype (float32 for gymnasium's action space), so the torque term
`3 / (m l^2) * u` and the cost `0.001 * u^2` are float32 products that are then added to the
float64 terms. Under `JAX_ENABLE_X64=1` this reproduces gymnasium's next state bit for bit.

One known, documented gap: gymnasium squares numpy *scalars* (`u**2`, `thdot**2`,
`angle_normalize(th)**2`), which calls libm's `pow`/`powf`; those are not correctly rounded in
near-tie cases (about 1 in 1,000 inputs, one ulp). jaxppo squares by multiplication, which is
correctly rounded, so under x64 the reward can differ from gymnasium's by up to two float32 ulps
of `0.001·u²` per step (≤ 9.3e-10 at |u| = 2; 4.7e-10 seen over `jaxppo check`'s 11,071 cases).
The state and the observation never depend on those squares.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxppo.envs import kwargs
from jaxppo.envs.environment import Environment
from jaxppo.envs.numerics import rounded
from jaxppo.envs.spaces import Box, float_dtype


@struct.dataclass
class PendulumParams:
    """Physics constants and reset bounds (gymnasium's defaults). A pytree: vmappable."""

    max_speed: float = 8.0
    max_torque: float = 2.0
    dt: float = 0.05
    g: float = 10.0
    m: float = 1.0
    l: float = 1.0  # noqa: E741 -- gymnasium's name for the rod length
    max_episode_steps: int = 200
    # gymnasium's `reset(options={"x_init": ..., "y_init": ...})`: theta ~ U(-x_init, x_init),
    # theta_dot ~ U(-y_init, y_init).
    x_init: float = float(np.pi)
    y_init: float = 1.0


@struct.dataclass
class PendulumState:
    """The full simulator state; inject any state with `state.replace(theta=..., ...)`."""

    theta: jax.Array  # [] float, never wrapped (gymnasium does not wrap it either)
    theta_dot: jax.Array  # [] float, in [-max_speed, max_speed] after any step
    time: jax.Array  # [] int32, steps taken since the last reset


def angle_normalize(x: jax.Array) -> jax.Array:
    """Maps an angle to [-pi, pi) exactly as gymnasium does (floored modulo, like numpy's `%`)."""
    return jnp.remainder(x + jnp.pi, 2 * jnp.pi) - jnp.pi


PARAM_NAMES = kwargs.field_names(PendulumParams)
_DEFAULTS = PendulumParams()
# Every physics constant is a parameter here (gymnasium's twin takes only `g` and the time
# limit: `reference.gym_env` refuses the rest for comparisons).
_RULES = {
    name: kwargs.POSITIVE_INT
    if name == "max_episode_steps"
    else kwargs.POSITIVE
    if name in ("dt", "l", "m")
    else kwargs.NON_NEGATIVE
    if name in ("max_speed", "max_torque", "x_init", "y_init")
    else kwargs.NUMBER
    for name in PARAM_NAMES
}


@dataclasses.dataclass(frozen=True)
class Pendulum(kwargs.FromKwargs, Environment[PendulumState, PendulumParams]):
    """Gymnasium's Pendulum-v1 with its 200-step time limit built in as `truncated`.

    `overrides` holds the constructor's parameters (gymnasium's make kwargs, e.g. `g=9.81`) as
    sorted `(name, value)` pairs, so the environment stays hashable and a valid static argument
    of `jit`; `default_params` and both spaces follow them.
    """

    id: str = "Pendulum-v1"
    overrides: tuple[tuple[str, Any], ...] = ()
    params_cls = PendulumParams
    kwarg_rules = _RULES
    deterministic_step = True  # class attribute, not a field: the dynamics draw nothing

    @property
    def observation_space(self) -> Box:
        high = np.array([1.0, 1.0, self.default_params.max_speed], dtype=np.float32)
        return Box(low=-high, high=high, dtype=np.float32)

    @property
    def action_space(self) -> Box:
        max_torque = self.default_params.max_torque
        return Box(low=np.full((1,), -max_torque), high=np.full((1,), max_torque), dtype=np.float32)

    def reset(self, key: jax.Array, params: PendulumParams) -> tuple[jax.Array, PendulumState]:
        dtype = float_dtype()
        # One draw of two uniforms (one PRNG hash), scaled to gymnasium's symmetric bounds.
        high = jnp.stack([jnp.asarray(params.x_init, dtype), jnp.asarray(params.y_init, dtype)])
        theta, theta_dot = jax.random.uniform(key, (2,), dtype, minval=-high, maxval=high)
        state = PendulumState(theta=theta, theta_dot=theta_dot, time=jnp.zeros((), jnp.int32))
        return self.observe(state, params), state

    def step(
        self,
        key: jax.Array,
        state: PendulumState,
        action: jax.Array,
        params: PendulumParams,
    ) -> tuple[jax.Array, PendulumState, jax.Array, jax.Array, jax.Array, dict]:
        """One step of gymnasium's `PendulumEnv.step` plus the `TimeLimit` wrapper.

        Args:
          key: unused (the dynamics are deterministic); kept for the common interface.
          state: the state before the step.
          action: `[1]` torque (a scalar is accepted too); it keeps its float dtype, like numpy.
          params: physics constants.

        Returns:
          `(obs [3] float32, state, reward [], terminated [] bool, truncated [] bool, {})`.
        """
        del key
        dtype = float_dtype()
        action = jnp.asarray(action)
        u_dtype = action.dtype if jnp.issubdtype(action.dtype, jnp.floating) else jnp.float32
        th = jnp.asarray(state.theta, dtype)
        thdot = jnp.asarray(state.theta_dot, dtype)
        g, m, l, dt = (jnp.asarray(p, dtype) for p in (params.g, params.m, params.l, params.dt))
        max_torque = jnp.asarray(params.max_torque, u_dtype)
        max_speed = jnp.asarray(params.max_speed, dtype)

        u = jnp.clip(jnp.reshape(action.astype(u_dtype), (-1,))[0], -max_torque, max_torque)
        # Python-float constants meet a float32 `u` as weak scalars under numpy 2: the product
        # is rounded to float32 before it joins the float64 sum.
        torque_cost = jnp.asarray(0.001, u_dtype) * (u * u)
        torque_accel = (3.0 / (m * l * l)).astype(u_dtype) * u
        th_norm = angle_normalize(th)
        costs = (
            rounded(th_norm * th_norm) + rounded(0.1 * (thdot * thdot)) + torque_cost.astype(dtype)
        )

        gravity_accel = rounded(3.0 * g / (2.0 * l) * jnp.sin(th))
        accel_dt = rounded((gravity_accel + torque_accel.astype(dtype)) * dt)
        new_thdot = jnp.clip(thdot + accel_dt, -max_speed, max_speed)
        new_th = th + rounded(new_thdot * dt)
        time = state.time + 1

        new_state = PendulumState(theta=new_th, theta_dot=new_thdot, time=time)
        terminated = jnp.zeros((), jnp.bool_)
        truncated = time >= params.max_episode_steps
        return self.observe(new_state, params), new_state, -costs, terminated, truncated, {}

    @property
    def solved_return(self) -> tuple[float, str]:
        # gymnasium's registry gives Pendulum-v1 no reward_threshold; -200 is jaxppo's own line
        # (about where a swing-up policy holds the pendulum up from any start).
        return -200.0, "solved (-200, jaxppo's line: gymnasium sets no threshold)"

    def observe(self, state: PendulumState, params: PendulumParams | None = None) -> jax.Array:
        """`[cos θ, sin θ, θ̇]`, computed in the state's precision, returned as float32."""
        obs = jnp.stack([jnp.cos(state.theta), jnp.sin(state.theta), state.theta_dot])
        return obs.astype(jnp.float32)
