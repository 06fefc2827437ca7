"""CartPole-v1: spaces, params, kwargs, reset, jit/vmap, and parity with gymnasium's CartPoleEnv.

gymnasium is the reference. Injected single steps put a state into `gymnasium.make(...).unwrapped`
(through the twin, which also resets `steps_beyond_terminated`) and step it; whole episodes
start from gymnasium's own reset states and replay gymnasium's actions open loop in jaxppo.
Under JAX_ENABLE_X64=1 (`-m x64`) everything is asserted bit-identical.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxppo.envs.cartpole import CartPole, CartPoleParams, CartPoleState
from jaxppo.envs.spaces import float_dtype
from jaxppo.reference import bridge
from jaxppo.reference.twins.base import Cases, concat_cases
from jaxppo.reference.twins.cartpole import CartPoleTwin
from tests.helpers import Steps, as_steps, batched_reset, state_batch, stored_cases

TWIN = CartPoleTwin()
FIELDS = TWIN.fields
# Random cases stepped through gymnasium in Python: 12,000 in the x64 tier, where every
# bit is compared; the float32 default suite checks its tolerances on 3,000 of them (and on
# every hard case).
NUM_RANDOM = 12_000 if bool(jax.config.jax_enable_x64) else 3_000
X64 = bool(jax.config.jax_enable_x64)


@pytest.fixture(scope="module")
def env():
    return CartPole()


# --- the side-by-side helpers -----------------------------------------------------------------


def _gym(params: CartPoleParams) -> gymnasium.Env:
    return gymnasium.make(
        "CartPole-v1",
        sutton_barto_reward=bool(params.sutton_barto_reward),
        max_episode_steps=int(params.max_episode_steps),
    )


_stored = stored_cases


def _state_batch(states: dict[str, np.ndarray], time=None) -> CartPoleState:
    return state_batch(CartPoleState, FIELDS, states, time)


def gymnasium_steps(cases: Cases, params: CartPoleParams | None = None) -> Steps:
    out = bridge.gymnasium_steps(TWIN, cases, _gym(params or CartPoleParams()))
    return as_steps(out, FIELDS)


def jaxppo_steps(cases: Cases, params: CartPoleParams | None = None) -> Steps:
    out = bridge.jaxppo_steps(CartPole(), params or CartPoleParams(), cases, FIELDS)
    return as_steps(out, FIELDS)


class Episodes(NamedTuple):
    """`E` episodes, padded to `T` steps: start `[E, 4]`, actions, states `[E, T, 4]`, rewards,
    terminated, truncated `[E, T]`, and gymnasium's length `[E]` (jaxppo's side copies it)."""

    start: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    length: np.ndarray


def gymnasium_episodes(seeds, params: CartPoleParams | None = None, policy=None) -> Episodes:
    """gymnasium's own episodes from `reset(seed=s)`: random actions (`np.random` seeded by
    `s`), or `policy(obs)`; each runs until terminated or truncated (the TimeLimit)."""
    params = params or CartPoleParams()
    limit = int(params.max_episode_steps)
    env = _gym(params)
    rows = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        start = np.asarray(env.unwrapped.state, np.float64).copy()
        rng = np.random.default_rng(int(seed))
        actions, states, rewards, terms, truncs = [], [], [], [], []
        done = False
        while not done:
            action = np.int64(rng.integers(2)) if policy is None else np.int64(policy(obs))
            obs, reward, terminated, truncated, _ = env.step(action)
            actions.append(action)
            states.append(np.asarray(env.unwrapped.state, np.float64).copy())
            rewards.append(reward)
            terms.append(terminated)
            truncs.append(truncated)
            done = terminated or truncated
        rows.append((start, actions, states, rewards, terms, truncs))
    e = len(rows)
    out = Episodes(
        np.stack([r[0] for r in rows]),
        np.zeros((e, limit), np.int64),
        np.full((e, limit, 4), np.nan),
        np.full((e, limit), np.nan),
        np.zeros((e, limit), bool),
        np.zeros((e, limit), bool),
        np.array([len(r[1]) for r in rows]),
    )
    for i, (_, actions, states, rewards, terms, truncs) in enumerate(rows):
        n = len(actions)
        out.actions[i, :n], out.states[i, :n], out.rewards[i, :n] = actions, states, rewards
        out.terminated[i, :n], out.truncated[i, :n] = terms, truncs
    return out


def jaxppo_episodes(ref: Episodes, params: CartPoleParams | None = None) -> Episodes:
    """jaxppo from the same starts, replaying gymnasium's actions open loop (never resets)."""
    params = params or CartPoleParams()
    env = CartPole()
    vstep = jax.vmap(env.step, in_axes=(None, 0, 0, None))

    @jax.jit
    def run(state, actions):
        def body(state, action):
            _, state, reward, terminated, truncated, _ = vstep(None, state, action, params)
            fields = jnp.stack([getattr(state, f) for f in FIELDS], axis=-1)
            return state, (fields, reward, terminated, truncated)

        _, outs = jax.lax.scan(body, state, actions.T)
        return jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), outs)

    start = _state_batch({f: ref.start[:, i] for i, f in enumerate(FIELDS)})
    states, rewards, terminated, truncated = run(start, jnp.asarray(ref.actions))
    done = np.asarray(terminated) | np.asarray(truncated)
    length = np.where(done.any(axis=1), done.argmax(axis=1) + 1, -1)
    return Episodes(
        ref.start,
        ref.actions,
        np.asarray(states, np.float64),
        np.asarray(rewards, np.float64),
        np.asarray(terminated),
        np.asarray(truncated),
        length,
    )


