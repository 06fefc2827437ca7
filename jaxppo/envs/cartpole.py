"""CartPole-v1 as pure JAX functions, matching `gymnasium/envs/classic_control/cartpole.py`.

The arithmetic follows gymnasium's `CartPoleEnv.step` operation by operation (its default
`"euler"` integrator): gymnasium's state is a float64 array, so every intermediate is a float64
scalar met by Python-float constants. Each product is `rounded` (XLA would otherwise fuse
it into an FMA with the next addition, or reassociate a chain of products with constants),
and each division stays a true division (`_true_divisor`: XLA turns a division by a constant
or a broadcast scalar into a multiply by its reciprocal). `np.sin`/`np.cos` of a float64
scalar and XLA's `sin`/`cos` agree bit for bit on this platform, and `np.square` is a
correctly rounded multiply, so under `JAX_ENABLE_X64=1` the next state, observation, reward
and `terminated` are gymnasium's bit for bit, the termination thresholds included to the
last float, whether the params are traced, closed over or vmapped.

`terminated` is gymnasium's strict test `x < -x_threshold or x > x_threshold or
theta < -theta_threshold_radians or theta > theta_threshold_radians` (a state exactly on a
threshold is still alive). In float32 the thresholds themselves round (float32(2.4) is
2.4000000954), so a float32 state within one float32 ulp of a threshold may terminate one
step apart from gymnasium's float64 run: that is float32 rounding, not a different rule.

The reward is gymnasium's on every step up to and including the termination step: 1.0 (or,
with `sutton_barto_reward`, 0.0 alive and -1.0 on termination). jaxppo never steps past a
termination (the auto-reset does not), so gymnasium's `steps_beyond_terminated` bookkeeping
(0.0 rewards, a warning, for steps taken after it) has no counterpart here.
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


@struct.dataclass
class CartPoleParams:
    """Physics constants, thresholds and reset bounds (gymnasium's defaults). A pytree.

    `total_mass` and `polemass_length` are derived, as gymnasium's `__init__` derives them
    (`masspole + masscart`, `masspole * length`); in float64 the step's own sum and product
    are exactly the Python floats gymnasium computes.
    """

    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 0.5  # half the pole's length, as gymnasium's name says nothing of
    force_mag: float = 10.0
    tau: float = 0.02  # seconds between state updates
    theta_threshold_radians: float = 12 * 2 * math.pi / 360  # gymnasium's expression, 12°
    x_threshold: float = 2.4
    # gymnasium's `sutton_barto_reward`: 0 per step alive, -1 on the termination step.
    # A bool leaf, so it is traced (and vmappable) like every other parameter.
    sutton_barto_reward: bool = False
    max_episode_steps: int = 500
    # gymnasium's `reset(options={"low": ..., "high": ...})`: every field ~ U(low, high).
    reset_low: float = -0.05
    reset_high: float = 0.05


@struct.dataclass
class CartPoleState:
    """The full simulator state, in the order of gymnasium's `env.unwrapped.state`."""

    x: jax.Array  # [] float, cart position
    x_dot: jax.Array  # [] float, cart velocity
    theta: jax.Array  # [] float, pole angle (never wrapped; episodes end at ±12°)
    theta_dot: jax.Array  # [] float, pole angular velocity
    time: jax.Array  # [] int32, steps taken since the last reset


PARAM_NAMES = kwargs.field_names(CartPoleParams)
_DEFAULTS = CartPoleParams()
# The make kwargs are gymnasium's constructor parameters (less `render_mode`) plus the time
# limit; the physics constants are params only (`CartPoleParams(gravity=...)`), as gymnasium
# keeps them as plain attributes its constructor does not take.
_RULES = {"sutton_barto_reward": kwargs.BOOL, "max_episode_steps": kwargs.POSITIVE_INT}


def _product(*factors: jax.Array) -> jax.Array:
    """`factors[0] * factors[1] * ...` multiplied left to right and rounded at each step, as
    numpy does: XLA would otherwise reassociate a chain whose factors include constants or
    broadcasts (e.g. `(c * a) * broadcast(b)` into `a * broadcast(c * b)`), and fuse the last
    product into a following addition."""
    out = factors[0]
    for factor in factors[1:]:
        out = rounded(out * factor)
    return out


def _true_divisor(divisor: jax.Array, batched: jax.Array) -> jax.Array:
    """`divisor`, unchanged, in a form XLA's simplifier cannot turn `a / divisor` into
    `a * (1 / divisor)` with (a second rounding, one ulp off numpy's quotient in ~30% of cases).

    XLA rewrites a division by a constant (params closed over by `jit`) and, with its default
    fast-math simplifier options, a division by a broadcast scalar (unbatched params under
    `vmap`). The optimization barrier stops constant folding; selecting between `divisor` and
    its `rounded` twin (the same bits) on a predicate that is batched wherever the numerator is
    makes it a true vector, not a broadcast. `batched` xors state and action comparisons, so a
    constant operand (an unbatched action) only negates it and it never folds to a constant.
    A no-op unless float64, like `rounded`; the x64 tests (params closed over, vmapped, scanned,
    an unbatched action) fail if a future XLA sees through it.
    """
    if divisor.dtype != jnp.float64:
        return divisor
    divisor = jax.lax.optimization_barrier(divisor)
    return jnp.where(batched, divisor, rounded(divisor))


@dataclasses.dataclass(frozen=True)
class CartPole(kwargs.FromKwargs, Environment[CartPoleState, CartPoleParams]):
    """Gymnasium's CartPole-v1 with its 500-step time limit built in as `truncated`.

    `overrides` holds the make kwargs (`sutton_barto_reward`, `max_episode_steps`) as sorted
    `(name, value)` pairs, so the environment stays hashable and a valid static argument of
    `jit`; `default_params` follows them.
    """

    id: str = "CartPole-v1"
    overrides: tuple[tuple[str, Any], ...] = ()
    params_cls = CartPoleParams
    kwarg_rules = _RULES
    reward_threshold = 475.0  # gymnasium's registry value for CartPole-v1
    deterministic_step = True  # class attribute, not a field: the dynamics draw nothing

    @property
    def observation_space(self) -> Box:
        # As gymnasium: twice the thresholds (Python floats), so a failing state is in bounds.
        p = self.default_params
        high = np.array(
            [p.x_threshold * 2, np.inf, p.theta_threshold_radians * 2, np.inf], dtype=np.float32
        )
        return Box(low=-high, high=high, dtype=np.float32)

    @property
    def action_space(self) -> Discrete:
        return Discrete(2)  # 0 pushes the cart left, 1 right

    def reset(self, key: jax.Array, params: CartPoleParams) -> tuple[jax.Array, CartPoleState]:
        dtype = float_dtype()
        # One draw of four uniforms, as gymnasium's `np_random.uniform(low, high, size=(4,))`.
        low = jnp.asarray(params.reset_low, dtype)
        high = jnp.asarray(params.reset_high, dtype)
        x, x_dot, theta, theta_dot = jax.random.uniform(key, (4,), dtype, minval=low, maxval=high)
        state = CartPoleState(
            x=x, x_dot=x_dot, theta=theta, theta_dot=theta_dot, time=jnp.zeros((), jnp.int32)
        )
        return self.observe(state, params), state

    def step(
        self,
        key: jax.Array,
        state: CartPoleState,
        action: jax.Array,
        params: CartPoleParams,
    ) -> tuple[jax.Array, CartPoleState, jax.Array, jax.Array, jax.Array, dict]:
        """One step of gymnasium's `CartPoleEnv.step` (Euler) plus the `TimeLimit` wrapper.

        One function, as long as gymnasium's: its lines in the same order, so that the two
        read side by side and round alike (bit for bit under x64).

        Args:
          key: unused (the dynamics are deterministic); kept for the common interface.
          state: the state before the step.
          action: `[]` integer (int32 or int64): 1 pushes right, anything else left, as
            gymnasium's `force_mag if action == 1 else -force_mag`.
          params: physics constants.

        Returns:
          `(obs [4] float32, state, reward [], terminated [] bool, truncated [] bool, {})`.
        """
        del key
        dtype = float_dtype()
        f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
        x, x_dot, theta, theta_dot = (
            f(v) for v in (state.x, state.x_dot, state.theta, state.theta_dot)
        )
        gravity, masscart, masspole, length = (
            f(v) for v in (params.gravity, params.masscart, params.masspole, params.length)
        )
        force_mag, tau = f(params.force_mag), f(params.tau)
        # Derived as gymnasium's __init__ derives them (the same IEEE sum and product).
        polemass_length = masspole * length
        push_right = jnp.reshape(jnp.asarray(action), ()) == 1
        # Every division must stay a division (see `_true_divisor`); `batched` is batched
        # wherever the state or the action is.
        batched = (theta > 0) ^ (theta_dot > 0) ^ push_right
        total_mass = _true_divisor(masspole + masscart, batched)

        force = jnp.where(push_right, force_mag, -force_mag)
        costheta = jnp.cos(theta)
        sintheta = jnp.sin(theta)

        # gymnasium's expressions, left to right: `a * b * c` is `_product(a, b, c)`.
        temp = (force + _product(polemass_length, _product(theta_dot, theta_dot), sintheta)) / (
            total_mass
        )
        # The denominator depends on θ alone: a broadcast when only the action is batched.
        thetaacc_den = length * (
            4.0 / 3.0 - _product(masspole, _product(costheta, costheta)) / total_mass
        )
        thetaacc = (rounded(gravity * sintheta) - rounded(costheta * temp)) / _true_divisor(
            thetaacc_den, batched
        )
        xacc = temp - _product(polemass_length, thetaacc, costheta) / total_mass

        # Euler: every update uses the old velocities.
        new_x = x + rounded(tau * x_dot)
        new_x_dot = x_dot + rounded(tau * xacc)
        new_theta = theta + rounded(tau * theta_dot)
        new_theta_dot = theta_dot + rounded(tau * thetaacc)

        x_threshold = f(params.x_threshold)
        theta_threshold = f(params.theta_threshold_radians)
        terminated = (
            (new_x < -x_threshold)
            | (new_x > x_threshold)
            | (new_theta < -theta_threshold)
            | (new_theta > theta_threshold)
        )
        sutton_barto = jnp.asarray(params.sutton_barto_reward, jnp.bool_)
        reward = jnp.where(
            sutton_barto,
            jnp.where(terminated, f(-1.0), f(0.0)),
            f(1.0),
        )

        time = state.time + 1
        new_state = CartPoleState(
            x=new_x, x_dot=new_x_dot, theta=new_theta, theta_dot=new_theta_dot, time=time
        )
        truncated = time >= params.max_episode_steps
        return self.observe(new_state, params), new_state, reward, terminated, truncated, {}

    def observe(self, state: CartPoleState, params: CartPoleParams | None = None) -> jax.Array:
        """`[x, ẋ, θ, θ̇]` as float32, as gymnasium's `np.array(self.state, dtype=np.float32)`."""
        obs = jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot])
        return obs.astype(jnp.float32)
