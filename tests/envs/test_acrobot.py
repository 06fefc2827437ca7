"""Acrobot-v1: spaces, params, kwargs, reset, jit/vmap, and parity with gymnasium's AcrobotEnv.

gymnasium is the reference. Injected single steps put a state into
`gymnasium.make(...).unwrapped` and step it; whole episodes start from gymnasium's own reset
states and replay gymnasium's actions open loop in jaxppo (random actions, which truncate at
500 steps, and an energy-pumping policy, which terminates). Under JAX_ENABLE_X64=1
(`-m x64`) everything is asserted bit-identical; without it, within float32 rounding.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.envs.classic_control import acrobot as gym_acrobot
from scipy import stats

from jaxppo.envs import acrobot
from jaxppo.envs.acrobot import Acrobot, AcrobotParams, AcrobotState
from jaxppo.envs.spaces import float_dtype
from jaxppo.reference import bridge
from jaxppo.reference.twins.acrobot import AcrobotTwin
from jaxppo.reference.twins.base import Cases, concat_cases
from tests.helpers import Steps, as_steps, batched_reset, state_batch, stored_cases

TWIN = AcrobotTwin()
FIELDS = TWIN.fields
# Random cases stepped through gymnasium in Python: 12,000 in the x64 tier, where every
# bit is compared; the float32 default suite checks its tolerances on 3,000 of them (and on
# every hard case).
NUM_RANDOM = 12_000 if bool(jax.config.jax_enable_x64) else 3_000
X64 = bool(jax.config.jax_enable_x64)
ANGLES = (0, 1)  # indices of θ1, θ2 in a state row: compared modulo 2π in float32


@pytest.fixture(scope="module")
def env():
    return Acrobot()


# --- the side-by-side helpers -----------------------------------------------------------------


_stored = stored_cases


def _state_batch(states: dict[str, np.ndarray], time=None) -> AcrobotState:
    return state_batch(AcrobotState, FIELDS, states, time)


def gymnasium_steps(cases: Cases) -> Steps:
    return as_steps(bridge.gymnasium_steps(TWIN, cases, gymnasium.make("Acrobot-v1")), FIELDS)


def jaxppo_steps(cases: Cases, params: AcrobotParams | None = None) -> Steps:
    out = bridge.jaxppo_steps(Acrobot(), params or AcrobotParams(), cases, FIELDS)
    return as_steps(out, FIELDS)


def state_gap(ours: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """`|ours - ref|` per field, the angles modulo 2π (a float32 step within an ulp of ±π
    may wrap to the other end)."""
    gap = np.abs(ours - ref)
    for i in ANGLES:
        gap[..., i] = np.minimum(gap[..., i], np.abs(2 * np.pi - gap[..., i]))
    return gap


def _height(state: np.ndarray) -> np.ndarray:
    """gymnasium's termination test's left side, `-cos θ1 - cos(θ2 + θ1)`."""
    return -np.cos(state[:, 0]) - np.cos(state[:, 1] + state[:, 0])


@functools.cache
def _random_cases(n: int = NUM_RANDOM, seed: int = 0) -> Cases:
    return TWIN.random_cases(np.random.default_rng(seed), n, AcrobotParams())


@functools.cache
def _hard_cases() -> Cases:
    return TWIN.hard_cases(AcrobotParams())


@functools.cache
def _both(which: str) -> tuple[Cases, Steps, Steps]:
    cases = _stored(_random_cases() if which == "random" else _hard_cases())
    return cases, jaxppo_steps(cases), gymnasium_steps(cases)


# --- constants, spaces, kwargs ------------------------------------------------------------------


def test_default_params_are_gymnasium_constants(env):
    ref = gym_acrobot.AcrobotEnv
    p = env.default_params
    assert p.dt == ref.dt
    assert (p.link_length_1, p.link_mass_1, p.link_mass_2) == (
        ref.LINK_LENGTH_1,
        ref.LINK_MASS_1,
        ref.LINK_MASS_2,
    )
    assert (p.link_com_pos_1, p.link_com_pos_2, p.link_moi) == (
        ref.LINK_COM_POS_1,
        ref.LINK_COM_POS_2,
        ref.LINK_MOI,
    )
    assert (p.max_vel_1, p.max_vel_2) == (ref.MAX_VEL_1, ref.MAX_VEL_2)
    assert p.g == 9.8  # a local constant of gymnasium's `_dsdt`
    assert list(acrobot.AVAIL_TORQUE) == ref.AVAIL_TORQUE
    # What the step reproduces: no torque noise (so no randomness), the book's dynamics.
    assert ref.torque_noise_max == 0.0 and ref.book_or_nips == "book"
    assert Acrobot.deterministic_step is True
    spec = gymnasium.spec("Acrobot-v1")
    assert p.max_episode_steps == spec.max_episode_steps == 500
    assert env.reward_threshold == spec.reward_threshold == -100.0
    assert (p.reset_low, p.reset_high) == (-0.1, 0.1)
    assert jax.tree_util.tree_leaves(p)  # a pytree: vmappable


def test_env_is_static_and_hashable(env):
    assert hash(env) == hash(Acrobot()) and env == Acrobot()
    assert hash(Acrobot.from_kwargs(max_episode_steps=100)) == hash(
        Acrobot(overrides=(("max_episode_steps", 100),))
    )
    assert Acrobot.from_kwargs(max_episode_steps=500) == env  # the default is dropped
    assert Acrobot.from_kwargs(max_episode_steps=100) != env


def test_kwargs_accepted_and_max_episode_steps_applied():
    env = Acrobot.from_kwargs(max_episode_steps=3)
    assert env.default_params.max_episode_steps == 3
    assert isinstance(env.default_params.max_episode_steps, int)
    _, state = env.reset(jax.random.key(0), env.default_params)
    step = jax.jit(env.step)
    truncated = []
    for _ in range(4):
        _, state, _, _, trunc, _ = step(None, state, jnp.asarray(1), env.default_params)
        truncated.append(bool(trunc))
    assert truncated == [False, False, True, True]  # never resets: stays truncated


@pytest.mark.parametrize("name", ["dt", "render_mode", "book_or_nips", "gravity"])
def test_unknown_kwargs_are_refused_in_one_line(name):
    with pytest.raises(ValueError) as e:
        Acrobot.from_kwargs(**{name: 0.05})
    message = str(e.value)
    assert "\n" not in message
    assert "Acrobot-v1" in message and repr(name) in message and "max_episode_steps" in message


@pytest.mark.parametrize("value", [0, -5, 2.5, True, "500"])
def test_bad_max_episode_steps_is_refused(value):
    with pytest.raises(ValueError, match="Acrobot-v1: max_episode_steps must be a positive"):
        Acrobot.from_kwargs(max_episode_steps=value)


# --- reset -------------------------------------------------------------------------------------


def test_reset_bounds_and_dtypes(env):
    obs, state = batched_reset(env, env.default_params, 10_000)
    assert obs.shape == (10_000, 6) and obs.dtype == jnp.float32
    values = np.stack([np.asarray(getattr(state, f)) for f in FIELDS])
    assert all(getattr(state, f).dtype == float_dtype() for f in FIELDS)
    assert state.time.dtype == jnp.int32 and np.all(state.time == 0)
    assert np.all(np.abs(values) <= np.float32(0.1)) and np.abs(values).max() > 0.0999
    # gymnasium stores its reset state as float32: so does jaxppo (in either precision).
    np.testing.assert_array_equal(values, values.astype(np.float32).astype(values.dtype))
    assert all(env.observation_space.contains(o) for o in np.asarray(obs[:200]))
    np.testing.assert_array_equal(obs, jax.vmap(env.observe)(state))


def test_reset_is_gymnasiums_distribution_ks(env):
    _, state = batched_reset(env, env.default_params, 20_000, seed=1)
    dist = TWIN.reset_distribution(env.default_params)
    for f in FIELDS:
        result = stats.kstest(np.asarray(getattr(state, f), np.float64), dist[f].cdf)
        assert result.pvalue > 1e-3, (f, result)
    # gymnasium's own resets pass the same test, and a wrong distribution does not.
    ref = gymnasium.make("Acrobot-v1")
    draws = np.array([ref.reset(seed=s) and ref.unwrapped.state for s in range(2_000)])
    for i, f in enumerate(FIELDS):
        assert stats.kstest(draws[:, i], dist[f].cdf).pvalue > 1e-3, f
    wrong = stats.kstest(np.asarray(state.theta1), stats.uniform(-0.11, 0.22).cdf)
    assert wrong.pvalue < 1e-6


def test_reset_observation_is_gymnasiums_to_a_float32_ulp(env):
    # gymnasium's reset observation takes numpy's float32 sin/cos of its float32 state;
    # `observe` rounds the float64 ones (what every later observation is, on both sides).
    ref = gymnasium.make("Acrobot-v1")
    theirs, states = [], []
    for seed in range(3_000):
        obs, _ = ref.reset(seed=seed)
        theirs.append(obs)
        states.append(np.asarray(ref.unwrapped.state, np.float64))
    theirs, states = np.array(theirs), np.array(states)
    batch = _state_batch({f: states[:, i] for i, f in enumerate(FIELDS)})
    ours = np.asarray(jax.vmap(env.observe)(batch))
    ulps = np.abs(ours - theirs) / np.spacing(np.abs(theirs))
    assert ulps.max() <= 1.0
    rate = np.mean(np.any(ours != theirs, axis=1))
    print(f"reset observations differing by one float32 ulp: {rate:.2%}")
    assert rate < (0.01 if X64 else 0.03)


def test_reset_custom_bounds_and_keys(env):
    params = AcrobotParams(reset_low=0.2, reset_high=0.3)
    _, state = batched_reset(env, params, 4_000)
    for f in FIELDS:
        v = np.asarray(getattr(state, f))
        assert v.min() >= np.float32(0.2) and v.max() <= np.float32(0.3) and v.max() > 0.299
    _, a = env.reset(jax.random.key(0), env.default_params)
    _, b = env.reset(jax.random.key(1), env.default_params)
    _, c = env.reset(jax.random.key(0), env.default_params)
    assert float(a.theta1) != float(b.theta1) and float(a.theta1) == float(c.theta1)


# --- jit, vmap, the step's interface ---------------------------------------------------------


def _some_states(n, seed=0):
    cases = _stored(TWIN.random_cases(np.random.default_rng(seed), n, AcrobotParams()))
    time = np.random.default_rng(seed).integers(0, 500, n).astype(np.int32)
    return _state_batch(cases.states, time), jnp.asarray(cases.actions)


def test_jit_equals_eager(env):
    states, actions = _some_states(12)
    params, key = env.default_params, jax.random.key(0)
    step = jax.jit(env.step)
    for i in range(12):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        eager = env.step(key, state, actions[i], params)
        jitted = step(key, state, actions[i], params)
        for a, b in zip(
            jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(jitted), strict=True
        ):
            if X64:  # op-by-op or fused, the same IEEE operations
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            else:  # float32 keeps XLA's FMAs under jit
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)


def test_vmap_equals_python_loop(env):
    states, actions = _some_states(32, seed=3)
    params, key = env.default_params, jax.random.key(0)
    batched = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))(key, states, actions, params)
    step = jax.jit(env.step)
    for i in range(32):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        single = step(key, state, actions[i], params)
        for a, b in zip(
            jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batched), strict=True
        ):
            if X64:  # every product rounded: scalar and vector code agree bit for bit
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])
            else:  # float32 keeps XLA's FMAs, contracted differently in vector code
                np.testing.assert_allclose(np.asarray(a), np.asarray(b)[i], rtol=1e-5, atol=1e-5)


def test_step_outputs_and_action_dtypes(env):
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    outs = [env.step(None, state, jnp.asarray(1, dtype), params) for dtype in (jnp.int32, int)]
    for a, b in zip(
        jax.tree_util.tree_leaves(outs[0]), jax.tree_util.tree_leaves(outs[1]), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    obs, nxt, reward, terminated, truncated, info = outs[0]
    assert obs.shape == (6,) and obs.dtype == jnp.float32
    assert reward.shape == () and reward.dtype == float_dtype() and float(reward) == -1.0
    assert terminated.dtype == truncated.dtype == jnp.bool_ and info == {}
    assert int(nxt.time) == 1 and nxt.theta1.dtype == float_dtype()
    # The three actions are three different torques.
    thetas = {float(env.step(None, state, jnp.asarray(a), params)[1].dtheta2) for a in range(3)}
    assert len(thetas) == 3


def test_terminated_and_truncated_together(env):
    params = env.default_params
    dtype = float_dtype()
    # Just below the bar, rising: the next state is above it.
    state = AcrobotState(*(jnp.asarray(v, dtype) for v in (2.2, 0.5, 0.0, 1.0)), time=499)
    _, nxt, reward, terminated, truncated, _ = env.step(None, state, jnp.asarray(1), params)
    assert bool(terminated) and bool(truncated) and float(reward) == 0.0
    assert bool(Acrobot.terminal(nxt))


def test_wrap_and_clip_leave_the_state_in_bounds(env):
    states, actions = _some_states(2_000, seed=5)
    _, nxt, *_ = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))(
        None, states, actions, env.default_params
    )
    pi = np.float32(np.pi) if not X64 else np.pi
    assert np.all(np.abs(np.asarray(nxt.theta1)) <= pi)
    assert np.all(np.abs(np.asarray(nxt.theta2)) <= pi)
    assert np.all(np.abs(np.asarray(nxt.dtheta1)) <= np.float32(4 * np.pi))
    assert np.all(np.abs(np.asarray(nxt.dtheta2)) <= np.float32(9 * np.pi))
    assert np.any(np.abs(np.asarray(nxt.dtheta2)) == np.asarray(9 * np.pi, float_dtype()))


def test_wrap_beyond_its_loop_bound_still_wraps():
    # gymnasium would loop ~16,000 times (forever at inf); jaxppo stops its loop at
    # WRAP_MAX_ITERATIONS and finishes with a remainder: in range, the same angle mod 2π.
    dtype = float_dtype()
    x = jnp.asarray([1e5, -1e5, 123456.789, np.nan], dtype)
    pi = jnp.asarray(np.pi, dtype)
    out = np.asarray(jax.jit(acrobot.wrap)(x, -pi, pi))
    assert np.all(np.abs(out[:3]) <= float(pi)) and np.isnan(out[3])
    if X64:  # (in float32, 1,000 roundings of 2π at |x| ~ 1e5 lose the angle altogether)
        turns = (np.asarray(x[:3], np.float64) - out[:3]) / (2 * np.pi)
        np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)


# --- hard cases: what they cover -------------------------------------------------------------


def test_hard_cases_cover_the_thresholds():
    s, actions = _hard_cases()
    assert set(actions.tolist()) == {0, 1, 2}
    for field, bound in (("dtheta1", 4 * np.pi), ("dtheta2", 9 * np.pi)):
        for sign in (1, -1):
            edge = sign * bound
            assert np.any(s[field] == edge)
            assert np.any(s[field] == np.nextafter(edge, 0.0))
            assert np.any(s[field] == np.nextafter(edge, sign * np.inf))
    for edge in (np.pi, -np.pi):
        assert np.any(s["theta1"] == edge) and np.any(s["theta2"] == np.nextafter(edge, 0))
    assert np.any(np.abs(s["theta1"]) > 5e3)  # `wrap`'s loop runs ~950 times
    if X64:
        # The bisected pairs reach the thresholds from both sides in gymnasium's step.
        cases, _, ref = _both("hard")
        for a in range(3):
            mine = cases.actions == a
            assert ref.terminated[mine].any() and not ref.terminated[mine].all()
            near = np.abs(_height(ref.state[mine]) - 1.0)
            assert np.sort(near)[:4].max() < 1e-14
        # Next velocities clipped, and unclipped a few ulps inside the clip (adjacent starts
        # land ~10 ulps apart: the step moves θ̇ faster than its input).
        for i, bound in ((2, 4 * np.pi), (3, 9 * np.pi)):
            for sign in (1, -1):
                assert np.any(ref.state[:, i] == sign * bound)
                inside = sign * ref.state[:, i]
                inside = inside[inside < bound]
                assert (bound - inside).min() <= 16 * np.spacing(bound)
        # Next angles a float inside ±π (unwrapped) and just inside -π (wrapped over).
        for i in ANGLES:
            assert np.any(np.abs(ref.state[:, i] - np.pi) <= np.spacing(np.pi))
            assert np.any(np.abs(ref.state[:, i] + np.pi) <= 2 * np.spacing(np.pi))


# --- injected single steps against gymnasium ---------------------------------------------------


@pytest.mark.x64
@pytest.mark.parametrize("which", ["random", "hard"])
def test_x64_step_is_bit_identical(which):
    assert X64
    cases, ours, ref = _both(which)
    assert cases.size >= (10_000 if which == "random" else 2_000)
    np.testing.assert_array_equal(ours.state, ref.state)
    np.testing.assert_array_equal(ours.obs, ref.obs)
    np.testing.assert_array_equal(ours.reward, ref.reward)
    np.testing.assert_array_equal(ours.terminated, ref.terminated)
    assert ours.obs.dtype == np.float32
    assert ref.terminated.any() and not ref.terminated.all()
    # The same with the params closed over by jit (XLA folds them as constants).
    env = Acrobot()
    closed = jax.jit(jax.vmap(lambda s, a: env.step(None, s, a, AcrobotParams())))
    obs, nxt, reward, terminated, *_ = closed(
        _state_batch(cases.states), jnp.asarray(cases.actions)
    )
    np.testing.assert_array_equal(np.stack([getattr(nxt, f) for f in FIELDS], -1), ref.state)
    np.testing.assert_array_equal(obs, ref.obs)
    np.testing.assert_array_equal(terminated, ref.terminated)


# gymnasium keeps its physics as class attributes (`env.unwrapped.dt = 0.05`), not make
# kwargs; every constant but `_dsdt`'s local g can be set, so other physics is compared too.
# None of these products is exact (with the defaults several are: m2 = 1.0, lc2 = 0.5).
OTHER_PHYSICS = {
    "dt": ("dt", 0.15),
    "link_length_1": ("LINK_LENGTH_1", 1.3),
    "link_mass_1": ("LINK_MASS_1", 0.7),
    "link_mass_2": ("LINK_MASS_2", 1.1),
    "link_com_pos_1": ("LINK_COM_POS_1", 0.45),
    "link_com_pos_2": ("LINK_COM_POS_2", 0.55),
    "link_moi": ("LINK_MOI", 0.9),
    "max_vel_1": ("MAX_VEL_1", 11.0),
    "max_vel_2": ("MAX_VEL_2", 25.0),
}


@pytest.mark.x64
def test_x64_other_physics_is_bit_identical():
    params = AcrobotParams(**{k: v for k, (_, v) in OTHER_PHYSICS.items()})
    cases = concat_cases(
        TWIN.random_cases(np.random.default_rng(11), 6_000, params), TWIN.hard_cases(params)
    )
    base = gymnasium.make("Acrobot-v1").unwrapped
    for name, value in OTHER_PHYSICS.values():
        setattr(base, name, value)
    base.reset(seed=0)
    ref_state, ref_term = [], []
    for i in range(cases.size):
        TWIN.inject(base, {f: cases.states[f][i] for f in FIELDS})
        _, _, terminated, _, _ = base.step(cases.actions[i])
        ref_state.append(np.asarray(base.state, np.float64))
        ref_term.append(terminated)
    ours = jaxppo_steps(cases, params)
    np.testing.assert_array_equal(ours.state, np.array(ref_state))
    np.testing.assert_array_equal(ours.terminated, np.array(ref_term))
    # The physics did change (the same cases under the defaults give another state).
    assert np.any(jaxppo_steps(cases).state != ours.state)
    # Params closed over by jit (constants XLA folds, as a trainer's `env.default_params`)
    # give the same bits as params passed in.
    env = Acrobot()
    closed = jax.jit(jax.vmap(lambda s, a: env.step(None, s, a, params)[1]))
    nxt = closed(_state_batch(cases.states), jnp.asarray(cases.actions))
    np.testing.assert_array_equal(
        np.stack([np.asarray(getattr(nxt, f)) for f in FIELDS], axis=-1), ours.state
    )


@pytest.mark.x64
def test_x64_observe_matches_the_twin():
    cases, ours, ref = _both("hard")
    base = gymnasium.make("Acrobot-v1").unwrapped
    base.reset(seed=0)
    observe = jax.jit(jax.vmap(Acrobot().observe))
    obs = np.asarray(observe(_state_batch(cases.states)))
    for i in range(0, cases.size, 7):
        TWIN.inject(base, {f: cases.states[f][i] for f in FIELDS})
        np.testing.assert_array_equal(obs[i], TWIN.observe(base))
        np.testing.assert_array_equal(obs[i], base._get_ob())


@pytest.mark.x64
def test_x64_squares_are_libm_pow():
    # gymnasium squares numpy float64 scalars (`dtheta2**2`): libm's pow, not correctly
    # rounded in near-ties. `pow2` must be that pow under jit and vmap, eager, and with a
    # constant exponent nowhere in sight of LLVM.
    x = np.random.default_rng(0).uniform(-60, 60, 100_000)
    ref = np.array([np.float64(v) ** 2 for v in x])
    assert np.sum(x * x != ref) > 20  # the product differs: this test can fail
    xs = jnp.asarray(x)
    np.testing.assert_array_equal(np.asarray(jax.jit(acrobot.pow2)(xs)), ref)
    np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(acrobot.pow2))(xs)), ref)
    np.testing.assert_array_equal(np.asarray(acrobot.pow2(xs[:2_000])), ref[:2_000])
    special = np.array([np.inf, -np.inf, np.nan, 0.0, -0.0, 1e200, 1e-200])
    with np.errstate(over="ignore"):
        expected = np.array([np.float64(v) ** 2 for v in special])
    np.testing.assert_array_equal(np.asarray(jax.jit(acrobot.pow2)(jnp.asarray(special))), expected)


@pytest.mark.x64
def test_x64_wrap_is_gymnasiums_loop():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            rng.uniform(-40, 40, 20_000),
            rng.uniform(-6_000, 6_000, 500),
            np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 2 * np.pi, 0.0, -0.0]),
            np.nextafter(np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi]), np.inf),
            np.nextafter(np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi]), -np.inf),
        ]
    )
    ref = np.array([gym_acrobot.wrap(np.float64(v), -np.pi, np.pi) for v in x])
    pi = jnp.asarray(np.pi)
    ours = np.asarray(jax.jit(jax.vmap(acrobot.wrap, in_axes=(0, None, None)))(x, -pi, pi))
    np.testing.assert_array_equal(ours, ref)
    # A remainder is not the same in floating point (so the loop is needed).
    remainder = np.remainder(x + np.pi, 2 * np.pi) - np.pi
    assert np.sum(remainder != ref) > 100


@pytest.mark.parametrize("which", ["random", "hard"])
def test_step_is_within_the_twins_tolerances(which):
    """In either precision, with the twin's tolerances (x64's are 0.0: bit-identical)."""
    tol = TWIN.x64 if X64 else TWIN.float32
    cases, ours, ref = _both(which)
    scale = np.ones(cases.size) if X64 else TWIN.float32_scale(cases)
    knife = np.zeros(cases.size, bool)
    if not X64:
        knife = TWIN.float32_knife_edges(
            {f: ref.state[:, i] for i, f in enumerate(FIELDS)}, AcrobotParams()
        )
    gap = state_gap(ours.state, ref.state)
    raw = np.abs(ours.state - ref.state)
    assert np.all(gap.max(axis=1) <= tol.state * scale), gap.max(axis=0)
    # Off the knife edges the angles agree without the modulo.
    assert np.all(raw[~knife].max(axis=1) <= tol.state * scale[~knife]), raw[~knife].max(axis=0)
    obs_gap = np.abs(ours.obs.astype(np.float64) - ref.obs).max(axis=1)
    assert np.all(obs_gap <= tol.obs * scale), obs_gap.max()
    # `terminated` and the reward may differ only on a knife edge (every bisected crossing
    # of the hard cases is one, within 1e-14 of the bar).
    differ = ours.terminated != ref.terminated
    assert not np.any(differ & ~knife)
    np.testing.assert_array_equal(ours.reward[~differ], ref.reward[~differ])
    assert np.all(np.abs(ours.reward - ref.reward) <= tol.reward + differ)
    if which == "random":
        assert knife.sum() <= cases.size // 1000 and differ.sum() == 0


# --- whole episodes -----------------------------------------------------------------------------


class Episode(NamedTuple):
    states: np.ndarray  # [T, 4]
    obs: np.ndarray  # [T, 6]
    reward: np.ndarray  # [T]
    terminated: np.ndarray  # [T]
    truncated: np.ndarray  # [T]


def _pump(state) -> int:
    """Energy pumping: torque along the second joint's velocity (terminates in ~65-125)."""
    return 2 if state[3] > 0 else 0


