"""MountainCar-v0 and MountainCarContinuous-v0: spaces, params, kwargs, reset, jit/vmap, and
parity with gymnasium's `MountainCarEnv` and `Continuous_MountainCarEnv`.

gymnasium is the reference. Injected single steps put a state into
`gymnasium.make(...).unwrapped` and step it; the continuous car is injected both as a float64
array (as gymnasium's reset leaves it: jaxppo's `time == 0`) and as a float32 one (as its step
leaves it: `time > 0`), since numpy computes the step in the state's dtype. Whole episodes start
from gymnasium's own reset states and replay gymnasium's actions (random, or an energy-pumping
controller run closed loop on gymnasium's side) open loop in jaxppo. Under JAX_ENABLE_X64=1
(`-m x64`) everything is asserted bit-identical.
"""

from __future__ import annotations

import inspect
from typing import NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxppo.envs.mountain_car import (
    MountainCar,
    MountainCarContinuous,
    MountainCarContinuousParams,
    MountainCarParams,
    MountainCarState,
)
from jaxppo.envs.spaces import float_dtype
from jaxppo.reference.twins.base import Cases, concat_cases
from jaxppo.reference.twins.mountain_car import (
    CONTINUOUS_ACTIONS,
    MountainCarContinuousTwin,
    MountainCarTwin,
)
from tests.helpers import batched_reset

X64 = bool(jax.config.jax_enable_x64)
NUM_RANDOM = 10_000
DISCRETE, CONTINUOUS = "MountainCar-v0", "MountainCarContinuous-v0"
IDS = (DISCRETE, CONTINUOUS)
ENVS = {DISCRETE: MountainCar, CONTINUOUS: MountainCarContinuous}
TWINS = {DISCRETE: MountainCarTwin(), CONTINUOUS: MountainCarContinuousTwin()}
# (env id, gymnasium's state dtype): the continuous car from a reset's and from a step's state.
STATE_KINDS = [(DISCRETE, np.float64), (CONTINUOUS, np.float64), (CONTINUOUS, np.float32)]
KIND_IDS = ["discrete", "continuous-float64-state", "continuous-float32-state"]


# --- the side-by-side helpers -----------------------------------------------------------------


class Steps(NamedTuple):
    """One step from each case: next position, velocity, reward `[N]` float64, obs `[N, 2]`
    float32, terminated `[N]`."""

    position: np.ndarray
    velocity: np.ndarray
    reward: np.ndarray
    obs: np.ndarray
    terminated: np.ndarray


def _stored(cases: Cases, state_dtype=np.float64) -> Cases:
    """The cases as both sides can hold them: float32-rounded for a float32 gymnasium state or
    in jaxppo's float32 mode."""
    dtype = np.float32 if state_dtype == np.float32 or not X64 else np.float64
    return Cases(
        {f: v.astype(dtype).astype(np.float64) for f, v in cases.states.items()}, cases.actions
    )


def gymnasium_steps(env_id: str, params, cases: Cases, state_dtype=np.float64) -> Steps:
    """One step of gymnasium's unwrapped env from each case, its state a `state_dtype` array."""
    twin = TWINS[env_id]
    env = gymnasium.make(env_id, goal_velocity=float(params.goal_velocity))
    env.reset(seed=0)
    n = cases.size
    out = Steps(
        np.empty(n), np.empty(n), np.empty(n), np.empty((n, 2), np.float32), np.empty(n, bool)
    )
    for i in range(n):
        state = {f: cases.states[f][i] for f in twin.fields}
        if state_dtype == np.float32:
            twin.inject_float32(env, state)
        else:
            twin.inject(env, state)
        obs, reward, terminated, _, _ = env.unwrapped.step(cases.actions[i])
        read = twin.read(env)
        out.position[i], out.velocity[i] = read["position"], read["velocity"]
        out.reward[i], out.obs[i], out.terminated[i] = reward, obs, terminated
        np.testing.assert_array_equal(np.asarray(obs, np.float32), twin.observe(env))
    return out


