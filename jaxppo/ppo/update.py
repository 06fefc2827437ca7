"""One PPO update as one pure function: rollout → GAE → epochs of clipped-loss minibatch steps.

`make_update(config)` closes over the static configuration and returns `update(state) ->
(state, metrics)`; `make_train(config)` returns `train(key, hparams)`, the whole run as one
function, so `jit(vmap(train))` trains many seeds or hyperparameter settings in one compile.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxppo import envs
from jaxppo.config import Config, HyperParams
from jaxppo.errors import ConfigError
from jaxppo.ppo.acting import policy_inputs
from jaxppo.ppo.distributions import distribution_for
from jaxppo.ppo.gae import gae
from jaxppo.ppo.losses import Minibatch, ppo_loss
from jaxppo.ppo.minibatches import epoch_minibatches, rollout_samples
from jaxppo.ppo.networks import Network, make_network, torso_grid
from jaxppo.ppo.normalization import RunningStats, init_stats, update_stats
from jaxppo.ppo.optimizer import grad_steps_per_update, learning_rate, make_optimizer
from jaxppo.ppo.placement import split
from jaxppo.ppo.rollout import EnvCarry, Transition, rollout
from jaxppo.system import compile_cache


@struct.dataclass
class TrainState:
    """Everything a run carries from one update to the next (and what a checkpoint holds)."""

    params: jax.Array  # [P] flat network parameters
    opt_state: Any  # optax state over the flat parameters
    obs_stats: RunningStats  # observation normaliser (left unused when not normalising)
    env: EnvCarry  # environments' state, current observations, running episode returns
    key: jax.Array  # PRNG key (typed)
    update_step: jax.Array  # [] int32, updates done so far
    hparams: HyperParams  # traced hyperparameters (leaves may be batched under vmap)

    @classmethod
    def prefix(cls, rest: Any, env: Any) -> TrainState:
        """A state whose fields are `rest` but for its env carry, `env`: a prefix of the
        state's tree (shardings for `jit`, say)."""
        return cls(**{**{name: rest for name in cls.__dataclass_fields__}, "env": env})


class UpdateMetrics(NamedTuple):
    """Per-update diagnostics (scalars; `[U]` when stacked over updates).

    The loss terms are those of the parameters after the update's epochs, on the whole
    rollout batch: `approx_kl` and `clip_frac` measure how far the update moved the policy.
    """

    env_steps: jax.Array  # environment steps taken so far, after this update
    episode_return: (
        jax.Array
    )  # mean return of the episodes that ended in this rollout (NaN if none)
    episodes: jax.Array  # how many episodes ended in this rollout
    policy_loss: jax.Array
    value_loss: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_frac: jax.Array
    explained_variance: jax.Array
    learning_rate: jax.Array  # the rate used by this update's last gradient step
    params_finite: jax.Array  # bool: every parameter is finite after the update


@dataclasses.dataclass(frozen=True)
class Components:
    """The static pieces a config determines, built once per config."""

    config: Config
    env: envs.Environment
    env_params: Any
    vec_env: envs.VecEnv
    network: Network
    masked: bool  # the run acts under the env's legal-action masks


@functools.lru_cache(maxsize=32)
def make_components(config: Config) -> Components:
    config.validate()
    env = envs.make(config.env, **dict(config.env_kwargs))
    distribution = distribution_for(env.action_space)
    network = make_network(
        obs_dim=env.observation_space.shape[0],
        distribution=distribution,
        hidden_sizes=config.hidden_sizes,
        activation=config.activation,
        shared_backbone=config.shared_backbone,
        grid=torso_grid(config.torso, env),
        memory=config.memory,
    )
    vec_env = envs.VecEnv(env, config.num_envs)
    return Components(config, env, env.default_params, vec_env, network, uses_mask(config, env))