def gymnasium_episode(seed: int, policy=None) -> tuple[np.ndarray, np.ndarray, Episode]:
    """gymnasium's own episode (TimeLimit included) from `reset(seed=seed)`: its float32 start
    state, the actions taken (random, or `policy(state)`), and the trace."""
    env = gymnasium.make("Acrobot-v1")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    start = np.asarray(env.unwrapped.state, np.float64).copy()
    actions, rows = [], []
    while True:
        state = env.unwrapped.state
        action = env.action_space.sample() if policy is None else policy(state)
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(action)
        rows.append(
            (np.asarray(env.unwrapped.state, np.float64), obs, reward, terminated, truncated)
        )
        if terminated or truncated:
            break
    trace = Episode(*(np.array(c) for c in zip(*rows, strict=True)))
    return start, np.array(actions, np.int64), trace


@functools.cache
def _jaxppo_replay():
    env = Acrobot()

    def run(state, actions):
        def body(state, action):
            obs, state, reward, terminated, truncated, _ = env.step(
                None, state, action, env.default_params
            )
            values = jnp.stack([getattr(state, f) for f in FIELDS])
            return state, (values, obs, reward, terminated, truncated)

        return jax.lax.scan(body, state, actions)[1]

    return jax.jit(run)


def jaxppo_episode(start: np.ndarray, actions: np.ndarray) -> Episode:
    """The same actions, open loop, through jaxppo's env (padded to 520 steps; cut at the
    first terminated or truncated step, where gymnasium stops)."""
    dtype = float_dtype()
    state = AcrobotState(*(jnp.asarray(v, dtype) for v in start), time=jnp.zeros((), jnp.int32))
    padded = np.concatenate([actions, np.ones(520 - len(actions), np.int64)])
    values, obs, reward, terminated, truncated = (
        np.asarray(x) for x in _jaxppo_replay()(state, jnp.asarray(padded))
    )
    ends = np.flatnonzero(terminated | truncated)
    n = int(ends[0]) + 1 if ends.size else len(padded)
    return Episode(
        values[:n].astype(np.float64),
        obs[:n],
        reward[:n].astype(np.float64),
        terminated[:n],
        truncated[:n],
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_action_episode_truncates_as_gymnasium(seed):
    start, actions, ref = gymnasium_episode(seed)
    ours = jaxppo_episode(start, actions)
    assert len(ref.reward) == 500 and ref.truncated[-1] and not ref.terminated.any()
    assert len(ours.reward) == 500
    np.testing.assert_array_equal(ours.truncated, ref.truncated)
    np.testing.assert_array_equal(ours.terminated, ref.terminated)
    np.testing.assert_array_equal(ours.reward, ref.reward)
    if X64:
        np.testing.assert_array_equal(ours.states, ref.states)
        np.testing.assert_array_equal(ours.obs, ref.obs)
    else:  # chaotic: float32 decorrelates over 500 steps, but stays in the same bounds
        assert state_gap(ours.states, ref.states).max() <= TWIN.float32.episode_state
        assert state_gap(ours.states[:20], ref.states[:20]).max() <= 1e-4


@functools.cache
def _jaxppo_pumping():
    """The energy-pumping policy closed loop in jaxppo (520 steps, never reset)."""
    env = Acrobot()

    def run(state):
        def body(state, _):
            action = jnp.where(state.dtheta2 > 0, 2, 0)  # `_pump`, traced
            _, state, reward, terminated, truncated, _ = env.step(
                None, state, action, env.default_params
            )
            return state, (reward, terminated, truncated)

        return jax.lax.scan(body, state, None, length=520)[1]

    return jax.jit(run)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pumping_episode_terminates_as_gymnasium(seed):
    start, actions, ref = gymnasium_episode(seed, policy=_pump)
    assert ref.terminated[-1] and not ref.truncated.any() and len(ref.reward) < 200
    ours = jaxppo_episode(start, actions)  # gymnasium's actions, open loop
    if X64:
        assert len(ours.reward) == len(ref.reward)
        np.testing.assert_array_equal(ours.terminated, ref.terminated)
        np.testing.assert_array_equal(ours.truncated, ref.truncated)
        np.testing.assert_array_equal(ours.reward, ref.reward)
        np.testing.assert_array_equal(ours.states, ref.states)
        np.testing.assert_array_equal(ours.obs, ref.obs)
    else:  # float32 leaves gymnasium's trajectory slowly (chaos), then its actions mean nothing
        assert state_gap(ours.states[:20], ref.states[:20]).max() <= 1e-4

    # The policy closed loop in jaxppo: the same termination step as gymnasium's (x64); in
    # float32 it terminates too, on the same step for 94 of 100 seeds, at most 36 apart.
    dtype = float_dtype()
    state = AcrobotState(*(jnp.asarray(v, dtype) for v in start), time=jnp.zeros((), jnp.int32))
    reward, terminated, truncated = (np.asarray(x) for x in _jaxppo_pumping()(state))
    end = int(np.flatnonzero(terminated | truncated)[0]) + 1
    assert terminated[end - 1] and not truncated[:end].any()
    assert reward[end - 1] == 0.0 and np.all(reward[: end - 1] == -1.0)
    if X64:
        assert end == len(ref.reward)
    else:
        assert abs(end - len(ref.reward)) <= 40