def _mask(ep: Episodes) -> np.ndarray:
    """`[E, T]`: the steps gymnasium took."""
    return np.arange(ep.actions.shape[1])[None, :] < ep.length[:, None]


def _assert_same_flags(ours: Episodes, ref: Episodes):
    np.testing.assert_array_equal(ours.length, ref.length)
    mask = _mask(ref)
    np.testing.assert_array_equal(ours.terminated[mask], ref.terminated[mask])
    np.testing.assert_array_equal(ours.truncated[mask], ref.truncated[mask])


def _all_cases(seed=0) -> Cases:
    params = CartPoleParams()
    return concat_cases(
        TWIN.random_cases(np.random.default_rng(seed), NUM_RANDOM, params), TWIN.hard_cases(params)
    )


@pytest.fixture(scope="module")
def cases():
    return _all_cases()


def balancing_policy(obs) -> int:
    """Pushes toward the side the pole falls to (θ + θ̇/2 > 0: push right)."""
    return int(obs[2] + 0.5 * obs[3] > 0)


# --- spaces, params, kwargs -------------------------------------------------------------------


def test_default_params_are_gymnasium_constants(env):
    p = env.default_params
    ref = gymnasium.make("CartPole-v1").unwrapped
    assert ref.kinematics_integrator == "euler"  # the only integrator jaxppo implements
    for name in (
        "gravity",
        "masscart",
        "masspole",
        "length",
        "force_mag",
        "tau",
        "theta_threshold_radians",
        "x_threshold",
    ):
        assert getattr(p, name) == getattr(ref, name), name
        assert type(getattr(p, name)) is float, name
    assert p.theta_threshold_radians == 12 * 2 * math.pi / 360
    # gymnasium derives these in its __init__; jaxppo's step derives them the same way.
    assert p.masspole + p.masscart == ref.total_mass
    assert p.masspole * p.length == ref.polemass_length
    assert p.sutton_barto_reward is False and ref._sutton_barto_reward is False
    assert p.max_episode_steps == gymnasium.spec("CartPole-v1").max_episode_steps == 500
    assert (p.reset_low, p.reset_high) == (-0.05, 0.05)
    assert jax.tree_util.tree_leaves(p)  # a pytree: vmappable


