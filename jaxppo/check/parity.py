"""Numbers behind `jaxppo check`: dynamics parity, reset distribution, evaluation parity.

Each function returns a `Section` with a PASS/FAIL verdict and the figures behind it.
`python -m jaxppo.check.parity RUN_DIR` prints the x64 dynamics (and, given a run, x64 evaluation)
sections as JSON; `jaxppo check` runs it under `JAX_ENABLE_X64=1` in a subprocess.

`env_kwargs` (a mapping or (name, value) pairs, as `Config.env_kwargs`) sets the environment's
parameters on both sides: jaxppo's `envs.make(env_id, **env_kwargs)` and gymnasium's twin from
`reference.gym_env` (a `ConfigError` when gymnasium cannot express them). Every section takes
`env_id` (default Pendulum-v1) and asks only the env's `Twin` what to test and how closely.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import numpy as np
from scipy import stats

from jaxppo import envs
from jaxppo.analysis.evaluate import evaluate_jax
from jaxppo.check.stats import welch
from jaxppo.ppo.acting import ActFn
from jaxppo.reference import bridge, gym_env
from jaxppo.reference.evaluate import evaluate_gymnasium
from jaxppo.reference.twins import concat_cases

DEFAULT_ENV_ID = "Pendulum-v1"


@dataclasses.dataclass
class Section:
    title: str
    passed: bool
    figures: dict  # name -> number or short text
    notes: str = ""
    data: dict = dataclasses.field(default_factory=dict, repr=False)  # arrays for plots

    def line(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'}  {self.title}"

    def markdown(self) -> list[str]:
        """The section as report lines: its verdict as a heading, its figures, the criterion."""
        lines = [f"## {self.line()}", ""]
        lines += [
            f"- {k}: {v:.6g}" if isinstance(v, float) else f"- {k}: {v}"
            for k, v in self.figures.items()
        ]
        if self.notes:
            lines += ["", f"Criterion: {self.notes}"]
        lines.append("")
        return lines


def _x64() -> bool:
    return bool(jax.config.jax_enable_x64)


def _items(env_kwargs) -> list[tuple[str, Any]]:
    return list(env_kwargs.items() if isinstance(env_kwargs, Mapping) else env_kwargs)


def _jax_env(env_id: str, env_kwargs) -> envs.Environment:
    """jaxppo's env with `env_kwargs`, after checking that gymnasium's twin can express them."""
    gym_env.gymnasium_kwargs(env_id, env_kwargs)  # ConfigError: no twin, unknown, inexpressible
    return envs.make(env_id, **dict(_items(env_kwargs)))


def describe_env_kwargs(env_kwargs) -> str:
    """`"g=9.81, max_episode_steps=300"`, or `"gymnasium's defaults"`."""
    return ", ".join(f"{k}={v}" for k, v in _items(env_kwargs)) or "gymnasium's defaults"


# --- 1. dynamics ---------------------------------------------------------------------------


class ToleranceFailures(NamedTuple):
    """Per injected case `[N]`: where one step is further from gymnasium's than the twin's
    tolerances allow (state, obs, reward; `ends`: a `terminated` that differs), the cases at
    float32 knife edges (not compared), the reward gap off them, and the factor on the
    tolerances (inf at a knife edge)."""

    state: np.ndarray
    obs: np.ndarray
    reward: np.ndarray
    ends: np.ndarray
    knife_edges: np.ndarray
    reward_gap: np.ndarray
    scale: np.ndarray


def tolerance_failures(
    twin, cases, params, ours: bridge.StepOutputs, ref: bridge.StepOutputs, x64: bool
) -> ToleranceFailures:
    """The twin's tolerances (x64's, or float32's scaled where a state's own float32 spacing
    is coarser) applied to one step of each case, `ours` against gymnasium's `ref`."""
    tol = twin.x64 if x64 else twin.float32
    scale = np.ones(cases.size) if x64 else twin.float32_scale(cases)
    # In float32 a threshold itself rounds (float32(2.4) > 2.4, an angle on ±π wraps either
    # way): the twin's knife edges are counted, not compared.
    edges = np.zeros(cases.size, bool) if x64 else twin.float32_knife_edges(ref.state, params)
    scale = np.where(edges, np.inf, scale)
    state = np.zeros(cases.size, bool)
    for f in twin.fields:
        state |= np.abs(ours.state[f] - ref.state[f]) > tol.state * scale
    obs_gap = np.abs(ours.obs.astype(np.float64) - ref.obs).max(axis=-1)
    reward_gap = np.where(edges, 0.0, np.abs(ours.reward - ref.reward))
    return ToleranceFailures(
        state=state,
        obs=obs_gap > tol.obs * scale,
        reward=reward_gap > twin.reward_tolerance(cases, x64),
        ends=(ours.terminated != ref.terminated) & ~edges,
        knife_edges=edges,
        reward_gap=reward_gap,
        scale=scale,
    )


