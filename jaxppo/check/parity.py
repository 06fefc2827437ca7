"""Numbers behind `jaxppo check`: dynamics parity, reset distribution, evaluation parity.

Each function returns a `Section` with a PASS/FAIL verdict and the figures behind it.
`python -m jaxppo.check.parity RUN_DIR` prints the x64 dynamics (and, given a run, x64 evaluation)
sections as JSON; `jaxppo check` runs it under `JAX_ENABLE_X64=1` in a subprocess.

`env_kwargs` (a mapping or (name, value) pairs, as `Config.env_kwargs`) sets the environment's
parameters on both sides: jaxppo's `envs.make(ENV_ID, **env_kwargs)` and gymnasium's twin from
`reference.gym_env` (a `ConfigError` when gymnasium cannot express them).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import numpy as np
from scipy import stats

from jaxppo import envs
from jaxppo.envs import PendulumParams
from jaxppo.ppo.acting import ActFn
from jaxppo.reference import bridge, gym_env
from jaxppo.reference.evaluate import evaluate_gymnasium
from jaxppo.runs.evaluate import evaluate_jax

ENV_ID = "Pendulum-v1"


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


def _jax_env(env_kwargs) -> envs.Environment:
    """jaxppo's env with `env_kwargs`, after checking that gymnasium's twin exists."""
    gym_env.gymnasium_kwargs(ENV_ID, env_kwargs)  # ConfigError: unknown or inexpressible
    items = env_kwargs.items() if isinstance(env_kwargs, Mapping) else env_kwargs
    return envs.make(ENV_ID, **dict(items))


def describe_env_kwargs(env_kwargs) -> str:
    """`"g=9.81, max_episode_steps=300"`, or `"gymnasium's defaults"`."""
    items = env_kwargs.items() if isinstance(env_kwargs, Mapping) else env_kwargs
    return ", ".join(f"{k}={v}" for k, v in items) or "gymnasium's defaults"


# --- 1. dynamics ---------------------------------------------------------------------------


def dynamics(
    num_random: int = 10_000, num_episodes: int = 50, seed: int = 0, env_kwargs=()
) -> Section:
    """Injected single steps and whole open-loop episodes against gymnasium."""
    env = _jax_env(env_kwargs)
    params = env.default_params
    horizon = int(params.max_episode_steps)
    twin = gym_env.make_gymnasium(ENV_ID, env_kwargs)
    cases = bridge.injected_cases(num_random, seed=seed)
    if not _x64():  # give gymnasium the float32-representable states jaxppo holds
        cases = bridge.InjectedCases(
            cases.theta.astype(np.float32).astype(np.float64),
            cases.theta_dot.astype(np.float32).astype(np.float64),
            cases.action,
        )
    ours = bridge.jaxppo_steps(cases, params, env)
    ref = bridge.gymnasium_steps(cases, env=twin)
    ordinary = np.abs(cases.theta) <= 4 * np.pi
    step = bridge.compare(
        bridge.StepOutputs(*(x[ordinary] for x in ours)),
        bridge.StepOutputs(*(x[ordinary] for x in ref)),
    )
    wide = bridge.compare(ours, ref)
    rng = np.random.default_rng(seed + 1)
    episode_state = episode_reward = 0.0
    obs_mismatch = 0
    truncation_ok = True
    for _ in range(num_episodes):
        theta0, theta_dot0 = rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1)
        actions = rng.uniform(-2.5, 2.5, (horizon + 10, 1)).astype(np.float32)
        g = bridge.gymnasium_episode(theta0, theta_dot0, actions, env=twin)
        j = bridge.jaxppo_episode(theta0, theta_dot0, actions, params)
        truncation_ok &= len(g.reward) == len(j.reward) == horizon and bool(j.truncated[-1])
        truncation_ok &= not j.truncated[:-1].any() and not j.terminated.any()
        err = bridge.episode_errors(j, g)
        episode_state = max(episode_state, err.state)
        episode_reward = max(episode_reward, err.reward)
        obs_mismatch += err.obs_mismatches
    if _x64():
        # gymnasium's float32 `u**2` (libm powf) may be an ulp off in near-ties.
        reward_ok = bool(
            np.all(np.abs(ours.reward - ref.reward) <= bridge.reward_tolerance(cases.action))
        )
        passed = (
            wide.state <= 1e-12
            and reward_ok
            and wide.obs_mismatches == 0
            and episode_state <= 1e-9
            and episode_reward <= 1e-9
            and obs_mismatch == 0
        )
        bounds = (
            "state ≤ 1e-12, obs identical, reward within two float32 ulps of 0.001·u² "
            "(gymnasium's powf; ≤ 9.3e-10); episodes ≤ 1e-9"
        )
    else:
        passed = step.state <= 1e-5 and step.obs <= 1e-5 and step.reward <= 1e-4
        passed &= episode_state <= 1e-2  # 200 chaotic steps amplify float32 rounding
        bounds = "|θ| ≤ 4π: state, obs ≤ 1e-5, reward ≤ 1e-4; episode drift ≤ 1e-2"
    twin.close()
    return Section(
        f"Dynamics ({'x64' if _x64() else 'float32'})",
        bool(passed and truncation_ok),
        {
            "env parameters": describe_env_kwargs(env_kwargs),
            "injected steps": wide.steps,
            "max state error": wide.state,
            "max reward error": wide.reward,
            "max obs error": wide.obs,
            "obs not bit-identical": wide.obs_mismatches,
            "max state error, |θ| ≤ 4π": step.state,
            "max reward error, |θ| ≤ 4π": step.reward,
            "episodes": num_episodes,
            "max episode state error": episode_state,
            "max episode reward error": episode_reward,
            f"truncated exactly at step {horizon}, never terminated": truncation_ok,
        },
        bounds,
    )


# --- 2. reset distribution -----------------------------------------------------------------


def reset_distribution(
    num_resets: int = 20_000, seed: int = 0, params: PendulumParams | None = None, env_kwargs=()
) -> Section:
    """jaxppo's resets (with `params`, default the env's) against gymnasium's reset bounds."""
    env = _jax_env(env_kwargs)  # gymnasium's twin has its default reset bounds
    params = params or env.default_params
    keys = jax.random.split(jax.random.key(seed), num_resets)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    ref = PendulumParams()  # gymnasium's bounds
    ks_theta = stats.kstest(np.asarray(state.theta), stats.uniform(-ref.x_init, 2 * ref.x_init).cdf)
    ks_dot = stats.kstest(
        np.asarray(state.theta_dot), stats.uniform(-ref.y_init, 2 * ref.y_init).cdf
    )
    passed = ks_theta.pvalue > 1e-3 and ks_dot.pvalue > 1e-3
    return Section(
        "Reset distribution",
        bool(passed),
        {
            "resets": num_resets,
            "KS θ": ks_theta.statistic,
            "p θ": ks_theta.pvalue,
            "KS θ̇": ks_dot.statistic,
            "p θ̇": ks_dot.pvalue,
        },
        "uniform on gymnasium's bounds, p > 1e-3",
    )