def jaxppo_steps(env_id: str, params, cases: Cases, state_dtype=np.float64) -> Steps:
    """One jaxppo step from each case (vmapped, jitted); a float32 gymnasium state is one a
    step left, so `time = 1`."""
    env = ENVS[env_id]()
    dtype = float_dtype()
    n = cases.size
    state = MountainCarState(
        position=jnp.asarray(cases.states["position"], dtype),
        velocity=jnp.asarray(cases.states["velocity"], dtype),
        time=jnp.full(n, 1 if state_dtype == np.float32 else 0, jnp.int32),
    )
    keys = jax.random.split(jax.random.key(0), n)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    obs, nxt, reward, terminated, truncated, _ = step(
        keys, state, jnp.asarray(cases.actions), params
    )
    assert obs.dtype == jnp.float32 and reward.dtype == dtype and terminated.dtype == jnp.bool_
    return Steps(
        np.asarray(nxt.position, np.float64),
        np.asarray(nxt.velocity, np.float64),
        np.asarray(reward, np.float64),
        np.asarray(obs),
        np.asarray(terminated),
    )


def _hard_cases(env_id: str, params, state_dtype) -> Cases:
    twin = TWINS[env_id]
    if env_id == CONTINUOUS:
        return twin.hard_cases(params, state_dtype)
    return twin.hard_cases(params)


def _all_cases(env_id: str, params, state_dtype, seed=0) -> Cases:
    twin = TWINS[env_id]
    random = twin.random_cases(np.random.default_rng(seed), NUM_RANDOM, params)
    return _stored(concat_cases(random, _hard_cases(env_id, params, state_dtype)), state_dtype)


def _assert_bit_identical(ours: Steps, ref: Steps):
    for name in Steps._fields:
        np.testing.assert_array_equal(getattr(ours, name), getattr(ref, name), err_msg=name)


class Episode(NamedTuple):
    position: np.ndarray  # [T]
    velocity: np.ndarray
    reward: np.ndarray
    obs: np.ndarray  # [T, 2]
    terminated: np.ndarray
    truncated: np.ndarray
    start: float  # the reset's position (velocity 0)
    actions: np.ndarray  # [T, ...] as gymnasium took them


def gymnasium_episode(env_id: str, seed: int, policy, params=None) -> Episode:
    """One episode of `gymnasium.make(env_id)` (its TimeLimit included) from its own reset,
    `policy(obs, t)` choosing each action."""
    twin = TWINS[env_id]
    params = ENVS[env_id]().default_params if params is None else params
    env = gymnasium.make(
        env_id,
        goal_velocity=float(params.goal_velocity),
        max_episode_steps=int(params.max_episode_steps),
    )
    obs, _ = env.reset(seed=seed)
    start = float(np.asarray(env.unwrapped.state, np.float64)[0])
    rows, actions = [], []
    for t in range(100_000):
        action = policy(obs, t)
        obs, reward, terminated, truncated, _ = env.step(action)
        state = twin.read(env)
        rows.append((state["position"], state["velocity"], reward, obs, terminated, truncated))
        actions.append(action)
        if terminated or truncated:
            break
    cols = list(zip(*rows, strict=True))
    return Episode(
        np.array(cols[0]),
        np.array(cols[1]),
        np.array(cols[2], np.float64),
        np.stack([np.asarray(o, np.float32) for o in cols[3]]),
        np.array(cols[4], bool),
        np.array(cols[5], bool),
        start,
        np.stack([np.asarray(a) for a in actions]),
    )


def jaxppo_episode(env_id: str, ref: Episode, params=None) -> Episode:
    """gymnasium's episode `ref` replayed open loop in jaxppo (one `lax.scan`) from the same
    reset state; every step is kept (jaxppo never resets), so the flags say where it ended."""
    env = ENVS[env_id]()
    params = env.default_params if params is None else params
    dtype = float_dtype()
    state = MountainCarState(
        position=jnp.asarray(ref.start, dtype),
        velocity=jnp.zeros((), dtype),
        time=jnp.zeros((), jnp.int32),
    )

    def body(state, action):
        obs, state, reward, terminated, truncated, _ = env.step(None, state, action, params)
        return state, (state.position, state.velocity, reward, obs, terminated, truncated)

    _, out = jax.jit(lambda s, xs: jax.lax.scan(body, s, xs))(state, jnp.asarray(ref.actions))
    out = [np.asarray(x) for x in out]
    return Episode(
        out[0].astype(np.float64),
        out[1].astype(np.float64),
        out[2].astype(np.float64),
        out[3],
        out[4],
        out[5],
        ref.start,
        ref.actions,
    )