def test_registry_values(env):
    assert env.reward_threshold == gymnasium.spec("CartPole-v1").reward_threshold == 475.0
    assert env.solved_return[0] == 475.0
    assert env.deterministic_step is True
    assert env.id == "CartPole-v1"


def test_env_is_static_and_hashable(env):
    assert hash(env) == hash(CartPole()) and env == CartPole()
    other = CartPole.from_kwargs(max_episode_steps=200, sutton_barto_reward=True)
    assert other == CartPole.from_kwargs(sutton_barto_reward=True, max_episode_steps=200)
    assert hash(other) == hash(
        CartPole.from_kwargs(sutton_barto_reward=True, max_episode_steps=200)
    )
    assert other != env
    assert other.overrides == (("max_episode_steps", 200), ("sutton_barto_reward", True))
    # Defaults are dropped: the same env.
    assert CartPole.from_kwargs(sutton_barto_reward=False, max_episode_steps=500) == env
    reset = jax.jit(lambda e, key: e.reset(key, e.default_params)[0], static_argnums=0)
    np.testing.assert_array_equal(reset(other, jax.random.key(3)), reset(env, jax.random.key(3)))


def test_kwargs_set_default_params():
    env = CartPole.from_kwargs(sutton_barto_reward=True, max_episode_steps=123)
    p = env.default_params
    assert p.sutton_barto_reward is True and p.max_episode_steps == 123
    assert isinstance(p.max_episode_steps, int)
    assert p.replace(sutton_barto_reward=False, max_episode_steps=500) == CartPoleParams()


def test_unknown_kwarg_is_refused_in_one_line():
    with pytest.raises(ValueError, match="unknown parameter 'gravity'") as e:
        CartPole.from_kwargs(gravity=9.81)
    message = str(e.value)
    assert "\n" not in message and "CartPole-v1" in message
    assert "max_episode_steps" in message and "sutton_barto_reward" in message
    with pytest.raises(ValueError, match="unknown parameter 'render_mode'"):
        CartPole.from_kwargs(render_mode="human")


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"sutton_barto_reward": 1}, "sutton_barto_reward must be true or false"),
        ({"sutton_barto_reward": "yes"}, "sutton_barto_reward must be true or false"),
        ({"max_episode_steps": 0}, "max_episode_steps must be a positive integer"),
        ({"max_episode_steps": 500.0}, "max_episode_steps must be a positive integer"),
        ({"max_episode_steps": True}, "max_episode_steps must be a positive integer"),
    ],
)
def test_bad_kwarg_values_are_refused(kwargs, needle):
    with pytest.raises(ValueError, match=needle) as e:
        CartPole.from_kwargs(**kwargs)
    assert "\n" not in str(e.value) and "CartPole-v1" in str(e.value)


def test_max_episode_steps_is_applied():
    env = CartPole.from_kwargs(max_episode_steps=5)
    params = env.default_params
    step = jax.jit(env.step)
    _, state = env.reset(jax.random.key(0), params)
    flags = []
    for _ in range(7):
        _, state, _, _, truncated, _ = step(None, state, jnp.asarray(1), params)
        flags.append(bool(truncated))
    assert flags == [False] * 4 + [True] * 3  # `time >= limit`: it never resets
    assert int(state.time) == 7


# --- reset ------------------------------------------------------------------------------------


def test_reset_bounds_and_dtypes(env):
    obs, state = batched_reset(env, env.default_params, 10_000)
    assert obs.shape == (10_000, 4) and obs.dtype == jnp.float32
    for f in FIELDS:
        v = np.asarray(getattr(state, f))
        assert v.dtype == float_dtype(), f
        assert np.all(v >= -0.05) and np.all(v < 0.05), f
        assert v.min() < -0.049 and v.max() > 0.049, f
    assert state.time.dtype == jnp.int32 and np.all(state.time == 0)
    np.testing.assert_array_equal(
        obs, np.stack([np.asarray(getattr(state, f), np.float32) for f in FIELDS], -1)
    )
    assert all(env.observation_space.contains(o) for o in np.asarray(obs[:100]))