def uses_mask(config: Config, env: envs.Environment) -> bool:
    """Whether a run of `config` acts under `env`'s legal-action masks: the env gives them,
    its actions are categorical, and the config's `action_mask` is not "off"."""
    mask_size = distribution_for(env.action_space).mask_size
    return config.action_mask == "auto" and env.has_action_mask and mask_size > 0


def acting_stats(config: Config, state: TrainState) -> RunningStats | None:
    """The normaliser statistics the policy acts with (None when not normalising)."""
    return state.obs_stats if config.normalize_obs else None


def make_init(config: Config) -> Callable[[jax.Array, HyperParams], TrainState]:
    """Returns `init(key, hparams) -> TrainState`: fresh network, optimizer and environments.

    On a backend whose host holds the environments (`Config.backend_traits`; gymnasium's: the
    driver puts their first observations into `state.env`) the state's carry is zeros
    `[num_envs, obs_dim]` and no env state, and nothing of the env is traced (a `gym:` env has
    no jittable reset).
    """
    parts = make_components(config)

    def init(key: jax.Array, hparams: HyperParams) -> TrainState:
        key, net_key, env_key = jax.random.split(key, 3)
        params = parts.network.init(net_key)
        if config.backend_traits().envs_in_state:
            obs, env_state = parts.vec_env.reset(env_key, parts.env_params)
        else:
            obs = jnp.zeros((config.num_envs, parts.network.obs_dim), jnp.float32)
            env_state = ()
        return TrainState(
            params=params,
            opt_state=make_optimizer(config, hparams).init(params),
            obs_stats=init_stats(parts.network.obs_dim),
            env=EnvCarry(
                env_state,
                obs,
                jnp.zeros((config.num_envs,), jnp.float32),
                parts.network.initial_state((config.num_envs,)),
            ),
            key=key,
            update_step=jnp.zeros((), jnp.int32),
            hparams=hparams,
        )

    return init


def _bootstrap_values(parts: Components, params, stats, traj: Transition, last_value):
    """`next_value_t`: V(s_{t+1}) inside episodes, V(final obs) where a time limit cut in."""
    next_value = jnp.concatenate([traj.value[1:], last_value[None]], axis=0)
    if not parts.config.bootstrap_truncation:
        return next_value  # truncation is then treated as termination by the caller
    final_value = traj.final_value  # a recurrent rollout's, from the state before its reset
    if final_value is None:
        final_value = parts.network.apply(params, policy_inputs(stats, traj.final_obs)).value
    return jnp.where(traj.truncated, final_value, next_value)


def _minibatch_step(carry, batch: Minibatch, *, parts: Components, hparams: HyperParams):
    params, opt_state = carry
    # Only the gradient leaves the step: per-step diagnostics stacked by the scan cost about
    # a third of a 64-sample step on a CPU, so they are measured once per update instead.
    grads, _ = jax.grad(ppo_loss, has_aux=True)(params, parts.network, batch, hparams)
    tx = make_optimizer(parts.config, hparams)
    updates, opt_state = tx.update(grads, opt_state, params)
    return (optax.apply_updates(params, updates), opt_state), None


def _explained_variance(values: jax.Array, targets: jax.Array) -> jax.Array:
    return 1.0 - jnp.var(targets - values) / (jnp.var(targets) + 1e-8)


LearnFn = Callable[[TrainState, Transition, EnvCarry, jax.Array], tuple[TrainState, UpdateMetrics]]


def _advantages(parts: Components, state: TrainState, stats, traj: Transition, env_carry):
    """`(GAE advantages and targets, done [T, B])` of the rollout (`stats`: the normaliser's
    statistics the policy acts with): bootstrapped from V(final obs) at a time limit when the
    config says so, never at a termination."""
    config, hp = parts.config, state.hparams
    inputs = policy_inputs(stats, env_carry.obs)
    last_value = parts.network.step(state.params, env_carry.memory, inputs)[0].value
    next_value = _bootstrap_values(parts, state.params, stats, traj, last_value)
    done = jnp.logical_or(traj.terminated, traj.truncated)
    no_bootstrap = traj.terminated if config.bootstrap_truncation else done
    adv = gae(
        traj.reward * hp.reward_scale,
        traj.value,
        next_value,
        no_bootstrap,
        done,
        hp.gamma,
        hp.gae_lambda,
        unroll=config.scan_unroll,
    )
    return adv, done


