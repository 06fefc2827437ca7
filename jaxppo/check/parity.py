"""Numbers behind `jaxppo check`: dynamics parity, reset distribution, evaluation parity.

Each function returns a `Section` with a PASS/FAIL verdict and the figures behind it.
`python -m jaxppo.check.parity RUN_DIR` prints the x64 dynamics (and, given a run, x64 evaluation)
sections as JSON; `jaxppo check` runs it under `JAX_ENABLE_X64=1` in a subprocess.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Callable

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from jaxppo.envs import Pendulum, PendulumParams
from jaxppo.reference import bridge
from jaxppo.envs.spaces import float_dtype


@dataclasses.dataclass
class Section:
    title: str
    passed: bool
    figures: dict  # name -> number or short text
    notes: str = ""
    data: dict = dataclasses.field(default_factory=dict, repr=False)  # arrays for plots

    def line(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'}  {self.title}"


def _x64() -> bool:
    return bool(jax.config.jax_enable_x64)


# --- 1. dynamics ---------------------------------------------------------------------------


def dynamics(num_random: int = 10_000, num_episodes: int = 50, seed: int = 0) -> Section:
    """Injected single steps and whole open-loop episodes against gymnasium."""
    cases = bridge.injected_cases(num_random, seed=seed)
    if not _x64():  # give gymnasium the float32-representable states jaxppo holds
        cases = bridge.InjectedCases(
            cases.theta.astype(np.float32).astype(np.float64),
            cases.theta_dot.astype(np.float32).astype(np.float64),
            cases.action,
        )
    ours, ref = bridge.jaxppo_steps(cases), bridge.gymnasium_steps(cases)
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
        actions = rng.uniform(-2.5, 2.5, (210, 1)).astype(np.float32)
        g = bridge.gymnasium_episode(theta0, theta_dot0, actions)
        j = bridge.jaxppo_episode(theta0, theta_dot0, actions)
        truncation_ok &= len(g.reward) == len(j.reward) == 200 and bool(j.truncated[-1])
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
    return Section(
        f"Dynamics ({'x64' if _x64() else 'float32'})",
        bool(passed and truncation_ok),
        {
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
            "truncated exactly at step 200, never terminated": truncation_ok,
        },
        bounds,
    )


# --- 2. reset distribution -----------------------------------------------------------------


def reset_distribution(
    num_resets: int = 20_000, seed: int = 0, params: PendulumParams | None = None
) -> Section:
    env = Pendulum()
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

Act = Callable[[np.ndarray], np.ndarray]  # deterministic policy: obs [N, 3] -> action [N, 1]


def jax_returns(
    act_jax,
    theta0: np.ndarray | None,
    theta_dot0: np.ndarray | None,
    num_episodes: int,
    seed: int,
    params: PendulumParams | None = None,
    host_loop: bool = False,
) -> np.ndarray:
    """Returns of closed-loop episodes in jaxppo's env, all at once.

    `act_jax(obs [N, 3]) -> action [N, 1]` must be jittable. Start states are injected when
    given, else drawn by `reset`. With `host_loop=True` the policy is called once per step from
    Python (the same compiled call gymnasium's loop makes, so the actions are bit-identical
    for identical observations); otherwise the policy is fused into one scan with the env.
    """
    env = Pendulum()
    params = params or env.default_params
    dtype = float_dtype()
    keys = jax.random.split(jax.random.key(seed), num_episodes)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    if theta0 is not None:
        state = state.replace(
            theta=jnp.asarray(theta0, dtype), theta_dot=jnp.asarray(theta_dot0, dtype)
        )
    horizon = int(params.max_episode_steps)
    observe = jax.jit(jax.vmap(env.observe))
    step = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))

    if host_loop:
        total = np.zeros(num_episodes, np.float64)
        for _ in range(horizon):
            _, state, reward, *_ = step(None, state, act_jax(observe(state)), params)
            total += np.asarray(reward, np.float64)
        return total

    @jax.jit
    def run(state):
        def body(carry, _):
            state, total = carry
            obs = jax.vmap(env.observe)(state)
            _, state, reward, *_ = jax.vmap(env.step, in_axes=(None, 0, 0, None))(
                None, state, act_jax(obs), params
            )
            return (state, total + reward), None

        init = (state, jnp.zeros(num_episodes, dtype))
        (_, total), _ = jax.lax.scan(body, init, None, length=horizon)
        return total

    return np.asarray(run(state), np.float64)


def gymnasium_returns(
    act: Act,
    theta0: np.ndarray | None,
    theta_dot0: np.ndarray | None,
    num_episodes: int,
    seed: int,
    batch: int = 100,
) -> np.ndarray:
    """Returns of closed-loop episodes in `gymnasium.make_vec("Pendulum-v1")` (sync)."""
    totals = []
    for start in range(0, num_episodes, batch):
        n = min(batch, num_episodes - start)
        env = gymnasium.make_vec("Pendulum-v1", num_envs=n, vectorization_mode="sync")
        obs, _ = env.reset(seed=seed + start)
        if theta0 is not None:
            for i, sub in enumerate(env.envs):
                sub.unwrapped.state = np.array([theta0[start + i], theta_dot0[start + i]])
            obs = np.stack([sub.unwrapped._get_obs() for sub in env.envs])
        total = np.zeros(n)
        for _ in range(200):
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += reward
        totals.append(total)
        env.close()
    return np.concatenate(totals)


def evaluation_parity(
    act: Act,
    act_jax,
    num_injected: int = 100,
    num_episodes: int = 1000,
    seed: int = 0,
    params: PendulumParams | None = None,
) -> Section:
    """(a) same injected starts: per-episode returns agree; (b) own resets: same distribution."""
    rng = np.random.default_rng(seed)
    theta0 = rng.uniform(-np.pi, np.pi, num_injected)
    theta_dot0 = rng.uniform(-1, 1, num_injected)
    if not _x64():
        theta0 = theta0.astype(np.float32).astype(np.float64)
        theta_dot0 = theta_dot0.astype(np.float32).astype(np.float64)
    ours = jax_returns(act_jax, theta0, theta_dot0, num_injected, seed, params, host_loop=True)
    ref = gymnasium_returns(act, theta0, theta_dot0, num_injected, seed)
    max_diff = float(np.max(np.abs(ours - ref)))
    tol = 1e-9 if _x64() else 1e-3
    own_ours = jax_returns(act_jax, None, None, num_episodes, seed + 1, params)
    own_ref = gymnasium_returns(act, None, None, num_episodes, seed + 1)
    ks = stats.ks_2samp(own_ours, own_ref)
    diff = float(own_ours.mean() - own_ref.mean())
    half_width = 2.5758 * math.sqrt(
        own_ours.var(ddof=1) / len(own_ours) + own_ref.var(ddof=1) / len(own_ref)
    )
    passed_a = max_diff <= tol
    passed_b = ks.pvalue > 0.01 and abs(diff) <= half_width
    return Section(
        f"Evaluation parity ({'x64' if _x64() else 'float32'})",
        bool(passed_a and passed_b),
        {
            "injected starts": num_injected,
            "max |return difference|": max_diff,
            "bound": tol,
            "episodes per env (own resets)": num_episodes,
            "jaxppo mean": float(own_ours.mean()),
            "gymnasium mean": float(own_ref.mean()),
            "difference of means": diff,
            "99% CI half-width": half_width,
            "KS statistic": float(ks.statistic),
            "KS p": float(ks.pvalue),
        },
        "(a) same starts: |Δreturn| ≤ bound; (b) own resets: KS p > 0.01 and the difference "
        "of means inside its 99% CI",
        {"jaxppo": own_ours, "gymnasium": own_ref},
    )


def policy_functions(run_dir: str):
    """(numpy act, jittable act) of a run's deterministic policy."""
    from jaxppo.runs.policy import load_policy

    policy = load_policy(run_dir)
    return policy, lambda obs: policy.act(obs.astype(jnp.float32))


def main(argv: list[str]) -> None:
    """x64 sections as JSON (run with JAX_ENABLE_X64=1): `python -m jaxppo.check.parity [RUN_DIR]`."""
    quick = "--quick" in argv
    argv = [a for a in argv if a != "--quick"]
    sections = [dynamics(2_000 if quick else 10_000, 20 if quick else 50)]
    if argv:
        act, act_jax = policy_functions(argv[0])
        sections.append(
            evaluation_parity(
                act, act_jax, num_injected=50 if quick else 100, num_episodes=200 if quick else 1000
            )
        )
    for section in sections:
        section.data = {}
    print(json.dumps([dataclasses.asdict(s) for s in sections], default=float))


if __name__ == "__main__":
    main(sys.argv[1:])