def test_reset_distribution_ks(env):
    _, state = batched_reset(env, env.default_params, 20_000, seed=1)
    dist = TWIN.reset_distribution(env.default_params)
    for f in FIELDS:
        v = np.asarray(getattr(state, f))
        assert stats.kstest(v, dist[f].cdf).pvalue > 1e-3, f
        # A test that cannot fail is no test: the wrong bounds are rejected.
        assert stats.kstest(v, stats.uniform(-0.055, 0.11).cdf).pvalue < 1e-6, f
    # The fields are independent draws (one uniform call of four values, not one value).
    assert abs(np.corrcoef(np.asarray(state.x), np.asarray(state.theta))[0, 1]) < 0.05


def test_reset_matches_gymnasiums_samples(env):
    ref = gymnasium.make("CartPole-v1")
    theirs = np.stack([ref.reset(seed=s)[0] for s in range(3_000)])
    obs, _ = batched_reset(env, env.default_params, 3_000, seed=2)
    for i, f in enumerate(FIELDS):
        assert stats.ks_2samp(np.asarray(obs[:, i]), theirs[:, i]).pvalue > 1e-3, f


def test_reset_custom_bounds(env):
    params = CartPoleParams(reset_low=-0.2, reset_high=0.1)
    _, state = batched_reset(env, params, 5_000)
    x = np.asarray(state.theta_dot)
    assert x.min() >= -0.2 and x.max() < 0.1 and x.min() < -0.19 and x.max() > 0.09


def test_reset_keys_differ(env):
    _, a = env.reset(jax.random.key(0), env.default_params)
    _, b = env.reset(jax.random.key(1), env.default_params)
    _, c = env.reset(jax.random.key(0), env.default_params)
    assert float(a.x) != float(b.x) and float(a.x) == float(c.x)


# --- jit / vmap / dtypes ----------------------------------------------------------------------


def _some_states(n, seed=0):
    cases = TWIN.random_cases(np.random.default_rng(seed), n, CartPoleParams())
    time = np.random.default_rng(seed).integers(0, 500, n)
    return _state_batch(cases.states, time), jnp.asarray(cases.actions)


def test_jit_equals_eager(env):
    states, actions = _some_states(16)
    params, step = env.default_params, jax.jit(env.step)
    for i in range(16):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        eager = jax.tree_util.tree_leaves(env.step(None, state, actions[i], params))
        jitted = jax.tree_util.tree_leaves(step(None, state, actions[i], params))
        for a, b in zip(eager, jitted, strict=True):
            if X64:  # `rounded` keeps XLA's fused code to numpy's (and eager's) rounding
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            else:
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)


def test_vmap_equals_python_loop(env):
    states, actions = _some_states(32, seed=3)
    params = env.default_params
    batched = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(
        jax.random.split(jax.random.key(0), 32), states, actions, params
    )
    step = jax.jit(env.step)
    for i in range(32):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        single = step(jax.random.key(i), state, actions[i], params)
        for a, b in zip(
            jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batched), strict=True
        ):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])


def test_step_dtypes_and_action_dtypes(env):
    _, state = env.reset(jax.random.key(0), env.default_params)
    params = env.default_params
    outs = {}
    for dtype in (jnp.int32, jnp.int64) if X64 else (jnp.int32,):
        obs, nxt, reward, terminated, truncated, info = jax.jit(env.step)(
            None, state, jnp.asarray(1, dtype), params
        )
        outs[dtype] = (np.asarray(obs), float(nxt.x_dot))
        assert obs.shape == (4,) and obs.dtype == jnp.float32
        assert reward.shape == () and reward.dtype == float_dtype()
        assert terminated.dtype == jnp.bool_ and truncated.dtype == jnp.bool_
        assert nxt.x.dtype == float_dtype() and nxt.time.dtype == jnp.int32 and info == {}
    assert len({v[1] for v in outs.values()}) == 1
    _, left, *_ = env.step(None, state, jnp.asarray(0), params)
    _, right, *_ = env.step(None, state, jnp.asarray(1), params)
    assert float(left.x_dot) < float(state.x_dot) < float(right.x_dot)  # 0 left, 1 right