class _Episodes(NamedTuple):
    """What `dynamics` finds over its whole open-loop episodes."""

    same_ends: int  # episodes ending on gymnasium's step with its flags
    state: float  # max state error over the episodes that ended alike
    reward: float  # max reward error over them
    terminated: int  # gymnasium's episodes ended by a termination
    truncated: int  # and by the time limit alone


def _episodes(env, twin, params, reference, num_episodes: int, seed: int, x64: bool):
    """Whole open-loop episodes from the twin's starts, each side played to its own end."""
    horizon = int(params.max_episode_steps)
    rng = np.random.default_rng(seed + 1)  # the episodes' own stream
    episodes = []  # (start, actions), drawn in turn from it
    for _ in range(num_episodes):
        start = twin.episode_start(rng, params)
        if not x64:
            start = {f: float(np.float32(v)) for f, v in start.items()}
        episodes.append((start, twin.episode_actions(rng, horizon + 10, env.action_space)))
    states = bridge.episode_states(env, params, twin.fields, [start for start, _ in episodes])
    same_ends, state_error, reward_error, terminated, truncated = 0, 0.0, 0.0, 0, 0
    for (start, actions), state in zip(episodes, states, strict=True):
        g = bridge.gymnasium_episode(twin, reference, start, actions)
        j = bridge.jaxppo_episode(env, params, twin.fields, start, actions, state)
        terminated += int(g.terminated[-1])
        truncated += int(g.truncated[-1] and not g.terminated[-1])
        err = bridge.episode_errors(j, g)
        if err.termination_mismatches == 0 and len(j.reward) == len(g.reward):
            same_ends += 1
            state_error, reward_error = max(state_error, err.state), max(reward_error, err.reward)
    return _Episodes(same_ends, state_error, reward_error, terminated, truncated)


def _dynamics_criterion(twin, x64: bool) -> str:
    tol = twin.x64 if x64 else twin.float32
    if x64:
        bounds = (
            f"x64: state ≤ {tol.state:g}, obs ≤ {tol.obs:g} (0: bit-identical), reward within "
            f"the twin's bound (≤ {tol.reward:g}), terminated identical; episodes end on the same "
            f"step with the same flags, state ≤ {tol.episode_state:g}"
        )
        return bounds + (f". Not bit-exact: {twin.exactness}" if twin.exactness else "")
    return (
        f"float32: state ≤ {tol.state:g}, obs ≤ {tol.obs:g}, reward ≤ {tol.reward:g} (scaled "
        f"where a state's own float32 spacing is coarser), terminated identical, except at "
        f"the twin's float32 knife edges (counted, not compared); at least "
        f"{twin.float32_same_ends:.0%} of episodes end on gymnasium's step, drift ≤ "
        f"{tol.episode_state:g}"
    )