def _update_metrics(config, hp, update_step, traj, done, samples, terms, params) -> UpdateMetrics:
    """What one update logs: its env steps, the mean return of the episodes that ended in
    its rollout, the loss terms of the new parameters, and whether they are finite."""
    episodes = done.sum()
    return UpdateMetrics(
        env_steps=update_step * config.batch_size,
        episode_return=jnp.where(episodes > 0, traj.episode_return.sum() / episodes, jnp.nan),
        episodes=episodes,
        **terms._asdict(),
        explained_variance=_explained_variance(samples.target - samples.advantage, samples.target),
        learning_rate=learning_rate(config, hp, update_step * grad_steps_per_update(config) - 1),
        params_finite=jnp.all(jnp.isfinite(params)),
    )


def make_learn(config: Config) -> LearnFn:
    """Returns `learn(state, traj, env_carry, key) -> (state, UpdateMetrics)`: everything an
    update does after its rollout (GAE, the epochs, the normaliser, the metrics).

    Args of `learn`:
      state: the state the rollout started from.
      traj: the rollout, `Transition` with leaves `[T, B, ...]` (from `rollout` or from
        gymnasium's own vector env).
      env_carry: the environments after the rollout (its `obs` gives the last bootstrap value).
      key: PRNG key for the epochs' minibatch permutations.
    """
    parts = make_components(config)

    def learn(state: TrainState, traj: Transition, env_carry: EnvCarry, key: jax.Array):
        hp = state.hparams
        stats = acting_stats(config, state)
        adv, done = _advantages(parts, state, stats, traj, env_carry)
        obs = policy_inputs(stats, traj.obs)
        samples = rollout_samples(config, obs, traj, adv, state.env.memory)
        step = functools.partial(_minibatch_step, parts=parts, hparams=hp)
        (params, opt_state), _ = jax.lax.scan(
            step,
            (state.params, state.opt_state),
            epoch_minibatches(key, samples, config),
            unroll=config.scan_unroll,
        )
        # Diagnostics of the update as a whole: the loss terms of the new parameters on the
        # whole batch (so approx_kl and clip_frac compare the new policy with the old one).
        _, terms = ppo_loss(params, parts.network, samples, hp)

        obs_stats = (
            update_stats(state.obs_stats, traj.obs) if config.normalize_obs else state.obs_stats
        )
        update_step = state.update_step + 1
        metrics = _update_metrics(config, hp, update_step, traj, done, samples, terms, params)
        new_state = state.replace(
            params=params,
            opt_state=opt_state,
            obs_stats=obs_stats,
            env=env_carry,
            update_step=update_step,
        )
        return new_state, metrics

    return learn


class UpdateKeys(NamedTuple):
    """The keys one update spends, split from the state's key."""

    next: jax.Array  # the state's key after the update
    rollout: jax.Array  # the rollout's (action noise and env steps)
    epochs: jax.Array  # the epochs' minibatch permutations


def split_update_key(key: jax.Array) -> UpdateKeys:
    """The one split of `state.key` an update makes, whichever backend collects the rollout."""
    next_key, rollout_key, epochs_key = jax.random.split(key, 3)
    return UpdateKeys(next_key, rollout_key, epochs_key)