def random_policy(env_id: str, seed: int):
    space = ENVS[env_id]().action_space
    actions = TWINS[env_id].episode_actions(np.random.default_rng(seed), 1_000, space)
    return lambda obs, t: actions[t]


def pumping_policy(env_id: str, force: float = 1.0):
    """Pushes in the direction the car moves (right when at rest): pumps energy into the
    swing until it climbs the right hill."""
    if env_id == DISCRETE:
        return lambda obs, t: np.int64(0 if obs[1] < 0 else 2)
    return lambda obs, t: np.array([-force if obs[1] < 0 else force], np.float32)


def _assert_same_ending(ours: Episode, ref: Episode):
    """jaxppo's flags equal gymnasium's on every step gymnasium took (it stopped at the first
    terminated or truncated one)."""
    np.testing.assert_array_equal(ours.terminated, ref.terminated)
    np.testing.assert_array_equal(ours.truncated, ref.truncated)


# --- spaces, params, kwargs ---------------------------------------------------------------------


def test_default_params_are_gymnasium_constants():
    ref = gymnasium.make(DISCRETE).unwrapped
    p = MountainCar().default_params
    for name in ("min_position", "max_position", "max_speed", "goal_position", "force", "gravity"):
        assert getattr(p, name) == getattr(ref, name), name
    assert p.goal_velocity == ref.goal_velocity == 0
    assert (p.reset_low, p.reset_high, p.max_episode_steps) == (-0.6, -0.4, 200)

    ref = gymnasium.make(CONTINUOUS).unwrapped
    p = MountainCarContinuous().default_params
    for name in (
        "min_action",
        "max_action",
        "min_position",
        "max_position",
        "max_speed",
        "goal_position",
        "power",
    ):
        assert getattr(p, name) == getattr(ref, name), name
    assert p.goal_velocity == ref.goal_velocity == 0
    assert p.gravity == 0.0025  # a literal in gymnasium's step
    assert "0.0025 * math.cos(3 * position)" in inspect.getsource(type(ref).step)
    assert (p.reset_low, p.reset_high, p.max_episode_steps) == (-0.6, -0.4, 999)
    assert jax.tree_util.tree_leaves(p)  # a pytree: vmappable


@pytest.mark.parametrize("env_id", IDS)
def test_registry_values(env_id):
    env, spec = ENVS[env_id](), gymnasium.spec(env_id)
    assert env.id == env_id
    assert env.reward_threshold == spec.reward_threshold
    assert env.default_params.max_episode_steps == spec.max_episode_steps
    assert env.solved_return[0] == spec.reward_threshold
    assert env.deterministic_step


@pytest.mark.parametrize("env_id", IDS)
def test_env_is_static_and_hashable(env_id):
    cls = ENVS[env_id]
    env = cls()
    assert hash(env) == hash(cls()) and env == cls()
    assert MountainCar() != MountainCarContinuous()
    assert cls.from_kwargs(goal_velocity=0.01) == cls(overrides=(("goal_velocity", 0.01),))
    assert hash(cls.from_kwargs(goal_velocity=0.01)) == hash(cls.from_kwargs(goal_velocity=0.01))
    assert (
        cls.from_kwargs(goal_velocity=0, max_episode_steps=cls().default_params.max_episode_steps)
        == env
    )

    reset = jax.jit(lambda e, key: e.reset(key, e.default_params)[0], static_argnums=0)
    np.testing.assert_array_equal(reset(env, jax.random.key(3)), reset(cls(), jax.random.key(3)))