def dynamics(
    num_random: int = 10_000,
    num_episodes: int = 50,
    seed: int = 0,
    env_kwargs=(),
    env_id: str = DEFAULT_ENV_ID,
) -> Section:
    """Injected single steps (random and the twin's hard cases) and whole open-loop episodes
    against gymnasium, with the twin's tolerances (x64: bit-exact wherever gymnasium's numpy
    arithmetic allows, the reason stated where not). Most of its length is the section's
    figures, one a line."""
    env = _jax_env(env_id, env_kwargs)
    twin = gym_env.check_twin(env_id)
    params = env.default_params
    reference = gym_env.make_gymnasium(env_id, env_kwargs)
    rng = np.random.default_rng(seed)
    hard = twin.hard_cases(params)
    cases = concat_cases(twin.random_cases(rng, num_random, params), hard)
    x64 = _x64()
    if not x64:  # give gymnasium the float32-representable states jaxppo holds
        cases = bridge.float32_cases(cases)
    tol = twin.x64 if x64 else twin.float32
    ours = bridge.jaxppo_steps(env, params, cases, twin.fields)
    ref = bridge.gymnasium_steps(twin, cases, reference)
    errors = bridge.compare(ours, ref)
    hard_mask = np.arange(cases.size) >= cases.size - hard.size
    hard_errors = bridge.compare(ours.select(hard_mask), ref.select(hard_mask))
    failed = tolerance_failures(twin, cases, params, ours, ref, x64)
    flips = int(failed.ends.sum())
    steps_ok = not (failed.state.any() or failed.obs.any() or failed.reward.any() or flips)
    scaled = max((np.abs(ours.state[f] - ref.state[f]) / failed.scale).max() for f in twin.fields)
    episodes = _episodes(env, twin, params, reference, num_episodes, seed, x64)
    reference.close()
    needed = 1.0 if x64 else twin.float32_same_ends
    episodes_ok = episodes.same_ends >= needed * num_episodes
    episodes_ok &= episodes.state <= tol.episode_state and episodes.reward <= tol.episode_reward
    return Section(
        f"Dynamics ({'x64' if x64 else 'float32'})",
        bool(steps_ok and episodes_ok),
        {
            "env": env_id,
            "env parameters": describe_env_kwargs(env_kwargs),
            "injected steps": errors.steps,
            "of which hard cases": hard.size,
            # Scaled first: a hard case's state may be so large that its float32 spacing
            # dwarfs any tolerance in the state's own units.
            "max state error / the twin's float32 scale": float(scaled),
            "max state error (unscaled, in the state's units)": errors.state,
            "states not bit-identical": errors.state_mismatches,
            "max reward error" + ("" if x64 else " (off knife edges)"): float(
                failed.reward_gap.max()
            ),
            "max obs error": errors.obs,
            "obs not bit-identical": errors.obs_mismatches,
            "terminated differs": errors.termination_mismatches,
            "of which at float32 knife edges": errors.termination_mismatches - flips,
            "cases at float32 knife edges (not compared)": int(failed.knife_edges.sum()),
            "max state error, hard cases (unscaled)": hard_errors.state,
            "episodes": num_episodes,
            "episodes ended by termination / truncation": (
                f"{episodes.terminated} / {episodes.truncated}"
            ),
            "max episode state error (episodes ending alike)": episodes.state,
            "max episode reward error (episodes ending alike)": episodes.reward,
            "episodes ending on gymnasium's step with its flags": (
                f"{episodes.same_ends} of {num_episodes}"
            ),
        },
        _dynamics_criterion(twin, x64),
    )


# --- 2. reset distribution -----------------------------------------------------------------


def reset_distribution(
    num_resets: int = 20_000,
    seed: int = 0,
    params: Any = None,
    env_kwargs=(),
    env_id: str = DEFAULT_ENV_ID,
) -> Section:
    """jaxppo's resets (with `params`, default the env's) against gymnasium's reset law, field
    by field: a KS test for a uniform field, equality for a constant one."""
    env = _jax_env(env_id, env_kwargs)
    twin = gym_env.check_twin(env_id)
    params = params or env.default_params
    keys = jax.random.split(jax.random.key(seed), num_resets)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    figures: dict[str, Any] = {"env": env_id, "resets": num_resets}
    passed = True
    for field, law in twin.reset_distribution(env.default_params).items():
        values = np.asarray(getattr(state, field), np.float64)
        if isinstance(law, int | float):
            same = bool(np.all(values == law))
            figures[f"{field} == {law:g}"] = same
            passed &= same
            continue
        ks = stats.kstest(values, law.cdf)
        figures[f"KS {field}"] = float(ks.statistic)
        figures[f"p {field}"] = float(ks.pvalue)
        passed &= ks.pvalue > 1e-3
    return Section(
        "Reset distribution",
        bool(passed),
        figures,
        "each field: gymnasium's uniform law (KS p > 1e-3) or its constant",
    )


# --- 3. evaluation parity ------------------------------------------------------------------


