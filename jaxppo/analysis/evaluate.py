"""Evaluating a policy on jaxppo's env (`evaluate_jax`) or on gymnasium's own env.

`evaluate_gymnasium` and `EvalResult` live in `jaxppo.reference.evaluate` (the gymnasium side)
and are re-exported here; both evaluators take the same policy, batches, keys and injected
starts, so their returns can be compared episode by episode.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo import envs
from jaxppo.analysis.stats import describe_iqm, iqm_interval
from jaxppo.envs.spaces import float_dtype
from jaxppo.reference.evaluate import (
    EVAL_BATCH,
    BatchKeys,
    EvalResult,
    act_key,
    acted,
    batch_keys,
    batches,
    check_starts,
    evaluate_gymnasium,
    take,
)
from jaxppo.store.spec import combo_text

__all__ = ["EVAL_BATCH", "EvalResult", "evaluate_gymnasium", "evaluate_jax"]

# Env steps one evaluation may take per agent (episodes x the env's time limit): minutes at
# each backend's speed on a CPU (the jax evaluator is a compiled loop, gymnasium's a Python
# one, a hundred times fewer). Past it an evaluation would look hung, so it is refused first.
EVAL_STEP_BUDGET = {"jax": 2 * 10**9, "gymnasium": 2 * 10**7}


def resolve_backend(config, requested: str | None) -> str:
    """The backend an evaluation of `config`'s run runs on: `requested`, by default jaxppo's
    env ("jax"), and gymnasium's for a `gym:` env, which has no jax env (`--backend jax` is
    refused for it in one line)."""
    from jaxppo.errors import ConfigError

    if envs.is_jittable(config.env):
        return requested or "jax"
    if requested == "jax":
        raise ConfigError(
            f"{config.env} is stepped by gymnasium in Python: there is no jax env to evaluate "
            "it on; evaluate on gymnasium (--backend gymnasium, its default)"
        )
    return "gymnasium"


def check_eval_budget(config, episodes: int, backend: str) -> None:
    """Refuses, in one line, an evaluation whose episodes could take more env steps than
    `EVAL_STEP_BUDGET` allows (a `max_episode_steps` of 2^31 - 1 would never end)."""
    from jaxppo.errors import ConfigError

    env = envs.make(config.env, **dict(config.env_kwargs))
    limit = env.default_params.max_episode_steps
    if limit is None:  # a gym: env registered without a TimeLimit
        raise ConfigError(
            f"{config.env} has no time limit, so an episode might never end; train it with "
            "env_kwargs max_episode_steps=N"
        )
    horizon = int(limit)
    budget = EVAL_STEP_BUDGET[backend]
    if episodes * horizon > budget:
        raise ConfigError(
            f"episodes x max_episode_steps ({episodes:,} x {horizon:,}) must be at most "
            f"{budget:,} env steps per agent with --backend {backend}; lower --episodes or "
            "the env's max_episode_steps"
        )


def _start(env, env_params, keys: BatchKeys, n: int, starts):
    """`(obs [n, O], state)` of a batch: `reset`, or the injected start states if given."""
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(keys.reset, n), env_params)
    if starts is not None:
        state = starts
        obs = jax.vmap(env.observe, in_axes=(0, None))(state, env_params)
    return obs, state


def _step(env, env_params, keys: BatchKeys, state, action, t):
    n = action.shape[0]
    env_keys = jax.random.split(jax.random.fold_in(keys.env, t), n)
    return jax.vmap(env.step, in_axes=(0, 0, 0, None))(env_keys, state, action, env_params)


def _mask(env, env_params, state, masked: bool):
    """The legal actions `[n, M]` of a batch of states when the policy acts under masks."""
    return jax.vmap(env.action_mask, in_axes=(0, None))(state, env_params) if masked else None


def _fused_batch(act, env, horizon, masked, memory_size, params, stats, env_params, keys, n,
                 starts):  # fmt: skip
    """One batch's returns `[n]`: the policy and the env fused into one scan of `horizon`."""
    obs, state = _start(env, env_params, keys, n, starts)

    def body(carry, t):
        obs, state, memory, total, alive = carry
        mask = _mask(env, env_params, state, masked)
        action, memory = acted(act, params, stats, obs, act_key(keys, t), mask, memory)
        obs, state, reward, terminated, truncated, _ = _step(
            env, env_params, keys, state, action, t
        )
        total = total + jnp.where(alive, reward, 0.0)
        alive = alive & ~(terminated | truncated)
        return (obs, state, memory, total, alive), None

    memory = jnp.zeros((n, memory_size), jnp.float32) if memory_size else None
    init = (obs, state, memory, jnp.zeros((n,), float_dtype()), jnp.ones((n,), bool))
    (*_, total, _), _ = jax.lax.scan(body, init, jnp.arange(horizon))
    return total