def test_sutton_barto_reward_is_traced(env):
    """One compiled step serves both reward schemes (the bool is a traced leaf), vmapped."""
    state = CartPoleState(
        *(jnp.asarray(v, float_dtype()) for v in (2.4, 1.0, 0.0, 0.0)),
        time=jnp.zeros((), jnp.int32),
    )  # x leaves the track: terminates
    alive = state.replace(x=jnp.asarray(0.0, float_dtype()))
    params = env.default_params

    @jax.jit
    @functools.partial(jax.vmap, in_axes=(None, 0))
    def step(state, sutton_barto):
        return env.step(
            None, state, jnp.asarray(1), params.replace(sutton_barto_reward=sutton_barto)
        )

    flags = jnp.array([False, True])
    _, _, reward, terminated, _, _ = step(state, flags)
    assert terminated.tolist() == [True, True] and reward.tolist() == [1.0, -1.0]
    _, _, reward, terminated, _, _ = step(alive, flags)
    assert terminated.tolist() == [False, False] and reward.tolist() == [1.0, 0.0]


def test_threshold_semantics_in_the_stored_precision(env):
    """A state exactly on a threshold is alive, the next float beyond it terminates (in the
    precision the state is stored in; float32 rounds the threshold itself)."""
    dtype = np.dtype(float_dtype())
    params = env.default_params
    step = jax.jit(env.step)
    for name, threshold in (("x", params.x_threshold), ("theta", params.theta_threshold_radians)):
        on = dtype.type(threshold)
        for sign in (1, -1):
            for value, expected in (
                (on, False),
                (np.nextafter(on, on * 2), True),
                (np.nextafter(on, 0), False),
            ):
                fields = {f: jnp.asarray(0.0, dtype) for f in FIELDS}
                fields[name] = jnp.asarray(sign * value, dtype)
                state = CartPoleState(**fields, time=jnp.zeros((), jnp.int32))
                for action in (0, 1):
                    _, nxt, *_, terminated, _, _ = step(None, state, jnp.asarray(action), params)
                    assert float(getattr(nxt, name)) == float(sign * value)  # unchanged
                    assert bool(terminated) is expected, (name, sign, value, action)


# --- injected single steps against gymnasium --------------------------------------------------


def _neighbours(value: float, dtype) -> tuple[float, float, float]:
    """`(below, nearest, above)`: the float of `dtype` nearest `value` and its neighbours."""
    v = dtype(value)
    below, above = np.nextafter(v, dtype(-np.inf)), np.nextafter(v, dtype(np.inf))
    return float(below), float(v), float(above)


def test_cases_cover_the_hard_regions(cases):
    x, theta = cases.states["x"], cases.states["theta"]
    quiet_x, quiet_theta = cases.states["x_dot"] == 0, cases.states["theta_dot"] == 0
    p = CartPoleParams()
    dtype = np.dtype(float_dtype()).type
    for values, quiet, t in (
        (x, quiet_x, p.x_threshold),
        (x, quiet_x, -p.x_threshold),
        (theta, quiet_theta, p.theta_threshold_radians),
        (theta, quiet_theta, -p.theta_threshold_radians),
    ):
        below, nearest, above = _neighbours(t, dtype)
        assert np.any((values == below) & quiet) and np.any((values == above) & quiet), t
        # float32(2.4) > 2.4: the one float32 state gymnasium and float32 jaxppo see on
        # different sides of the threshold (left out of float32's hard cases, tested below).
        assert np.any((values == nearest) & quiet) == X64, t
    assert set(np.unique(cases.actions)) == {0, 1} and cases.actions.dtype == np.int64
    assert np.abs(cases.states["theta_dot"]).max() >= 1e15
    assert np.abs(cases.states["x_dot"]).max() >= 1e15
    assert cases.size >= NUM_RANDOM