@pytest.mark.parametrize("env_id", IDS)
def test_kwargs_are_gymnasiums_constructor_plus_time_limit(env_id):
    cls = ENVS[env_id]
    constructor = set(inspect.signature(type(gymnasium.make(env_id).unwrapped)).parameters)
    assert constructor - {"render_mode"} == {"goal_velocity"}
    env = cls.from_kwargs(goal_velocity=0.02, max_episode_steps=50)
    p = env.default_params
    assert (p.goal_velocity, p.max_episode_steps) == (0.02, 50)
    assert isinstance(p.max_episode_steps, int) and isinstance(p.goal_velocity, float)
    assert p.max_speed == cls().default_params.max_speed  # the rest stay defaults


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("name", ["gravity", "force", "render_mode", "goal_position"])
def test_unknown_kwarg_is_refused_in_one_line(env_id, name):
    with pytest.raises(ValueError, match=f"unknown parameter '{name}'") as e:
        ENVS[env_id].from_kwargs(**{name: 1.0})
    message = str(e.value)
    assert "\n" not in message and env_id in message
    assert "goal_velocity" in message and "max_episode_steps" in message


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"goal_velocity": "0"}, "goal_velocity must be a finite number"),
        ({"goal_velocity": float("inf")}, "goal_velocity must be a finite number"),
        ({"goal_velocity": True}, "goal_velocity must be a finite number"),
        ({"max_episode_steps": 0}, "max_episode_steps must be a positive integer"),
        ({"max_episode_steps": 10.0}, "max_episode_steps must be a positive integer"),
    ],
)
def test_bad_kwarg_values_are_refused(env_id, kwargs, needle):
    with pytest.raises(ValueError, match=needle) as e:
        ENVS[env_id].from_kwargs(**kwargs)
    assert "\n" not in str(e.value) and env_id in str(e.value)


@pytest.mark.parametrize("env_id", IDS)
def test_max_episode_steps_is_applied(env_id):
    env = ENVS[env_id].from_kwargs(max_episode_steps=3)
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    action = jnp.asarray(1) if env_id == DISCRETE else jnp.zeros(1, jnp.float32)
    step = jax.jit(env.step)
    flags = []
    for _ in range(5):
        _, state, _, terminated, truncated, _ = step(None, state, action, params)
        flags.append(bool(truncated))
        assert not bool(terminated)
    assert flags == [False, False, True, True, True]  # never resets: time keeps counting
    assert int(state.time) == 5
    # gymnasium's TimeLimit with the same kwarg.
    ref = gymnasium.make(env_id, max_episode_steps=3)
    ref.reset(seed=0)
    gym_action = 1 if env_id == DISCRETE else np.zeros(1, np.float32)
    assert [ref.step(gym_action)[3] for _ in range(3)] == [False, False, True]


@pytest.mark.parametrize("env_id", IDS)
def test_goal_velocity_reaches_the_dynamics(env_id):
    """From a state whose step ends past the goal with velocity ~0.01: terminated for
    goal_velocity 0, not for 0.05 — on both sides."""
    cases = Cases(
        {"position": np.array([0.55]), "velocity": np.array([0.01])},
        np.array([1]) if env_id == DISCRETE else np.zeros((1, 1), np.float32),
    )
    for goal_velocity, expected in ((0.0, True), (0.05, False)):
        env = ENVS[env_id].from_kwargs(goal_velocity=goal_velocity)
        ours = jaxppo_steps(env_id, env.default_params, cases)
        ref = gymnasium_steps(env_id, env.default_params, cases)
        assert ours.terminated[0] == ref.terminated[0] == expected


# --- reset --------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_reset_bounds_and_dtypes(env_id):
    env = ENVS[env_id]()
    obs, state = batched_reset(env, env.default_params, 10_000)
    assert obs.shape == (10_000, 2) and obs.dtype == jnp.float32
    assert state.position.dtype == state.velocity.dtype == float_dtype()
    assert state.time.dtype == jnp.int32 and np.all(state.time == 0)
    position = np.asarray(state.position)
    assert np.all((position >= -0.6) & (position < -0.4))
    assert position.min() < -0.599 and position.max() > -0.401
    assert np.all(np.asarray(state.velocity) == 0.0)
    np.testing.assert_array_equal(
        obs, np.stack([position, np.zeros(10_000)], -1).astype(np.float32)
    )
    assert all(env.observation_space.contains(o) for o in np.asarray(obs[:100]))