def evaluate_jax(
    act: Callable,
    params,
    stats,
    env: envs.Environment,
    episodes: int,
    seed: int,
    *,
    env_params=None,
    start_states: Any = None,
    host_loop: bool = False,
    batch_size: int = EVAL_BATCH,
    masked: bool = False,
    memory_size: int = 0,
) -> EvalResult:
    """Runs `episodes` whole episodes in jaxppo's env, `batch_size` at a time (vmapped);
    `masked`: the policy acts under the env's `action_mask`, as it trained; `memory_size` S
    > 0: `act` is recurrent (`ppo.acting.make_recurrent_act`), its state carried through each
    episode from zeros.

    Each episode runs until it terminates or reaches `env_params.max_episode_steps` (the
    env's own limit); the return counts the rewards up to that step.

    Args:
      act: `act(params, stats, obs [N, O], key, mask [N, M] or None) -> env action [N, ...]`,
        jittable (`jaxppo.ppo.acting.make_act`).
      env_params: the env's parameters (default `env.default_params`).
      start_states: the env's state pytree, leaves `[episodes]` (e.g. `env.state_from`), to
        start the episodes from instead of resets.
      host_loop: call the compiled policy once per step from Python, as `evaluate_gymnasium`
        does, so that identical observations get bit-identical actions (XLA may round a
        policy fused into the env's scan differently); else one compiled scan per batch.
      batch_size: episodes simulated at once (bounds the memory of long evaluations).
    """
    env_params = env.default_params if env_params is None else env_params
    horizon = int(env_params.max_episode_steps)
    starts = check_starts(episodes, start_states)
    fused = jax.jit(
        functools.partial(_fused_batch, act, env, horizon, masked, memory_size),
        static_argnames="n",
    )
    act_c = jax.jit(act)
    start_c = jax.jit(functools.partial(_start, env), static_argnames="n")
    step_c = jax.jit(functools.partial(_step, env))
    mask_c = jax.jit(functools.partial(_mask, env, masked=masked))
    returns = []
    for start, n in batches(episodes, batch_size):
        keys = batch_keys(seed, start)
        rows = None if starts is None else take(starts, start, n)
        if not host_loop:
            total = fused(params, stats, env_params, keys, n=n, starts=rows)
            returns.append(np.asarray(total, np.float64))
            continue
        obs, state = start_c(env_params, keys, n=n, starts=rows)
        total, alive = np.zeros(n), np.ones(n, bool)
        memory = jnp.zeros((n, memory_size), jnp.float32) if memory_size else None
        for t in range(horizon):
            mask = mask_c(env_params, state) if masked else None
            action, memory = acted(act_c, params, stats, obs, act_key(keys, t), mask, memory)
            obs, state, reward, terminated, truncated, _ = step_c(
                env_params, keys, state, action, t
            )
            total += np.where(alive, np.asarray(reward, np.float64), 0.0)
            alive &= ~np.asarray(terminated | truncated)
            if not alive.any():
                break
        returns.append(total)
    return EvalResult(np.concatenate(returns), "jax")