@pytest.mark.x64
@pytest.mark.parametrize("sutton_barto", [False, True])
def test_x64_injected_steps_are_bit_identical(cases, sutton_barto):
    assert jax.config.jax_enable_x64
    params = CartPoleParams(sutton_barto_reward=sutton_barto)
    ours, ref = jaxppo_steps(cases, params), gymnasium_steps(cases, params)
    gap = np.abs(ours.state - ref.state).max()
    print(f"x64 injected steps ({cases.size} cases): largest state gap {gap}")
    np.testing.assert_array_equal(ours.state, ref.state)
    np.testing.assert_array_equal(ours.obs, ref.obs)
    np.testing.assert_array_equal(ours.reward, ref.reward)
    np.testing.assert_array_equal(np.signbit(ours.reward), np.signbit(ref.reward))  # 0.0, not -0.0
    np.testing.assert_array_equal(ours.terminated, ref.terminated)
    # Both outcomes occur, so `terminated` is really tested, and on the knife edges too.
    assert 0.1 < ref.terminated.mean() < 0.9
    hard = TWIN.hard_cases(params)
    assert ref.terminated[-hard.size :].any() and not ref.terminated[-hard.size :].all()


@pytest.mark.x64
def test_x64_hard_cases_are_bit_identical():
    params = CartPoleParams()
    hard = TWIN.hard_cases(params)
    ours, ref = jaxppo_steps(hard, params), gymnasium_steps(hard, params)
    np.testing.assert_array_equal(ours.state, ref.state)
    np.testing.assert_array_equal(ours.obs, ref.obs)
    np.testing.assert_array_equal(ours.terminated, ref.terminated)
    # The knife edges: on the threshold alive, one float beyond terminated.
    x, x_dot = hard.states["x"], hard.states["x_dot"]
    theta, theta_dot = hard.states["theta"], hard.states["theta_dot"]
    quiet = (x_dot == 0) & (theta_dot == 0)
    xt, tt = params.x_threshold, params.theta_threshold_radians
    inside = quiet & (np.abs(x) <= xt) & (np.abs(theta) <= tt)
    beyond = quiet & ((np.abs(x) > xt) | (np.abs(theta) > tt))
    assert inside.sum() >= 20 and beyond.sum() >= 20
    assert not ref.terminated[inside].any() and ref.terminated[beyond].all()
    # A step that lands within three floats of a threshold, decided by the step's rounding.
    lands = (np.abs(np.abs(ref.state[:, 0]) - xt) <= 4 * np.spacing(xt)) & (x_dot != 0)
    assert lands.sum() >= 4 and ref.terminated[lands].any() and not ref.terminated[lands].all()


@pytest.mark.x64
def test_x64_custom_physics_is_bit_identical():
    """Params reach the dynamics as gymnasium's attributes do (set on its unwrapped env)."""
    params = CartPoleParams(
        gravity=9.81, masscart=1.3, masspole=0.2, length=0.7, force_mag=7.5, tau=0.01
    )
    cases = TWIN.random_cases(np.random.default_rng(5), 2_000, params)
    base = _gym(params).unwrapped
    for name in ("gravity", "masscart", "masspole", "length", "force_mag", "tau"):
        setattr(base, name, getattr(params, name))
    base.total_mass = base.masspole + base.masscart
    base.polemass_length = base.masspole * base.length
    states = []
    for i in range(cases.size):
        TWIN.inject(base, {f: cases.states[f][i] for f in FIELDS})
        base.step(cases.actions[i])
        states.append(np.asarray(base.state))
    ours = jaxppo_steps(cases, params)
    np.testing.assert_array_equal(ours.state, np.stack(states))
    assert np.any(ours.state != jaxppo_steps(cases).state)