@pytest.mark.parametrize("env_id", IDS)
def test_reset_distribution_ks(env_id):
    env, twin = ENVS[env_id](), TWINS[env_id]
    _, state = batched_reset(env, env.default_params, 20_000, seed=1)
    dist = twin.reset_distribution(env.default_params)
    assert dist["velocity"] == 0.0
    position = np.asarray(state.position, np.float64)
    assert stats.kstest(position, dist["position"].cdf).pvalue > 1e-3
    # The test can fail: slightly wrong bounds are rejected.
    assert stats.kstest(position, stats.uniform(-0.61, 0.22).cdf).pvalue < 1e-6
    # And against gymnasium's own resets.
    ref = gymnasium.make(env_id)
    samples = [float(ref.reset(seed=s)[0][0]) for s in range(2_000)]
    assert stats.ks_2samp(np.float32(position[:2_000]), samples).pvalue > 1e-3


@pytest.mark.parametrize("env_id", IDS)
def test_reset_custom_bounds_and_keys(env_id):
    env = ENVS[env_id]()
    params = env.default_params.replace(reset_low=-1.0, reset_high=0.2)
    _, state = batched_reset(env, params, 5_000)
    position = np.asarray(state.position)
    assert position.min() >= -1.0 and position.max() < 0.2
    assert position.min() < -0.99 and position.max() > 0.19
    _, a = env.reset(jax.random.key(0), env.default_params)
    _, b = env.reset(jax.random.key(1), env.default_params)
    _, c = env.reset(jax.random.key(0), env.default_params)
    assert float(a.position) != float(b.position) and float(a.position) == float(c.position)


# --- jit, vmap, dtypes ----------------------------------------------------------------------------


def _some_states(env_id, n, seed=0):
    twin, params = TWINS[env_id], ENVS[env_id]().default_params
    cases = twin.random_cases(np.random.default_rng(seed), n, params)
    rng = np.random.default_rng(seed + 1)
    dtype = float_dtype()
    state = MountainCarState(
        position=jnp.asarray(cases.states["position"], dtype),
        velocity=jnp.asarray(cases.states["velocity"], dtype),
        time=jnp.asarray(rng.integers(0, 3, n), jnp.int32),  # both kinds of state
    )
    return state, jnp.asarray(cases.actions)


@pytest.mark.parametrize("env_id", IDS)
def test_jit_equals_eager(env_id):
    env = ENVS[env_id]()
    states, actions = _some_states(env_id, 12)
    step = jax.jit(env.step)
    for i in range(12):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        eager = env.step(None, state, actions[i], env.default_params)
        jitted = step(None, state, actions[i], env.default_params)
        for a, b in zip(
            jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(jitted), strict=True
        ):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("env_id", IDS)
def test_vmap_equals_python_loop(env_id):
    env = ENVS[env_id]()
    params = env.default_params
    states, actions = _some_states(env_id, 32, seed=3)
    keys = jax.random.split(jax.random.key(0), 32)
    batched = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, states, actions, params)
    step = jax.jit(env.step)
    for i in range(32):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        single = step(keys[i], state, actions[i], params)
        for a, b in zip(
            jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batched), strict=True
        ):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])


def test_vmapped_params():
    """Params are traced: a batch of goal velocities in one call."""
    env = MountainCar()
    params = jax.tree_util.tree_map(lambda x: jnp.stack([jnp.asarray(x)] * 2), env.default_params)
    params = params.replace(goal_velocity=jnp.asarray([0.0, 0.05], float_dtype()))
    state = MountainCarState(
        position=jnp.full(2, 0.55, float_dtype()),
        velocity=jnp.full(2, 0.01, float_dtype()),
        time=jnp.zeros(2, jnp.int32),
    )
    step = jax.vmap(env.step, in_axes=(None, 0, None, 0))
    _, _, _, terminated, _, _ = jax.jit(step)(None, state, jnp.asarray(1), params)
    np.testing.assert_array_equal(terminated, [True, False])