class SeedReport(NamedTuple):
    """Evaluation of every trained seed of a run, and the spread across seeds."""

    env_id: str
    backend: str
    stochastic: bool
    seeds: tuple[int, ...]
    results: tuple[EvalResult, ...]  # one per seed
    updates: tuple[int, ...] = ()  # the update each agent's checkpoint holds, when they differ
    # A sweep's run: each result's combination (its `(name, value)` overrides); () otherwise.
    combos: tuple = ()

    @property
    def swept(self) -> bool:
        return len(set(self.combos)) > 1

    def _by_combination(self) -> list[tuple[tuple, list[int]]]:
        """`(combination, indices of its results)`, in the run's order."""
        groups: dict[tuple, list[int]] = {}
        for i, combo in enumerate(self.combos):
            groups.setdefault(combo, []).append(i)
        return list(groups.items())

    @property
    def seed_means(self) -> np.ndarray:
        return np.asarray([r.mean for r in self.results])

    def across_seeds(self, indices: list[int] | None = None) -> dict:
        """The per-seed means' mean, interquartile mean and the IQM's bootstrap 95% interval
        (rliable's recommendation for few seeds; None for one seed, which has no spread), of
        the results at `indices` (default all)."""
        means = self.seed_means if indices is None else self.seed_means[indices]
        iqm, low, high = iqm_interval(means)
        return {
            "mean": float(np.mean(means)),
            "iqm": iqm,
            "ci95": [low, high] if means.size > 1 else None,
            "seeds": int(means.size),
        }

    def to_json(self) -> dict:
        """One schema for any number of seeds (one seed is `per_seed` of length 1)::

        {"env", "backend", "stochastic", "episodes" (per seed),
         "per_seed": [{"seed", "mean_return", "std_return", "episodes", "backend", "returns"}],
         "across_seeds": {"mean", "iqm", "ci95" ([low, high], None for one seed), "seeds"}}
        """
        held = {"updates": list(self.updates)} if self.updates else {}
        per_seed = [
            {"seed": s, **r.to_json()} for s, r in zip(self.seeds, self.results, strict=True)
        ]
        out = {
            **held,
            "env": self.env_id,
            "backend": self.backend,
            "stochastic": self.stochastic,
            "episodes": int(self.results[0].returns.size),
            "per_seed": per_seed,
            "across_seeds": self.across_seeds(),
        }
        if self.swept:  # a sweep's run: one spread per combination, none pooled over them
            for entry, combo in zip(per_seed, self.combos, strict=True):
                entry["combination"] = dict(combo)
            out["across_seeds"] = None
            out["per_combination"] = [
                {"combination": dict(combo), "across_seeds": self.across_seeds(indices)}
                for combo, indices in self._by_combination()
            ]
        return out

    def describe(self) -> str:
        mode = "stochastic" if self.stochastic else "deterministic"
        head = f"{self.env_id} on {self.backend}, {mode}"
        held = [f" (checkpoint of update {u})" for u in self.updates] or [""] * len(self.results)
        if len(self.results) == 1:
            r = self.results[0]
            return f"{head}: mean return {r.mean:.1f} ± {r.std:.1f} over {r.returns.size} episodes"
        lines = [f"{head}, {self.results[0].returns.size} episodes per seed:"]
        groups = self._by_combination() if self.swept else [((), list(range(len(self.results))))]
        indent = "    " if self.swept else "  "
        for combo, indices in groups:
            if self.swept:
                lines.append(f"  {combo_text(combo)}:")
            lines += [
                f"{indent}seed {self.seeds[i]}: mean return {self.results[i].mean:.1f} ± "
                f"{self.results[i].std:.1f}{held[i]}"
                for i in indices
            ]
            spread = self.across_seeds(indices)
            if spread["seeds"] > 1:
                lines.append(
                    f"{indent}{describe_iqm(spread['iqm'], *spread['ci95'], spread['seeds'])}"
                )
        return "\n".join(lines)


def evaluate_run(run, episodes: int, seed: int, backend: str = "jax", stochastic: bool = False):
    """Evaluates every trained seed of a loaded run (`analysis.policy.LoadedRun`).

    Each seed's policy runs the same `episodes` episodes (resets seeded by `seed`), on
    jaxppo's env or gymnasium's. Returns a `SeedReport`.
    """
    from jaxppo.analysis.policy import Policy
    from jaxppo.ppo.update import make_components

    config = run.config
    if backend != "jax":
        from jaxppo.reference.gym_env import check_gymnasium_can_run

        # before any policy compiles
        check_gymnasium_can_run(config.env, "evaluate on jaxppo's env (--backend jax)")
    parts = make_components(config)
    env = parts.env
    results = []
    for member in run.spec.members:
        state = run.seed_state(member.seed, member.combo)
        policy = Policy(config, state, stochastic=stochastic, seed=seed)
        if backend == "jax":
            result = evaluate_jax(
                policy.act_fn,
                policy.params,
                policy.obs_stats,
                env,
                episodes,
                seed,
                masked=parts.masked,
                memory_size=parts.network.state_size,
            )
        else:
            result = evaluate_gymnasium(
                policy.act_fn,
                policy.params,
                policy.obs_stats,
                config.env,
                episodes,
                seed,
                config.env_kwargs,
                masked=parts.masked,
                memory_size=parts.network.state_size,
            )
        results.append(result)
    seeds = tuple(m.seed for m in run.spec.members)
    # A run read while its shares train: its agents' checkpoints may hold different updates.
    updates = run.member_updates if run.updates_differ else ()
    combos = tuple(run.spec.combos[m.combo] for m in run.spec.members) if run.spec.sweep else ()
    return SeedReport(config.env, backend, stochastic, seeds, tuple(results), updates, combos)
