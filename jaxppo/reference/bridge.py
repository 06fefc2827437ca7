"""Side-by-side steps of a jaxppo env and its gymnasium twin, for parity tests and `jaxppo check`.

gymnasium is the reference. States are injected into `env.unwrapped` before each step, as
gymnax's parity tests do, so that every comparison starts from the same state; the env's
`Twin` (`reference.twins`) says how. Everything here is generic over the env.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.envs.environment import Environment
from jaxppo.envs.spaces import float_dtype
from jaxppo.reference.twins import Cases, Twin


class StepOutputs(NamedTuple):
    """One step from each case: next state `field -> [N]`, reward `[N]`, float32 observation
    `[N, O]`, terminated `[N]`."""

    state: dict[str, np.ndarray]
    reward: np.ndarray
    obs: np.ndarray
    terminated: np.ndarray

    def select(self, mask: np.ndarray) -> StepOutputs:
        return StepOutputs(
            {f: v[mask] for f, v in self.state.items()},
            self.reward[mask],
            self.obs[mask],
            self.terminated[mask],
        )


class ParityErrors(NamedTuple):
    """Largest absolute differences between jaxppo and gymnasium over the compared steps."""

    steps: int
    state: float
    reward: float
    obs: float
    obs_mismatches: int  # observations not bit-identical
    state_mismatches: int  # next states not bit-identical (any field)
    termination_mismatches: int  # steps where `terminated` differs


def float32_cases(cases: Cases) -> Cases:
    """The cases with float32-representable states: what jaxppo holds in float32 mode, given
    to gymnasium too so that both sides start from identical inputs."""
    return Cases(
        {f: v.astype(np.float32).astype(np.float64) for f, v in cases.states.items()},
        cases.actions,
    )


def gymnasium_steps(twin: Twin, cases: Cases, env: gymnasium.Env) -> StepOutputs:
    """One step of gymnasium's `env` (its unwrapped core) from each injected case."""
    env.reset(seed=0)
    base = env.unwrapped
    n = cases.size
    state = {f: np.empty(n) for f in twin.fields}
    reward, terminated, obs = np.empty(n), np.empty(n, bool), []
    for i in range(n):
        twin.inject(env, {f: cases.states[f][i] for f in twin.fields})
        o, r, term, _, _ = base.step(cases.actions[i])
        for f, v in twin.read(env).items():
            state[f][i] = v
        reward[i], terminated[i] = r, term
        obs.append(np.asarray(twin.wrapped_observation(o), np.float32))
    return StepOutputs(state, reward, np.stack(obs), terminated)


def jaxppo_steps(
    env: Environment, params: Any, cases: Cases, fields: tuple[str, ...]
) -> StepOutputs:
    """One jaxppo step from each case (`fields` of the state to report), vmapped and jitted."""
    dtype = float_dtype()
    state = env.state_from({f: jnp.asarray(cases.states[f], dtype) for f in fields}, params)
    keys = jax.random.split(jax.random.key(0), cases.size)
    step = _batch_step(env)
    obs, nxt, reward, terminated, *_ = step(keys, state, jnp.asarray(cases.actions), params)
    return StepOutputs(
        {f: np.asarray(getattr(nxt, f), np.float64) for f in fields},
        np.asarray(reward, np.float64),
        np.asarray(obs),
        np.asarray(terminated),
    )


@functools.lru_cache(maxsize=16)
def _batch_step(env: Environment):
    """The env's step over a batch of states, jitted once per env (a test or a check steps
    several batches of cases)."""
    return jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))


def compare(ours: StepOutputs, ref: StepOutputs) -> ParityErrors:
    """Max absolute errors of `ours` against the reference `ref`."""
    diffs = [np.abs(ours.state[f] - ref.state[f]) for f in ref.state]
    state_differs = np.zeros(ref.reward.size, bool)
    for f in ref.state:
        state_differs |= ours.state[f] != ref.state[f]
    return ParityErrors(
        steps=int(ref.reward.size),
        state=float(max((d.max(initial=0.0) for d in diffs), default=0.0)),
        reward=float(np.max(np.abs(ours.reward - ref.reward), initial=0.0)),
        obs=float(np.max(np.abs(ours.obs.astype(np.float64) - ref.obs), initial=0.0)),
        obs_mismatches=int(np.sum(np.any(ours.obs != ref.obs, axis=-1))),
        state_mismatches=int(state_differs.sum()),
        termination_mismatches=int(np.sum(ours.terminated != ref.terminated)),
    )


