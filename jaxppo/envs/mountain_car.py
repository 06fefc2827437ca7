"""MountainCar-v0 and MountainCarContinuous-v0 as pure JAX functions, matching gymnasium's
`classic_control/mountain_car.py` and `classic_control/continuous_mountain_car.py`.

Both cars share the state `(position, velocity)`, the parameters' handling, the reset
(position ~ U(-0.6, -0.4), velocity 0) and the observation; their steps differ in gymnasium's
arithmetic (the continuous car's wall and goal tests compare in numpy's mixed dtypes), so each
has its own.

MountainCar-v0 computes in float64 (numpy scalars met by Python floats) and jaxppo follows it
operation by operation: under `JAX_ENABLE_X64=1` the next state, observation, reward and
`terminated` are bit-identical (XLA's float64 `cos` agrees with libm's on this platform).

MountainCarContinuous-v0 mixes dtypes, and jaxppo mirrors each of numpy 2's choices:

- gymnasium stores its state as a *float32* array after every step, but its reset leaves a
  float64 one, and numpy computes the next step in the state's dtype. So under x64 the step
  from a state with `time == 0` (a reset, or an injected state) runs in float64, every later
  step in float32 (Python-float constants are weak scalars: each is rounded to float32 before
  it meets a float32 value, comparisons included: `np.float32(0.45) >= 0.45` is True);
- `force = min(max(action[0], -1.0), 1.0)` is the float32 action itself when inside the
  bounds, but the Python float bound when clipped: `force * power` is then a float32 product
  or a float64 one, and so is the velocity increment;
- a clipped velocity or position becomes a Python float (`velocity = self.max_speed`), so the
  goal test compares it in float64;
- the reward's penalty uses the *unclipped* action: `math.pow(action[0], 2) * 0.1` in
  float64 (the square of a float32 is exact in float64; for a float64 action, which is not
  gymnasium's dtype, libm's `pow(x, 2)` is not correctly rounded for ~0.1% of x, so the reward
  may then differ by one float64 ulp of a²).

Under x64 this reproduces gymnasium's next state, observation, reward and `terminated` bit
for bit, for both kinds of state. In float32 mode every step computes in float32 (the first
step after a reset too), within float32 rounding of gymnasium's.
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
from jaxppo.envs.spaces import Box, Discrete, float_dtype


@struct.dataclass
class MountainCarParams:
    """MountainCar-v0's constants and reset bounds (gymnasium's defaults). A pytree."""

    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.5
    goal_velocity: float = 0.0  # gymnasium's make kwarg
    force: float = 0.001
    gravity: float = 0.0025
    max_episode_steps: int = 200
    # gymnasium's `reset(options={"low": ..., "high": ...})`: position ~ U(low, high).
    reset_low: float = -0.6
    reset_high: float = -0.4


@struct.dataclass
class MountainCarContinuousParams:
    """MountainCarContinuous-v0's constants and reset bounds (gymnasium's defaults)."""

    min_action: float = -1.0
    max_action: float = 1.0
    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.45
    goal_velocity: float = 0.0  # gymnasium's make kwarg
    power: float = 0.0015
    gravity: float = 0.0025  # a literal in gymnasium's step
    max_episode_steps: int = 999
    reset_low: float = -0.6
    reset_high: float = -0.4


@struct.dataclass
class MountainCarState:
    """The full simulator state of either car; inject any with `state.replace(...)`."""

    position: jax.Array  # [] float, in [min_position, max_position] after any step
    velocity: jax.Array  # [] float, in [-max_speed, max_speed] after any step
    time: jax.Array  # [] int32, steps taken since the last reset


# gymnasium's constructors take `goal_velocity` (and `render_mode`, which has no meaning here);
# `gymnasium.make` adds `max_episode_steps`. The other constants are params, not kwargs.
_RULES = {"goal_velocity": kwargs.NUMBER, "max_episode_steps": kwargs.POSITIVE_INT}


def _as(value: Any, dtype: Any) -> jax.Array:
    """A Python-float constant (held in the float dtype) as numpy casts it to `dtype`."""
    return jnp.asarray(value, float_dtype()).astype(dtype)


def _unfused(x: jax.Array) -> jax.Array:
    """`rounded` for a product of any float dtype, under x64 only.

    Under x64 the continuous car's float32 product `action * power` must be rounded to
    float32 before it meets the subtraction, as numpy does; `numerics.rounded` only guards
    float64. XLA does contract a bare float32 `a * b - c` into an FMA (24% of 100,000 random
    products differed from numpy's); inside this step it happens not to, and this keeps it so.
    In float32 mode the fused form is kept, as everywhere.
    """
    if float_dtype() == jnp.float64:
        return jnp.copysign(jnp.abs(x), x)
    return x


def at_left_wall(position: jax.Array, velocity: jax.Array, min_position: jax.Array) -> jax.Array:
    """Where gymnasium's inelastic left wall stops the car (its velocity becomes 0)."""
    return (position == min_position) & (velocity < 0)


@dataclasses.dataclass(frozen=True)
class _MountainCarBase(kwargs.FromKwargs, Environment[MountainCarState, Any]):
    """What both cars share: parameters, the reset, the observation space, `observe`."""

    id: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()
    deterministic_step = True  # class attribute, not a field: the dynamics draw nothing
    kwarg_rules = _RULES

    @property
    def observation_space(self) -> Box:
        p = self.default_params
        low = np.array([p.min_position, -p.max_speed], dtype=np.float32)
        high = np.array([p.max_position, p.max_speed], dtype=np.float32)
        return Box(low=low, high=high, dtype=np.float32)

    def reset(self, key: jax.Array, params) -> tuple[jax.Array, MountainCarState]:
        """gymnasium's reset: position ~ U(reset_low, reset_high), velocity 0 (one draw)."""
        dtype = float_dtype()
        low, high = jnp.asarray(params.reset_low, dtype), jnp.asarray(params.reset_high, dtype)
        position = jax.random.uniform(key, (), dtype, minval=low, maxval=high)
        state = MountainCarState(
            position=position, velocity=jnp.zeros((), dtype), time=jnp.zeros((), jnp.int32)
        )
        return self.observe(state, params), state

    def observe(self, state: MountainCarState, params=None) -> jax.Array:
        """`[position, velocity]` as float32 (gymnasium's `np.array(state, np.float32)`)."""
        return jnp.stack([state.position, state.velocity]).astype(jnp.float32)


@dataclasses.dataclass(frozen=True)
class MountainCar(_MountainCarBase):
    """gymnasium's MountainCar-v0 (three actions: push left, none, right), its 200-step time
    limit built in as `truncated`. `overrides` holds the make kwargs as sorted pairs."""

    id: str = "MountainCar-v0"
    overrides: tuple[tuple[str, Any], ...] = ()
    reward_threshold = -110.0
    params_cls = MountainCarParams

    @property
    def action_space(self) -> Discrete:
        return Discrete(3)

    def step(
        self, key: jax.Array, state: MountainCarState, action: jax.Array, params: MountainCarParams
    ) -> tuple[jax.Array, MountainCarState, jax.Array, jax.Array, jax.Array, dict]:
        """One step of gymnasium's `MountainCarEnv.step` plus the `TimeLimit` wrapper.

        Args:
          key: unused (the dynamics are deterministic).
          state: the state before the step.
          action: `[]` integer in {0, 1, 2} (gymnasium refuses others; here they push
            `(action - 1)` times as hard).
          params: physics constants.

        Returns:
          `(obs [2] float32, state, reward [], terminated [] bool, truncated [] bool, {})`.
        """
        del key
        dtype = float_dtype()
        p = params
        position = jnp.asarray(state.position, dtype)
        velocity = jnp.asarray(state.velocity, dtype)
        force, gravity, max_speed = (
            jnp.asarray(x, dtype) for x in (p.force, p.gravity, p.max_speed)
        )
        min_position, max_position = (
            jnp.asarray(p.min_position, dtype),
            jnp.asarray(p.max_position, dtype),
        )

        # velocity += (action - 1) * force + cos(3 * position) * (-gravity), the sum first.
        push = rounded((jnp.asarray(action) - 1).astype(dtype) * force)
        slope = rounded(jnp.cos(3.0 * position) * -gravity)
        velocity = jnp.clip(velocity + (push + slope), -max_speed, max_speed)
        position = jnp.clip(position + velocity, min_position, max_position)
        velocity = jnp.where(at_left_wall(position, velocity, min_position), 0.0, velocity)

        terminated = (position >= jnp.asarray(p.goal_position, dtype)) & (
            velocity >= jnp.asarray(p.goal_velocity, dtype)
        )
        time = state.time + 1
        new_state = MountainCarState(position=position, velocity=velocity, time=time)
        reward = jnp.asarray(-1.0, dtype)
        truncated = time >= p.max_episode_steps
        return self.observe(new_state), new_state, reward, terminated, truncated, {}


class _Outcome(struct.PyTreeNode):
    """The end of one branch of the continuous car's step: what gymnasium stores (float32
    values, held in the float dtype) and its goal test."""

    position: jax.Array
    velocity: jax.Array
    terminated: jax.Array


def _select(cond: jax.Array, a: _Outcome, b: _Outcome) -> _Outcome:
    return jax.tree_util.tree_map(lambda x, y: jnp.where(cond, x, y), a, b)


def _after_position(
    position: jax.Array, velocity: jax.Array, velocity_is_python: bool, p
) -> _Outcome:
    """gymnasium's step from `position += velocity` on: the position clip, the wall, the goal.

    `position` and `velocity` carry numpy's dtypes (float32 or float64); `velocity_is_python`
    says the velocity was clipped to a Python float (held in the float dtype, float64 under
    x64), so it compares in float64. A clipped position becomes a Python float too.
    """
    dtype = float_dtype()
    pd = position.dtype
    vd = dtype if velocity_is_python else velocity.dtype
    min_position, max_position = (
        jnp.asarray(p.min_position, dtype),
        jnp.asarray(p.max_position, dtype),
    )
    goal_position, goal_velocity = (
        jnp.asarray(p.goal_position, dtype),
        jnp.asarray(p.goal_velocity, dtype),
    )
    above, below = position > _as(max_position, pd), position < _as(min_position, pd)
    clipped = above | below
    python_position = jnp.where(above, max_position, min_position)  # a Python float
    wall = jnp.where(
        clipped, python_position == min_position, position == _as(min_position, pd)
    ) & (velocity < 0)
    position_reached = jnp.where(
        clipped, python_position >= goal_position, position >= _as(goal_position, pd)
    )
    # The wall sets the velocity to the Python int 0: a float64 comparison.
    velocity_reached = jnp.where(
        wall, jnp.zeros((), dtype) >= goal_velocity, velocity >= _as(goal_velocity, vd)
    )
    stored_position = jnp.where(clipped, python_position, position.astype(dtype))
    stored_velocity = jnp.where(wall, jnp.zeros((), dtype), velocity.astype(dtype))
    # gymnasium's `self.state = np.array([position, velocity], dtype=np.float32)`.
    return _Outcome(
        position=stored_position.astype(jnp.float32).astype(dtype),
        velocity=stored_velocity.astype(jnp.float32).astype(dtype),
        terminated=position_reached & velocity_reached,
    )


def _after_velocity(position: jax.Array, velocity: jax.Array, p) -> _Outcome:
    """gymnasium's step from the velocity clip on (`velocity` in numpy's dtype)."""
    dtype = float_dtype()
    vd = velocity.dtype
    max_speed = jnp.asarray(p.max_speed, dtype)
    fast = velocity > _as(max_speed, vd)
    slow = ~fast & (velocity < _as(-max_speed, vd))
    # Not clipped: the numpy velocity meets the numpy position (numpy's promotion).
    pd = jnp.result_type(position.dtype, vd)
    kept = _after_position(position.astype(pd) + velocity.astype(pd), velocity, False, p)
    # Clipped: `velocity = ±self.max_speed`, a Python float, weak against the position.
    python_velocity = jnp.where(fast, max_speed, -max_speed)
    moved = _after_position(
        position + _as(python_velocity, position.dtype), python_velocity, True, p
    )
    return _select(fast | slow, moved, kept)


def _continuous_step(position: jax.Array, velocity: jax.Array, action: jax.Array, p) -> _Outcome:
    """gymnasium's `Continuous_MountainCarEnv.step` from a state of numpy dtype
    `position.dtype` (float64 after a reset, float32 after a step) and a float `action[0]`."""
    dtype = float_dtype()
    sd, ad = position.dtype, action.dtype
    min_action, max_action = jnp.asarray(p.min_action, dtype), jnp.asarray(p.max_action, dtype)
    power, gravity = jnp.asarray(p.power, dtype), jnp.asarray(p.gravity, dtype)

    # `0.0025 * math.cos(3 * position)`: the product in the state's dtype, cos and the rest
    # in float64 (math works on Python floats).
    three_position = (jnp.asarray(3, sd) * position).astype(dtype)
    slope = rounded(gravity * jnp.cos(three_position))

    # Inside the bounds `force` is the action itself (its dtype): `force * power - slope` is
    # computed in the action's dtype, then meets the state's velocity by promotion.
    increment = _unfused(action * _as(power, ad)) - _as(slope, ad)
    vd = jnp.result_type(sd, ad)
    inside = _after_velocity(position, velocity.astype(vd) + increment.astype(vd), p)

    # Clipped, `force` is the Python float bound: the increment is a Python float (weak).
    low = action < _as(min_action, ad)
    bound = jnp.where(low, min_action, max_action)
    python_increment = rounded(bound * power) - slope
    clipped = _after_velocity(position, velocity + _as(python_increment, sd), p)

    return _select(low | (action > _as(max_action, ad)), clipped, inside)


@dataclasses.dataclass(frozen=True)
class MountainCarContinuous(_MountainCarBase):
    """gymnasium's MountainCarContinuous-v0 (a force in [-1, 1]), its 999-step time limit
    built in as `truncated`. `overrides` holds the make kwargs as sorted pairs."""

    id: str = "MountainCarContinuous-v0"
    overrides: tuple[tuple[str, Any], ...] = ()
    reward_threshold = 90.0
    params_cls = MountainCarContinuousParams

    @property
    def action_space(self) -> Box:
        p = self.default_params
        return Box(
            low=np.full((1,), p.min_action), high=np.full((1,), p.max_action), dtype=np.float32
        )

    def step(
        self,
        key: jax.Array,
        state: MountainCarState,
        action: jax.Array,
        params: MountainCarContinuousParams,
    ) -> tuple[jax.Array, MountainCarState, jax.Array, jax.Array, jax.Array, dict]:
        """One step of gymnasium's `Continuous_MountainCarEnv.step` plus the `TimeLimit`.

        Args:
          key: unused (the dynamics are deterministic).
          state: the state before the step. Under x64, `time == 0` means gymnasium's float64
            state (a reset's or an injected one); later states are float32, as gymnasium's.
          action: `[1]` force (a scalar is accepted too); it keeps its float dtype, like
            numpy, and is clipped for the dynamics but not for the penalty.
          params: physics constants.

        Returns:
          `(obs [2] float32, state, reward [], terminated [] bool, truncated [] bool, {})`.
        """
        del key
        dtype = float_dtype()
        action = jnp.asarray(action)
        ad = action.dtype if jnp.issubdtype(action.dtype, jnp.floating) else jnp.float32
        a = jnp.reshape(action.astype(ad), (-1,))[0]
        position = jnp.asarray(state.position, dtype)
        velocity = jnp.asarray(state.velocity, dtype)

        from_float32 = _continuous_step(
            position.astype(jnp.float32), velocity.astype(jnp.float32), a, params
        )
        if dtype == jnp.float64:
            from_float64 = _continuous_step(position, velocity, a, params)
            outcome = _select(state.time == 0, from_float64, from_float32)
        else:
            outcome = from_float32  # float32 mode: every state is float32

        # reward = (100.0 if terminated else 0) - math.pow(action[0], 2) * 0.1, the action
        # unclipped; the float32 square is exact in float64.
        a64 = a.astype(dtype)
        penalty = rounded(rounded(a64 * a64) * jnp.asarray(0.1, dtype))
        reward = jnp.where(outcome.terminated, jnp.asarray(100.0, dtype), 0.0) - penalty

        time = state.time + 1
        new_state = MountainCarState(
            position=outcome.position, velocity=outcome.velocity, time=time
        )
        truncated = time >= params.max_episode_steps
        return self.observe(new_state), new_state, reward, outcome.terminated, truncated, {}