class PolicyUnderTest(NamedTuple):
    """A deterministic policy as both evaluators take it."""

    act: ActFn  # act(params, stats, obs [N, O], key) -> env action [N, ...] (`make_act`)
    params: Any
    stats: Any
    memory_size: int = 0  # S > 0: `act` is recurrent (`make_recurrent_act`)

    @property
    def args(self) -> tuple:
        """The evaluators' first three arguments."""
        return self.act, self.params, self.stats

    @property
    def options(self) -> dict:
        """The evaluators' keyword arguments for this policy."""
        return {"memory_size": self.memory_size}


def evaluation_parity(
    policy: PolicyUnderTest,
    num_injected: int = 100,
    num_episodes: int = 1000,
    seed: int = 0,
    params: Any = None,
    env_kwargs=(),
    env_id: str = DEFAULT_ENV_ID,
) -> Section:
    """(a) same injected starts: per-episode returns agree; (b) own resets: same distribution.

    Both sides simulate `env_kwargs`; `params`, when given, replaces jaxppo's side only (to
    show that the section detects a different system).
    """
    env = _jax_env(env_id, env_kwargs)
    twin = gym_env.check_twin(env_id)
    rng = np.random.default_rng(seed)
    draws = [twin.episode_start(rng, env.default_params) for _ in range(num_injected)]
    dtype = np.float64 if _x64() else np.float32
    values = {f: np.asarray([d[f] for d in draws], dtype) for f in twin.fields}
    starts = {"start_states": env.state_from(values, env.default_params)}
    # (a) calls the compiled policy once per step from Python on both sides, on batches of the
    # same shape, so identical observations get bit-identical actions.
    options = policy.options
    on_ours = functools.partial(evaluate_jax, *policy.args, env, env_params=params, **options)
    on_ref = functools.partial(evaluate_gymnasium, *policy.args, env_id, **options)
    ours = on_ours(num_injected, seed, host_loop=True, **starts).returns
    ref = on_ref(num_injected, seed, env_kwargs, **starts).returns
    max_diff = float(np.max(np.abs(ours - ref)))
    tol = 1e-9 if _x64() else 1e-3
    agree = int(np.sum(np.abs(ours - ref) <= tol))
    needed = 1.0 if _x64() else twin.float32_same_returns
    own_ours = on_ours(num_episodes, seed + 1).returns
    own_ref = on_ref(num_episodes, seed + 1, env_kwargs).returns
    ks = stats.ks_2samp(own_ours, own_ref)
    means = welch(own_ours, own_ref, 0.99)
    diff = float(own_ours.mean() - own_ref.mean())
    passed_a = agree >= needed * num_injected
    passed_b = ks.pvalue > 0.01 and means.low <= 0.0 <= means.high
    return Section(
        f"Evaluation parity ({'x64' if _x64() else 'float32'})",
        bool(passed_a and passed_b),
        {
            "env": env_id,
            "env parameters": describe_env_kwargs(env_kwargs),
            "injected starts": num_injected,
            "max |return difference|": max_diff,
            "bound": tol,
            "episodes within the bound": f"{agree} of {num_injected} (needed: {needed:.0%})",
            "episodes per env (own resets)": num_episodes,
            "jaxppo mean": float(own_ours.mean()),
            "gymnasium mean": float(own_ref.mean()),
            "difference of means": diff,
            "99% CI (Welch)": f"[{means.low:.3f}, {means.high:.3f}]",
            "Welch df": means.df,
            "KS statistic": float(ks.statistic),
            "KS p": float(ks.pvalue),
        },
        "(a) same starts: |Δreturn| ≤ bound (in float32, for the twin's share of episodes: a "
        "chaotic env's float32 trajectory may part from float64's); (b) own resets: KS p > "
        "0.01 and the Welch 99% CI of the difference of means contains 0",
        {"jaxppo": own_ours, "gymnasium": own_ref},
    )


def policy_functions(run_dir: str) -> PolicyUnderTest:
    """A run's deterministic policy, as the evaluators take it."""
    from jaxppo.analysis.policy import load_policy

    policy = load_policy(run_dir)
    return PolicyUnderTest(policy.act_fn, policy.params, policy.obs_stats, policy.memory_size)