# --- 3. evaluation parity ------------------------------------------------------------------


class PolicyUnderTest(NamedTuple):
    """A deterministic policy as both evaluators take it."""

    act: ActFn  # act(params, stats, obs [N, 3], key) -> action [N, 1] (`make_act`)
    params: Any
    stats: Any


def evaluation_parity(
    policy: PolicyUnderTest,
    num_injected: int = 100,
    num_episodes: int = 1000,
    seed: int = 0,
    params: PendulumParams | None = None,
    env_kwargs=(),
) -> Section:
    """(a) same injected starts: per-episode returns agree; (b) own resets: same distribution.

    Both sides simulate `env_kwargs`; `params`, when given, replaces jaxppo's side only (to
    show that the section detects a different system).
    """
    env = _jax_env(env_kwargs)
    rng = np.random.default_rng(seed)
    theta0 = rng.uniform(-np.pi, np.pi, num_injected)
    theta_dot0 = rng.uniform(-1, 1, num_injected)
    if not _x64():
        theta0 = theta0.astype(np.float32).astype(np.float64)
        theta_dot0 = theta_dot0.astype(np.float32).astype(np.float64)
    starts = {"theta0": theta0, "theta_dot0": theta_dot0}
    # (a) calls the compiled policy once per step from Python on both sides, on batches of the
    # same shape, so identical observations get bit-identical actions.
    ours = evaluate_jax(
        *policy, env, num_injected, seed, env_params=params, host_loop=True, **starts
    ).returns
    ref = evaluate_gymnasium(*policy, ENV_ID, num_injected, seed, env_kwargs, **starts).returns
    max_diff = float(np.max(np.abs(ours - ref)))
    tol = 1e-9 if _x64() else 1e-3
    own_ours = evaluate_jax(*policy, env, num_episodes, seed + 1, env_params=params).returns
    own_ref = evaluate_gymnasium(*policy, ENV_ID, num_episodes, seed + 1, env_kwargs).returns
    ks = stats.ks_2samp(own_ours, own_ref)
    welch = stats.ttest_ind(own_ours, own_ref, equal_var=False)
    ci = welch.confidence_interval(0.99)
    diff = float(own_ours.mean() - own_ref.mean())
    passed_a = max_diff <= tol
    passed_b = ks.pvalue > 0.01 and ci.low <= 0.0 <= ci.high
    return Section(
        f"Evaluation parity ({'x64' if _x64() else 'float32'})",
        bool(passed_a and passed_b),
        {
            "env parameters": describe_env_kwargs(env_kwargs),
            "injected starts": num_injected,
            "max |return difference|": max_diff,
            "bound": tol,
            "episodes per env (own resets)": num_episodes,
            "jaxppo mean": float(own_ours.mean()),
            "gymnasium mean": float(own_ref.mean()),
            "difference of means": diff,
            "99% CI (Welch)": f"[{ci.low:.3f}, {ci.high:.3f}]",
            "Welch df": float(welch.df),
            "KS statistic": float(ks.statistic),
            "KS p": float(ks.pvalue),
        },
        "(a) same starts: |Δreturn| ≤ bound; (b) own resets: KS p > 0.01 and the Welch 99% CI "
        "of the difference of means contains 0",
        {"jaxppo": own_ours, "gymnasium": own_ref},
    )