@pytest.mark.x64
def test_x64_bit_identical_however_params_reach_the_step(cases):
    """XLA turns `a / c` into `a * (1 / c)` for a constant `c` (params closed over) or a
    broadcast one (unbatched params under vmap); the step must keep true divisions."""
    params = CartPoleParams()
    sub = Cases({f: v[:3_000] for f, v in cases.states.items()}, cases.actions[:3_000])
    ref = gymnasium_steps(sub, params).state
    env = CartPole()
    states, actions = _state_batch(sub.states), jnp.asarray(sub.actions)

    def fields(state):
        return np.stack([np.asarray(getattr(state, f)) for f in FIELDS], -1)

    vstep = jax.vmap(env.step, in_axes=(None, 0, 0, None))
    closed = jax.jit(lambda s, a: vstep(None, s, a, params)[1])
    np.testing.assert_array_equal(fields(closed(states, actions)), ref)

    def scanned(s, a):
        return jax.lax.scan(lambda c, x: (c, env.step(None, x[0], x[1], params)[1]), 0, (s, a))[1]

    np.testing.assert_array_equal(fields(jax.jit(scanned)(states, actions)), ref)
    right = actions == 1
    one = jax.jit(
        lambda s: jax.vmap(env.step, in_axes=(None, 0, None, None))(
            None, s, jnp.asarray(1), params
        )[1]
    )
    np.testing.assert_array_equal(fields(one(states))[np.asarray(right)], ref[np.asarray(right)])
    # One state, both actions (vmapped over the action only): XLA would reassociate
    # `(c · θ̈) · broadcast(cos θ)` if the products were not rounded one by one.
    both = jax.jit(
        lambda s: jax.vmap(env.step, in_axes=(None, None, 0, None))(
            None, s, jnp.array([0, 1]), params
        )[1]
    )
    for i in range(300):
        pair = fields(both(jax.tree_util.tree_map(lambda v, i=i: v[i], states)))
        np.testing.assert_array_equal(pair[int(sub.actions[i])], ref[i])
    batched = jax.tree_util.tree_map(lambda v: jnp.full(sub.size, v), params)
    every = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, 0)))(None, states, actions, batched)
    np.testing.assert_array_equal(fields(every[1]), ref)


def test_float32_injected_steps_match_gymnasium():
    if X64:
        pytest.skip("float32 parity runs in the default (float32) mode")
    cases = _stored(_all_cases())
    ours, ref = jaxppo_steps(cases), gymnasium_steps(cases)
    scale = TWIN.float32_scale(cases)
    rel = np.abs(ours.state - ref.state).max(-1) / scale
    obs_rel = np.abs(ours.obs.astype(np.float64) - ref.obs).max(-1) / scale
    print(f"float32 injected steps ({cases.size} cases): largest relative gap {rel.max():.3g}")
    assert rel.max() <= TWIN.float32.state and obs_rel.max() <= TWIN.float32.obs
    random = np.arange(cases.size) < NUM_RANDOM  # |state| <= 50: within 2.2e-6 absolute
    assert np.abs(ours.state - ref.state)[random].max() <= 2.5e-6
    np.testing.assert_array_equal(ours.terminated, ref.terminated)
    assert ref.terminated[~random].any() and not ref.terminated[~random].all()
    np.testing.assert_array_equal(ours.reward, ref.reward)
    sb = CartPoleParams(sutton_barto_reward=True)
    ours_sb, ref_sb = jaxppo_steps(cases, sb), gymnasium_steps(cases, sb)
    np.testing.assert_array_equal(ours_sb.reward, ref_sb.reward)
    assert set(np.unique(ref_sb.reward)) == {-1.0, 0.0}


