"""Side-by-side runs of jaxppo's Pendulum and gymnasium's, for parity tests and `jaxppo check`.

gymnasium is the reference: states are injected into `env.unwrapped.state` before each step,
as gymnax's parity tests do, so that every comparison starts from the same state.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.envs.pendulum import Pendulum, PendulumParams, PendulumState
from jaxppo.envs.spaces import float_dtype


class InjectedCases(NamedTuple):
    """Start states and float32 actions, `[N]`, `[N]`, `[N, 1]`."""

    theta: np.ndarray
    theta_dot: np.ndarray
    action: np.ndarray


class StepOutputs(NamedTuple):
    """One step from each case: next state `[N]`, reward `[N]`, float32 observation `[N, 3]`."""

    theta: np.ndarray
    theta_dot: np.ndarray
    reward: np.ndarray
    obs: np.ndarray


class ParityErrors(NamedTuple):
    """Largest absolute differences between jaxppo and gymnasium over the compared steps."""

    steps: int
    state: float
    reward: float
    obs: float
    obs_mismatches: int  # observations not bit-identical


def make_reference(params: PendulumParams | None = None) -> gymnasium.Env:
    """`gymnasium.make("Pendulum-v1")` with the physics constants of `params`."""
    params = params or PendulumParams()
    env = gymnasium.make(
        "Pendulum-v1", g=float(params.g), max_episode_steps=int(params.max_episode_steps)
    )
    base = env.unwrapped
    base.max_speed = float(params.max_speed)
    base.max_torque = float(params.max_torque)
    base.dt = float(params.dt)
    base.m = float(params.m)
    base.l = float(params.l)
    return env


def injected_cases(num_random: int, seed: int = 0) -> InjectedCases:
    """Random (state, action) pairs plus the hard cases of the dynamics.

    Hard cases: actions outside ±2 (clipped), |θ̇| at and just below 8 (the speed clip), θ at
    multiples of π (where `angle_normalize` wraps), |θ| ≫ 2π (θ is never wrapped).
    """
    rng = np.random.default_rng(seed)
    theta = [rng.uniform(-2 * np.pi, 2 * np.pi, num_random)]
    theta_dot = [rng.uniform(-8.0, 8.0, num_random)]
    action = [rng.uniform(-2.5, 2.5, num_random)]

    below_8 = np.nextafter(8.0, 0.0)
    speeds = np.array([8.0, -8.0, below_8, -below_8, 7.999, -7.999, 0.0])
    angles = np.concatenate([np.arange(-6, 7) * np.pi, [1e3, -1e3, 12345.678, -98765.4321]])
    actions = np.array([-10.0, -2.5, -2.0, -1.0, 0.0, 1.0, 2.0, 2.5, 10.0])
    grid = np.stack(np.meshgrid(angles, speeds, actions, indexing="ij")).reshape(3, -1)
    theta.append(grid[0])
    theta_dot.append(grid[1])
    action.append(grid[2])
    return InjectedCases(
        theta=np.concatenate(theta),
        theta_dot=np.concatenate(theta_dot),
        action=np.concatenate(action).astype(np.float32)[:, None],
    )


def gymnasium_steps(
    cases: InjectedCases, params: PendulumParams | None = None, env: gymnasium.Env | None = None
) -> StepOutputs:
    """One gymnasium step from each injected case, in `env` (default `make_reference(params)`)."""
    env = env if env is not None else make_reference(params)
    env.reset(seed=0)
    base = env.unwrapped
    n = len(cases.theta)
    out = StepOutputs(np.empty(n), np.empty(n), np.empty(n), np.empty((n, 3), np.float32))
    for i, (th, thdot, u) in enumerate(
        zip(cases.theta, cases.theta_dot, cases.action, strict=True)
    ):
        base.state = np.array([th, thdot])
        obs, reward, *_ = base.step(u)
        out.theta[i], out.theta_dot[i] = base.state
        out.reward[i] = reward
        out.obs[i] = obs
    return out


def jaxppo_steps(
    cases: InjectedCases, params: PendulumParams | None = None, env: Pendulum | None = None
) -> StepOutputs:
    """One jaxppo step from each injected case, vmapped and jitted."""
    env = env or Pendulum()
    params = params or env.default_params
    dtype = float_dtype()
    state = PendulumState(
        theta=jnp.asarray(cases.theta, dtype),
        theta_dot=jnp.asarray(cases.theta_dot, dtype),
        time=jnp.zeros(len(cases.theta), jnp.int32),
    )
    step = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))
    obs, nxt, reward, *_ = step(jax.random.key(0), state, jnp.asarray(cases.action), params)
    return StepOutputs(
        theta=np.asarray(nxt.theta, np.float64),
        theta_dot=np.asarray(nxt.theta_dot, np.float64),
        reward=np.asarray(reward, np.float64),
        obs=np.asarray(obs),
    )


def reward_tolerance(action: np.ndarray, max_torque: float = 2.0) -> np.ndarray:
    """Per-step bound on |reward - gymnasium's reward| under x64, `[N]` for actions `[N, 1]`.

    gymnasium computes `0.001 * u**2` in float32 with numpy's scalar `**` (libm `powf`), which
    is one float32 ulp off `u²` in rare near-ties; jaxppo's square is correctly rounded. After
    the float32 product with 0.001 the two can differ by up to two float32 ulps of `0.001·u²`
    (≤ 9.3e-10 at |u| = 2; 1.5e-11 at |u| = 0.29), plus the float64 `pow` of the other two
    squares (≲ 1e-14).
    """
    u = np.clip(np.asarray(action, np.float32)[..., 0], -max_torque, max_torque)
    torque_cost = np.float32(0.001) * (u * u)
    return 2.0 * np.spacing(torque_cost).astype(np.float64) + 1e-13


def compare(ours: StepOutputs, ref: StepOutputs) -> ParityErrors:
    """Max absolute errors of `ours` against the reference `ref`."""
    state_err = max(
        np.max(np.abs(ours.theta - ref.theta)), np.max(np.abs(ours.theta_dot - ref.theta_dot))
    )
    return ParityErrors(
        steps=int(ref.reward.size),
        state=float(state_err),
        reward=float(np.max(np.abs(ours.reward - ref.reward))),
        obs=float(np.max(np.abs(ours.obs.astype(np.float64) - ref.obs))),
        obs_mismatches=int(np.sum(np.any(ours.obs != ref.obs, axis=-1))),
    )


class EpisodeTrace(NamedTuple):
    """A whole open-loop episode: per-step state, reward, obs and flags, `[T, ...]`."""

    theta: np.ndarray
    theta_dot: np.ndarray
    reward: np.ndarray
    obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


def gymnasium_episode(
    theta0: float,
    theta_dot0: float,
    actions: np.ndarray,
    params: PendulumParams | None = None,
    env: gymnasium.Env | None = None,
) -> EpisodeTrace:
    """Runs `actions` ([T, 1] float32) through gymnasium from an injected start state,
    with the `TimeLimit` wrapper in place (so `truncated` is gymnasium's own).

    `env` is a `gymnasium.make` env to use (and reuse: it is reset first); by default
    `make_reference(params)`."""
    env = env if env is not None else make_reference(params)
    env.reset(seed=0)
    env.unwrapped.state = np.array([theta0, theta_dot0])
    rows = []
    for u in actions:
        obs, reward, terminated, truncated, _ = env.step(u)
        rows.append((*env.unwrapped.state, reward, obs, terminated, truncated))
        if terminated or truncated:
            break
    cols = list(zip(*rows, strict=True))
    return EpisodeTrace(*(np.asarray(c) for c in cols))


def jaxppo_episode(
    theta0: float, theta_dot0: float, actions: np.ndarray, params: PendulumParams | None = None
) -> EpisodeTrace:
    """The same open-loop episode with jaxppo's env, as one `lax.scan`."""
    env = Pendulum()
    params = params or env.default_params
    dtype = float_dtype()
    start = PendulumState(
        theta=jnp.asarray(theta0, dtype),
        theta_dot=jnp.asarray(theta_dot0, dtype),
        time=jnp.zeros((), jnp.int32),
    )

    def body(state, action):
        obs, state, reward, terminated, truncated, _ = env.step(None, state, action, params)
        return state, (state.theta, state.theta_dot, reward, obs, terminated, truncated)

    _, trace = jax.jit(lambda s, a: jax.lax.scan(body, s, a))(start, jnp.asarray(actions))
    trace = EpisodeTrace(*(np.asarray(x) for x in trace))
    # Cut where gymnasium would stop: at the first terminated or truncated step.
    ends = np.flatnonzero(trace.terminated | trace.truncated)
    length = int(ends[0]) + 1 if ends.size else len(actions)
    return EpisodeTrace(*(x[:length] for x in trace))


def episode_errors(ours: EpisodeTrace, ref: EpisodeTrace) -> ParityErrors:
    """Max absolute errors over a whole episode (lengths must agree)."""
    if len(ours.reward) != len(ref.reward):
        return ParityErrors(len(ref.reward), math.inf, math.inf, math.inf, len(ref.reward))
    return compare(
        StepOutputs(
            ours.theta.astype(np.float64),
            ours.theta_dot.astype(np.float64),
            ours.reward.astype(np.float64),
            ours.obs,
        ),
        StepOutputs(ref.theta, ref.theta_dot, ref.reward, ref.obs),
    )