def make_collect(config: Config) -> Callable[[TrainState], tuple[UpdateKeys, EnvCarry, Transition]]:
    """Returns the pure `collect(state) -> (the update's keys, env carry after, Transition
    [T, B, ...])`: an update's key split and its rollout of `num_steps` in every environment."""
    parts = make_components(config)

    def collect(state: TrainState) -> tuple[UpdateKeys, EnvCarry, Transition]:
        keys = split_update_key(state.key)
        env_carry, traj = rollout(
            keys.rollout,
            state.env,
            state.params,
            acting_stats(config, state),
            vec_env=parts.vec_env,
            env_params=parts.env_params,
            network=parts.network,
            num_steps=config.num_steps,
            unroll=config.scan_unroll,
            masked=parts.masked,
        )
        return keys, env_carry, traj

    return collect


def make_update(config: Config) -> Callable[[TrainState], tuple[TrainState, UpdateMetrics]]:
    """Returns the pure `update(state) -> (state, UpdateMetrics)` for this config: a rollout of
    `num_steps` in every environment, then `learn` on it."""
    collect = make_collect(config)
    learn = make_learn(config)

    def update(state: TrainState) -> tuple[TrainState, UpdateMetrics]:
        # Data parallel: each device steps its share of the envs (`ppo.placement`).
        state = state.replace(env=split(config, state.env))
        keys, env_carry, traj = collect(state)
        return learn(state.replace(key=keys.next), traj, env_carry, keys.epochs)

    return update


def make_run_updates(
    config: Config,
) -> Callable[[TrainState, int], tuple[TrainState, UpdateMetrics]]:
    """Returns `run(state, num_updates) -> (state, metrics [num_updates])`, a scan of updates
    (`num_updates` must be static under jit)."""
    update = make_update(config)

    def run(state: TrainState, num_updates: int):
        return jax.lax.scan(lambda s, _: update(s), state, None, length=num_updates)

    return run


def make_train(
    config: Config,
) -> Callable[[jax.Array, HyperParams], tuple[TrainState, UpdateMetrics]]:
    """Returns `train(key, hparams) -> (final TrainState, UpdateMetrics [num_updates])`.

    Pure and jittable; vmappable over `key` and over `hparams` (one compile for all values):

        train = jax.jit(jax.vmap(make_train(config), in_axes=(0, None)))
        states, metrics = train(jax.random.split(jax.random.key(0), 8), HyperParams())
    """
    config.validate()
    compile_cache.enable_unless_configured()  # a script's second process loads the program
    if not config.backend_traits().envs_in_state:
        raise ConfigError(
            f"make_train steps its envs inside the program; {config.env} trains on "
            f"env_backend={config.resolved_backend()!r}, whose envs the host steps: use "
            "jaxppo.train"
        )
    init = make_init(config)
    run = make_run_updates(config)

    def train(key: jax.Array, hparams: HyperParams) -> tuple[TrainState, UpdateMetrics]:
        return run(init(key, hparams), config.num_updates)

    return train


def make_run_chunk(
    config: Config, length: int
) -> Callable[[TrainState, jax.Array], tuple[TrainState, UpdateMetrics]]:
    """Returns `run(state, count) -> (state, metrics [length])`: `count <= length` updates.

    One compiled program serves every chunk of a run whatever the number of updates left
    (`count` is traced): a loop of `count` updates writing row `i` of a `[length]` buffer, so
    any number of updates needs neither a divisor search nor a second compile. Metrics rows
    past `count` are zeros. (A scan of `length` steps with a `lax.cond` on `i < count` does
    the same, but the cond costs a CPU a large share of the steady phase and keeps a second
    core busy.)
    """
    # Jitted so that the shapes below and the loop body share one trace of the update.
    update = jax.jit(make_update(config))

    def run(state: TrainState, count: jax.Array) -> tuple[TrainState, UpdateMetrics]:
        shapes = jax.eval_shape(update, state)[1]
        rows = jax.tree_util.tree_map(lambda s: jnp.zeros((length, *s.shape), s.dtype), shapes)

        def body(i, carry):
            state, rows = carry
            state, metrics = update(state)
            rows = jax.tree_util.tree_map(lambda r, m: r.at[i].set(m), rows, metrics)
            return state, rows

        return jax.lax.fori_loop(0, count, body, (state, rows))

    return run