def test_float32_thresholds_differ_only_within_their_own_rounding():
    """The float64 knife edges, stored in float32: float32(2.4) = 2.4000000954 is beyond
    gymnasium's 2.4 but on jaxppo's float32 threshold, so it terminates only in gymnasium.
    Every difference is one the twin's `float32_knife_edges` marks."""
    if X64:
        pytest.skip("float32 rounding of the thresholds")
    p = CartPoleParams()
    xs = [v for t in (p.x_threshold, -p.x_threshold) for v in _neighbours(t, np.float64)]
    thetas = [
        v
        for t in (p.theta_threshold_radians, -p.theta_threshold_radians)
        for v in _neighbours(t, np.float64)
    ]
    n = len(xs) + len(thetas)
    cases = _stored(
        Cases(
            {
                "x": np.array(xs + [0.0] * len(thetas)),
                "x_dot": np.zeros(n),
                "theta": np.array([0.0] * len(xs) + thetas),
                "theta_dot": np.zeros(n),
            },
            np.tile([0, 1], n // 2).astype(np.int64),
        )
    )
    ours, ref = jaxppo_steps(cases), gymnasium_steps(cases)
    knife = TWIN.float32_knife_edges({f: ref.state[:, i] for i, f in enumerate(FIELDS)}, p)
    # Every float64 neighbour of either threshold rounds to its float32, which is beyond it.
    assert ref.terminated.all() and not ours.terminated.any() and knife.all()


# --- whole episodes ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def random_episodes():
    ref = gymnasium_episodes(range(1_000))
    return ref, jaxppo_episodes(ref)


def test_random_episodes_terminate_on_gymnasiums_step(random_episodes):
    ref, ours = random_episodes
    assert ref.terminated[np.arange(len(ref.length)), ref.length - 1].all()  # all terminate
    _assert_same_flags(ours, ref)
    mask = _mask(ref)
    np.testing.assert_array_equal(ours.rewards[mask], ref.rewards[mask])
    gap = np.abs(ours.states[mask] - ref.states[mask]).max()
    tol = TWIN.x64 if X64 else TWIN.float32
    print(f"1,000 random episodes ({mask.sum()} steps): largest state gap {gap:.3g}")
    assert gap <= tol.episode_state
    if X64:
        np.testing.assert_array_equal(ours.states[mask], ref.states[mask])


@pytest.mark.parametrize("sutton_barto", [False, True])
def test_random_episodes_with_either_reward(sutton_barto):
    params = CartPoleParams(sutton_barto_reward=sutton_barto, max_episode_steps=40)
    ref = gymnasium_episodes(range(2_000, 2_200), params)
    ours = jaxppo_episodes(ref, params)
    _assert_same_flags(ours, ref)
    assert ref.truncated.any() and ref.terminated.any()  # a 40-step limit: both endings
    mask = _mask(ref)
    np.testing.assert_array_equal(ours.rewards[mask], ref.rewards[mask])
    assert set(np.unique(ref.rewards[mask])) == ({-1.0, 0.0} if sutton_barto else {1.0})


@pytest.fixture(scope="module")
def balancing_episodes():
    return gymnasium_episodes(range(10), policy=balancing_policy)


def test_balancing_controller_reaches_the_time_limit(balancing_episodes):
    ref = balancing_episodes
    assert (ref.length == 500).all()
    assert ref.truncated[:, -1].all() and not ref.truncated[:, :-1].any()
    assert not ref.terminated.any()
    # The same controller, closed loop on jaxppo's own observations, also reaches the limit
    # (in float32 too), and `truncated` comes on the 500th step exactly.
    env = CartPole()
    params, step = env.default_params, jax.jit(env.step)
    for seed in range(3):
        obs, state = env.reset(jax.random.key(seed), params)
        for t in range(1, 501):
            obs, state, reward, terminated, truncated, _ = step(
                None, state, jnp.asarray(balancing_policy(np.asarray(obs))), params
            )
            assert not bool(terminated) and bool(truncated) == (t == 500) and float(reward) == 1.0


@pytest.mark.x64
def test_x64_balancing_episodes_replay_bit_identically(balancing_episodes):
    """gymnasium's 500-step episodes replayed open loop: truncated on step 500, same states."""
    ref = balancing_episodes
    ours = jaxppo_episodes(ref)
    _assert_same_flags(ours, ref)
    assert (ours.length == 500).all() and not ours.terminated.any()
    np.testing.assert_array_equal(ours.states, ref.states)
    np.testing.assert_array_equal(ours.rewards, ref.rewards)