class EpisodeTrace(NamedTuple):
    """A whole open-loop episode: per-step state `field -> [T]`, reward, obs and flags."""

    state: dict[str, np.ndarray]
    reward: np.ndarray
    obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray

    def steps(self, mask: np.ndarray) -> StepOutputs:
        return StepOutputs(
            {f: v[mask] for f, v in self.state.items()},
            self.reward[mask],
            self.obs[mask],
            self.terminated[mask],
        )


def gymnasium_episode(
    twin: Twin, env: gymnasium.Env, start: dict[str, float], actions: np.ndarray
) -> EpisodeTrace:
    """Runs `actions` (`[T, ...]`, as gymnasium takes them) through `env` (a `gymnasium.make`
    env, with its `TimeLimit`) from an injected start state, until it terminates or truncates."""
    env.reset(seed=0)
    twin.inject(env, start)
    rows = []
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        rows.append((twin.read(env), reward, obs, terminated, truncated))
        if terminated or truncated:
            break
    return EpisodeTrace(
        {f: np.array([r[0][f] for r in rows]) for f in twin.fields},
        np.array([r[1] for r in rows], np.float64),
        np.stack([np.asarray(r[2], np.float32) for r in rows]),
        np.array([r[3] for r in rows], bool),
        np.array([r[4] for r in rows], bool),
    )


def episode_states(
    env: Environment, params: Any, fields: tuple[str, ...], starts: list[dict[str, float]]
) -> list[Any]:
    """Each start (`field -> value`) as jaxppo's state for `jaxppo_episode`, the batch built
    by one `state_from` (a call per episode would trace and dispatch a reset each time)."""
    dtype = float_dtype()
    values = {f: jnp.asarray([start[f] for start in starts], dtype) for f in fields}
    batch = jax.device_get(env.state_from(values, params))
    return [jax.tree_util.tree_map(lambda x, i=i: x[i], batch) for i in range(len(starts))]


def jaxppo_episode(
    env: Environment,
    params: Any,
    fields: tuple[str, ...],
    start: dict[str, float],
    actions,
    state: Any = None,
) -> EpisodeTrace:
    """The same open-loop episode with jaxppo's env, as one `lax.scan`, cut where gymnasium
    would stop (at the first terminated or truncated step); `state`, when given, is `start`
    as `episode_states` built it."""
    if state is None:
        (state,) = episode_states(env, params, fields, [start])
    keys = jax.random.split(jax.random.key(1), len(actions))
    run = _open_loop(env, tuple(fields))
    values, reward, obs, terminated, truncated = run(state, keys, jnp.asarray(actions), params)
    terminated, truncated = np.asarray(terminated), np.asarray(truncated)
    ends = np.flatnonzero(terminated | truncated)
    length = int(ends[0]) + 1 if ends.size else len(actions)
    return EpisodeTrace(
        {f: np.asarray(v, np.float64)[:length] for f, v in values.items()},
        np.asarray(reward, np.float64)[:length],
        np.asarray(obs)[:length],
        terminated[:length],
        truncated[:length],
    )


@functools.lru_cache(maxsize=16)
def _open_loop(env: Environment, fields: tuple[str, ...]):
    """`run(state, keys [T], actions [T, ...], params) -> (fields' values, reward, obs,
    terminated, truncated)`, each `[T, ...]`: one jitted scan per env, so that a check's
    episodes of one length compile once (a scan built per episode compiled per episode)."""

    def run(state, keys, actions, params):
        def body(state, inputs):
            key, action = inputs
            obs, state, reward, terminated, truncated, _ = env.step(key, state, action, params)
            values = {f: getattr(state, f) for f in fields}
            return state, (values, reward, obs, terminated, truncated)

        return jax.lax.scan(body, state, (keys, actions))[1]

    return jax.jit(run)


def episode_errors(ours: EpisodeTrace, ref: EpisodeTrace) -> ParityErrors:
    """Max absolute errors over a whole episode; infinite when the lengths differ (the two
    sides did not end on the same step)."""
    if len(ours.reward) != len(ref.reward):
        n = len(ref.reward)
        return ParityErrors(n, math.inf, math.inf, math.inf, n, n, n)
    everything = np.ones(len(ref.reward), bool)
    errors = compare(ours.steps(everything), ref.steps(everything))
    flags_differ = int(np.sum(ours.truncated != ref.truncated))
    return errors._replace(termination_mismatches=errors.termination_mismatches + flags_differ)
