"""The gymnasium backend's program: gymnasium's own vector env feeding the jitted `learn`.

`compile_gymnasium(spec, length)` is the `env_backend="gymnasium"` twin of the driver's jax
program: the same init, the same key split per update and the same `learn`, with the rollout
collected from gymnasium in Python. It trains one seed; the state carries a seed axis of 1,
as the driver's stacked states do. Its compiled init, `learn` and policy are kept in memory
(`KeptPrograms`) for later runs of an equal static config, as the jax backend's are.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import numpy as np

from jaxppo.config import Config
from jaxppo.errors import ConfigError
from jaxppo.ppo.rollout import empty_transition
from jaxppo.ppo.seeding import key_from_seed
from jaxppo.ppo.update import (
    TrainState,
    UpdateMetrics,
    acting_stats,
    make_components,
    make_init,
    make_learn,
    split_update_key,
)
from jaxppo.store.spec import RunSpec
from jaxppo.training.gymnasium_rollout import GymnasiumRollout, make_act
from jaxppo.training.program import KeptPrograms, Program

KEPT = KeptPrograms()


class GymnasiumFunctions(NamedTuple):
    """A config's compiled pieces of the gymnasium backend."""

    init: Any  # jax.stages.Compiled: (key, hparams) -> TrainState (jax env state unused)
    learn: Any  # jax.stages.Compiled: (state, traj, carry, epochs key) -> (state, metrics)
    act: Any  # jitted (params, stats, obs [B, O], noise [B, ...]) -> the rollout's draw
    network: Any  # the config's Network, which `act` applies
    masked: bool  # it acts under the env's legal-action masks


def _compile(config: Config, key: jax.Array, hparams) -> GymnasiumFunctions:
    parts = make_components(config)
    lowered = jax.jit(make_init(config)).lower(key, hparams)
    state = lowered.out_info  # the state's shapes, for lowering `learn` before init runs
    example = empty_transition(
        config.num_steps,
        config.num_envs,
        parts.env.observation_space.shape,
        parts.network.distribution,
        masked=parts.masked,
    )
    carry = GymnasiumRollout.carry_shape(config.num_envs, parts.env.observation_space.shape)
    state = state.replace(env=carry)
    keys = jax.eval_shape(split_update_key, state.key)
    learn = jax.jit(make_learn(config), donate_argnums=0)
    learn = learn.lower(state, example, carry, keys.epochs).compile()
    return GymnasiumFunctions(
        lowered.compile(), learn, make_act(parts.network), parts.network, parts.masked
    )


def _stack(tree: Any) -> Any:
    return jax.tree_util.tree_map(lambda x: x[None], tree)


def _unstack(tree: Any) -> Any:
    return jax.tree_util.tree_map(lambda x: x[0], tree)


def compile_gymnasium(spec: RunSpec, length: int) -> Program:
    """Returns the driver's `Program` (stacked state, `run(state, count)`, `close`).

    `spec` has one seed; its metrics come back `[1, length]` (rows past `count` are zeros,
    as in the jax program).
    """
    if spec.num_seeds != 1:
        raise ConfigError("env_backend='gymnasium' trains one seed at a time; use num_seeds=1")
    config = spec.config
    key = key_from_seed(spec.seed)
    fns = KEPT.get(
        (config, bool(jax.config.jax_enable_x64)), lambda: _compile(config, key, spec.hparams)
    )
    state = fns.init(key, spec.hparams)
    gym = GymnasiumRollout(
        config.env,
        config.num_envs,
        fns.network,
        spec.seed,
        env_kwargs=config.env_kwargs,
        mode=config.gym_vector,
        act=fns.act,
        masked=fns.masked,
    )
    state = state.replace(env=gym.initial_carry())
    learn = fns.learn

    def run(stacked: TrainState, count: int) -> tuple[TrainState, UpdateMetrics]:
        state = _unstack(stacked)
        rows = []
        for _ in range(count):
            keys = split_update_key(state.key)
            carry, traj = gym.collect(
                keys.rollout, state.env, state.params, acting_stats(config, state), config.num_steps
            )
            state, metrics = learn(state.replace(key=keys.next), traj, carry, keys.epochs)
            rows.append(jax.device_get(metrics))
        zeros = jax.tree_util.tree_map(np.zeros_like, rows[0])
        rows += [zeros] * (length - count)
        metrics = jax.tree_util.tree_map(lambda *xs: np.stack(xs)[None], *rows)
        return _stack(state), metrics

    return Program(_stack(state), run, gym.close)