@pytest.mark.parametrize("action", [np.int32(2), np.int64(2), 2])
def test_discrete_action_dtypes(action):
    env = MountainCar()
    _, state = env.reset(jax.random.key(0), env.default_params)
    obs, nxt, reward, terminated, truncated, info = jax.jit(env.step)(
        None, state, jnp.asarray(action), env.default_params
    )
    assert obs.shape == (2,) and obs.dtype == jnp.float32
    assert reward.shape == () and reward.dtype == float_dtype() and float(reward) == -1.0
    assert terminated.dtype == truncated.dtype == jnp.bool_ and info == {}
    assert nxt.position.dtype == float_dtype() and int(nxt.time) == 1


def test_continuous_action_shapes_and_dtypes():
    env = MountainCarContinuous()
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    out_vector = step(None, state, jnp.array([0.5], jnp.float32), params)
    out_scalar = step(None, state, jnp.asarray(0.5, jnp.float32), params)
    for a, b in zip(
        jax.tree_util.tree_leaves(out_vector), jax.tree_util.tree_leaves(out_scalar), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    obs, nxt, reward, terminated, truncated, _ = out_vector
    assert obs.dtype == jnp.float32 and reward.dtype == float_dtype()
    assert nxt.position.dtype == nxt.velocity.dtype == float_dtype()
    # The stored state is float32-valued, as gymnasium's `np.array(..., np.float32)`.
    assert float(np.float32(nxt.position)) == float(nxt.position)


def test_continuous_penalty_uses_the_unclipped_action():
    env = MountainCarContinuous()
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    _, big, r_big, *_ = step(None, state, jnp.array([10.0], jnp.float32), params)
    _, one, r_one, *_ = step(None, state, jnp.array([1.0], jnp.float32), params)
    assert float(big.velocity) == float(one.velocity)  # the force is clipped
    assert float(r_big) == pytest.approx(-10.0, rel=1e-6)  # 0.1 · 10², not 0.1 · 1²
    assert float(r_one) == pytest.approx(-0.1, rel=1e-6)


@pytest.mark.parametrize("env_id", IDS)
def test_left_wall_stops_the_car(env_id):
    env = ENVS[env_id]()
    state = MountainCarState(
        position=jnp.asarray(-1.19, float_dtype()),
        velocity=jnp.asarray(-0.07, float_dtype()),
        time=jnp.asarray(5, jnp.int32),
    )
    action = jnp.asarray(0) if env_id == DISCRETE else jnp.array([-1.0], jnp.float32)
    _, nxt, *_ = env.step(None, state, action, env.default_params)
    assert float(nxt.position) == float(np.float32(-1.2)) or float(nxt.position) == -1.2
    assert float(nxt.velocity) == 0.0


def test_continuous_state_kind_follows_time():
    """Under x64 a `time == 0` state steps in float64 (gymnasium's reset leaves a float64
    array), a later one in float32 (its step leaves a float32 array); gymnasium agrees."""
    env, params = MountainCarContinuous(), MountainCarContinuous().default_params
    cases = _stored(TWINS[CONTINUOUS].random_cases(np.random.default_rng(5), 500, params))
    from_reset = jaxppo_steps(CONTINUOUS, params, cases, np.float64)
    from_step = jaxppo_steps(CONTINUOUS, params, cases, np.float32)
    ref = gymnasium_steps(CONTINUOUS, params, cases, np.float32)
    if X64:
        assert np.any(from_reset.velocity != from_step.velocity)  # the dtype matters
        _assert_bit_identical(from_step, ref)
    else:
        _assert_bit_identical(from_reset, from_step)  # one kind of state in float32 mode
    del env


# --- injected single steps against gymnasium ------------------------------------------------


def _flips_between_adjacent_floats(values: np.ndarray, flags: np.ndarray) -> bool:
    order = np.argsort(values)
    values, flags = values[order], flags[order]
    adjacent = np.nextafter(values[:-1], np.inf) == values[1:]
    return bool(np.any(adjacent & (flags[:-1] != flags[1:])))


@pytest.mark.parametrize("env_id", IDS)
def test_cases_cover_the_hard_regions(env_id):
    params = ENVS[env_id]().default_params
    cases = _hard_cases(env_id, params, np.float64)
    p, v = cases.states["position"], cases.states["velocity"]
    lo, speed, goal = params.min_position, params.max_speed, params.goal_position
    assert (
        np.any(p == lo) and np.any(p == np.nextafter(lo, 0)) and np.any(p == np.nextafter(lo, -2))
    )
    at_wall = v[p == lo]
    assert np.any(at_wall == 0.0) and np.any((at_wall < 0) & (at_wall > -1e-300))
    assert np.any(v == speed) and np.any(v == -speed) and np.any(np.abs(v) > speed)
    ref = gymnasium_steps(env_id, params, cases)
    assert ref.terminated.any() and not ref.terminated.all()
    # Per action, two adjacent floats of the start position (a velocity past the goal's) and
    # of the start velocity (past the goal) whose steps fall either side of the goal.
    keys = cases.actions if env_id == DISCRETE else cases.actions[:, 0]
    for action in np.unique(keys):
        mine = keys == action
        by_position = mine & (v == params.goal_velocity + 0.01) & (np.abs(p - goal) < 0.05)
        assert _flips_between_adjacent_floats(p[by_position], ref.terminated[by_position])
        by_velocity = mine & (p == goal + 0.02)
        assert _flips_between_adjacent_floats(v[by_velocity], ref.terminated[by_velocity])
    # Steps that end at the wall with velocity 0, and on the speed clip.
    assert np.any(
        (ref.position == np.float32(lo) if env_id == CONTINUOUS else ref.position == lo)
        & (ref.velocity == 0)
    )
    assert np.any(ref.velocity == (speed if env_id == DISCRETE else float(np.float32(speed))))
    if env_id == DISCRETE:
        assert set(cases.actions.tolist()) == {0, 1, 2}
    else:
        a = cases.actions[:, 0]
        for value in (1.5, 10.0, np.nextafter(np.float32(1), np.float32(2))):
            assert np.any(a == np.float32(value)) and np.any(a == -np.float32(value))


@pytest.mark.x64
@pytest.mark.parametrize("env_id, state_dtype", STATE_KINDS, ids=KIND_IDS)
def test_x64_injected_steps_are_bit_identical(env_id, state_dtype):
    assert X64
    params = ENVS[env_id]().default_params
    cases = _all_cases(env_id, params, state_dtype)
    assert cases.size >= NUM_RANDOM + 200
    ours = jaxppo_steps(env_id, params, cases, state_dtype)
    ref = gymnasium_steps(env_id, params, cases, state_dtype)
    _assert_bit_identical(ours, ref)


@pytest.mark.x64
@pytest.mark.parametrize("env_id, state_dtype", STATE_KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("goal_velocity", [0.01, -0.005, 0.0700000001])
def test_x64_goal_velocity_is_bit_identical(env_id, state_dtype, goal_velocity):
    """The hard cases rebuilt around another goal velocity (the make kwarg). 0.0700000001
    lies between max_speed and float32(max_speed): a velocity clipped to the Python float
    max_speed misses it in float64, a float32 velocity reaches it in float32."""
    params = ENVS[env_id].from_kwargs(goal_velocity=goal_velocity).default_params
    cases = _stored(_hard_cases(env_id, params, state_dtype), state_dtype)
    ours = jaxppo_steps(env_id, params, cases, state_dtype)
    ref = gymnasium_steps(env_id, params, cases, state_dtype)
    # Beyond max_speed only a float32 state's unclipped float32(max_speed) reaches the goal.
    unreachable = goal_velocity > params.max_speed and state_dtype == np.float64
    assert ref.terminated.any() != unreachable
    _assert_bit_identical(ours, ref)


def _float32_mode_check(env_id, state_dtype, cases):
    params = ENVS[env_id]().default_params
    twin = TWINS[env_id]
    ours = jaxppo_steps(env_id, params, cases, state_dtype)
    ref = gymnasium_steps(env_id, params, cases, state_dtype)
    tol = twin.float32
    # Within one float32 step's rounding of gymnasium's (float64 or float32) arithmetic...
    assert np.abs(ours.position - ref.position).max() <= tol.state
    assert np.abs(ours.velocity - ref.velocity).max() <= tol.state
    assert np.abs(ours.obs.astype(np.float64) - ref.obs).max() <= tol.obs
    # ...and `terminated` is gymnasium's except within a float32 ulp of a threshold.
    knife = twin.float32_knife_edges({"position": ref.position, "velocity": ref.velocity}, params)
    same = ours.terminated == ref.terminated
    assert np.all(same | knife)
    assert np.abs(ours.reward - ref.reward)[same].max() <= tol.reward
    return knife


@pytest.mark.parametrize("env_id, state_dtype", STATE_KINDS, ids=KIND_IDS)
def test_float32_injected_steps_match_gymnasium(env_id, state_dtype):
    if X64:
        pytest.skip("float32 parity runs in the default (float32) mode")
    params = ENVS[env_id]().default_params
    twin = TWINS[env_id]
    random = _stored(twin.random_cases(np.random.default_rng(1), NUM_RANDOM, params), state_dtype)
    knife = _float32_mode_check(env_id, state_dtype, random)
    assert knife.mean() < 0.1  # the exemption is an exception
    _float32_mode_check(
        env_id, state_dtype, _stored(_hard_cases(env_id, params, state_dtype), state_dtype)
    )


# --- whole episodes -------------------------------------------------------------------------


def _random_episodes(env_id, seeds):
    return [gymnasium_episode(env_id, s, random_policy(env_id, s)) for s in seeds]


@pytest.mark.parametrize("env_id", IDS)
def test_random_episodes_truncate_on_gymnasiums_step(env_id):
    limit = ENVS[env_id]().default_params.max_episode_steps
    for ref in _random_episodes(env_id, range(3)):
        assert len(ref.reward) == limit and ref.truncated[-1] and not ref.terminated.any()
        ours = jaxppo_episode(env_id, ref)
        _assert_same_ending(ours, ref)
        tol = TWINS[env_id].x64 if X64 else TWINS[env_id].float32
        assert np.abs(ours.position - ref.position).max() <= tol.episode_state
        assert np.abs(ours.velocity - ref.velocity).max() <= tol.episode_state
        assert np.abs(ours.reward - ref.reward).max() <= tol.episode_reward


PUMPING = [(DISCRETE, 1.0), (CONTINUOUS, 1.0), (CONTINUOUS, 1.5), (CONTINUOUS, 0.6)]


@pytest.mark.parametrize("env_id, force", PUMPING)
def test_pumping_controller_terminates_on_gymnasiums_step(env_id, force):
    for seed in range(3):
        ref = gymnasium_episode(env_id, seed, pumping_policy(env_id, force))
        assert ref.terminated[-1] and not ref.truncated.any()  # it reaches the goal
        ours = jaxppo_episode(env_id, ref)
        _assert_same_ending(ours, ref)
        tol = TWINS[env_id].x64 if X64 else TWINS[env_id].float32
        assert np.abs(ours.position - ref.position).max() <= tol.episode_state
        assert np.abs(ours.reward - ref.reward).max() <= tol.episode_reward
        if X64:
            np.testing.assert_array_equal(ours.obs, ref.obs)


@pytest.mark.x64
@pytest.mark.parametrize("env_id", IDS)
def test_x64_episodes_are_bit_identical(env_id):
    episodes = _random_episodes(env_id, range(3, 8))
    episodes += [gymnasium_episode(env_id, s, pumping_policy(env_id, 1.2)) for s in range(3, 8)]
    for ref in episodes:
        ours = jaxppo_episode(env_id, ref)
        _assert_same_ending(ours, ref)
        for name in ("position", "velocity", "reward", "obs"):
            np.testing.assert_array_equal(getattr(ours, name), getattr(ref, name), err_msg=name)


def test_twin_tolerances_and_exactness():
    for twin in TWINS.values():
        assert twin.x64.state == twin.x64.obs == twin.x64.reward == 0.0
        assert twin.exactness == ""
        assert twin.fields == ("position", "velocity")
        assert twin.make_kwargs == ("goal_velocity",)
    assert len(CONTINUOUS_ACTIONS) >= 10


@pytest.mark.parametrize("params_cls", [MountainCarParams, MountainCarContinuousParams])
def test_params_are_pytrees(params_cls):
    leaves = jax.tree_util.tree_leaves(params_cls())
    assert len(leaves) == len([f for f in params_cls.__dataclass_fields__])