def policy_functions(run_dir: str) -> PolicyUnderTest:
    """A run's deterministic policy, as the evaluators take it."""
    from jaxppo.runs.policy import load_policy

    policy = load_policy(run_dir)
    return PolicyUnderTest(policy.act_fn, policy.params, policy.obs_stats)


def main(argv: list[str]) -> None:
    """x64 sections as JSON (run with JAX_ENABLE_X64=1):
    `python -m jaxppo.check.parity [RUN_DIR] [--quick] [--env-kwargs g=9.81,...]`."""
    import argparse

    from jaxppo.config import parse_env_kwargs

    parser = argparse.ArgumentParser(prog="python -m jaxppo.check.parity")
    parser.add_argument("run_dir", nargs="?")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--env-kwargs", type=parse_env_kwargs, default=())
    args = parser.parse_args(argv)
    quick, env_kwargs = args.quick, args.env_kwargs
    sections = [dynamics(2_000 if quick else 10_000, 20 if quick else 50, env_kwargs=env_kwargs)]
    if args.run_dir:
        sections.append(
            evaluation_parity(
                policy_functions(args.run_dir),
                num_injected=50 if quick else 100,
                num_episodes=200 if quick else 1000,
                env_kwargs=env_kwargs,
            )
        )
    for section in sections:
        section.data = {}
    print(json.dumps([dataclasses.asdict(s) for s in sections], default=float))


if __name__ == "__main__":
    main(sys.argv[1:])
