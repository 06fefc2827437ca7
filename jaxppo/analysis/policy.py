"""A trained policy as a plain function of numpy observations: `load_policy(run_dir)`."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo import envs
from jaxppo.config import Config
from jaxppo.errors import RunFolderError
from jaxppo.ppo.acting import policy_act
from jaxppo.ppo.memory import check_training_fits
from jaxppo.ppo.seeding import key_from_seed
from jaxppo.ppo.update import TrainState, acting_stats, make_components
from jaxppo.store import checkpoint
from jaxppo.store.checkpoint import state_template
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.shards import load_shards
from jaxppo.store.spec import RunSpec


class Policy:
    """The deterministic policy of a run: `policy(obs) -> action`, numpy in, numpy out.

    `obs` is `[O]` or `[N, O]` (float32). For a Box env the action is `[A]` or `[N, A]`,
    float32, the Gaussian mean clipped to the space; for a Discrete env an integer (`np.int64`,
    as gymnasium's `Discrete.contains` accepts) or `[N]` int64, the most likely action; for a
    MultiDiscrete env `[D]` or `[N, D]` in the space's dtype (int64, or MultiBinary's int8).
    `stochastic=True` samples instead. `policy(obs, mask)` takes only the actions the legal-
    action mask `[M]` or `[N, M]` allows (gymnasium's `info["action_mask"]`), as a run that
    trained under masks did; `self.masked` says whether it did. A policy with memory carries
    its recurrent state from call to call (one per row of a batch): `policy.reset()` when an
    episode starts.
    """

    def __init__(self, config: Config, state: TrainState, stochastic: bool = False, seed: int = 0):
        parts = make_components(config)
        self.config = config
        self.params = state.params
        self.obs_stats = acting_stats(config, state)
        self.observation_space = parts.env.observation_space
        self.action_space = parts.env.action_space
        self.act_fn = jax.jit(policy_act(parts.network, stochastic))
        # `act_fn(params, stats, obs, key, mask) -> action`: the compiled policy, for evaluators
        # (with memory, `act_fn(..., mask, memory) -> (action, memory)`).
        self.masked = parts.masked
        self._mask_size = parts.network.distribution.mask_size
        self.memory_size = parts.network.state_size
        self.memory = None  # a recurrent policy's state, carried from call to call
        self._key = key_from_seed(seed)

    def act(self, obs: jax.Array, key: jax.Array | None = None, mask=None) -> jax.Array:
        """The jittable form: JAX arrays in and out (a recurrent policy's: see `act_fn`)."""
        key = self._key if key is None else key
        return self.act_fn(self.params, self.obs_stats, obs, key, mask)

    def reset(self) -> None:
        """Forgets a recurrent policy's state: call it when an episode starts (a policy
        without memory has none to forget)."""
        self.memory = None

    def _checked_mask(self, mask, obs: np.ndarray):
        if mask is None:
            return None
        mask = np.asarray(mask).astype(bool)
        if not self._mask_size or mask.shape != (*obs.shape[:-1], self._mask_size):
            expected = "none" if not self._mask_size else f"{(*obs.shape[:-1], self._mask_size)}"
            raise ValueError(f"expected an action mask of shape {expected}, got {mask.shape}")
        return jnp.asarray(mask)

    def __call__(self, obs, mask=None) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.shape[-1:] != self.observation_space.shape or obs.ndim not in (1, 2):
            raise ValueError(
                f"expected an observation of shape {self.observation_space.shape} or "
                f"[N, {self.observation_space.shape[0]}], got {obs.shape}"
            )
        self._key, sub = jax.random.split(self._key)
        mask = self._checked_mask(mask, obs)
        if self.memory_size:
            if self.memory is None or self.memory.shape[:-1] != obs.shape[:-1]:
                self.memory = jnp.zeros((*obs.shape[:-1], self.memory_size), jnp.float32)
            action, self.memory = self.act_fn(
                self.params, self.obs_stats, jnp.asarray(obs), sub, mask, self.memory
            )
        else:
            action = self.act_fn(self.params, self.obs_stats, jnp.asarray(obs), sub, mask)
        action = np.asarray(action)
        if isinstance(self.action_space, envs.Discrete):
            action = action.astype(np.int64)
            return action[()] if action.ndim == 0 else action  # one obs: an np.int64 scalar
        return action.astype(self.action_space.dtype)


class LoadedRun(NamedTuple):
    """A run folder's spec and its last checkpoint (`state` leaves `[S, ...]`, one per seed)."""

    spec: RunSpec
    state: TrainState
    update: int  # updates the checkpoint holds (the fewest, for a run read from its shards)
    member_updates: tuple[int, ...] = ()  # per member when read from shards (they may differ)

    @property
    def updates_differ(self) -> bool:
        """Whether the agents' checkpoints hold different updates (a run still training)."""
        return len(set(self.member_updates)) > 1

    @property
    def config(self) -> Config:
        return self.spec.config

    def member_index(self, seed: int | None = None, combo: int = 0) -> int:
        """Position in the stack of the agent trained with `seed` (None: the run's first)
        and sweep combination `combo`."""
        seeds, combos = self.spec.seeds, len(self.spec.combos)
        seed = seeds[0] if seed is None else seed
        if seed not in seeds:
            listed = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}..{seeds[-1]}"
            raise RunFolderError(f"this run trained seed {listed}; seed {seed} is not among them")
        if not 0 <= combo < combos:
            raise RunFolderError(f"combo must be in [0, {combos - 1}], got {combo}")
        return self.spec.members.index((combo, seed))

    def seed_state(self, seed: int | None = None, combo: int = 0) -> TrainState:
        index = self.member_index(seed, combo)
        return jax.tree_util.tree_map(lambda x: x[index], self.state)


def load_run(run_dir: str | Path) -> LoadedRun:
    """Reads a run folder (read-only, no lock: a run that is training may be read): its spec
    and last checkpoint. One-line `RunFolderError`/`CheckpointError` when unusable."""
    folder = RunFolder(run_dir)
    spec = folder.read_spec()
    check_training_fits(spec.config, spec.agents)
    if spec.processes > 1 and not folder.checkpoint_path.exists():
        state, updates = load_shards(folder, spec)  # still training, or interrupted
        return LoadedRun(spec, state, min(updates), updates)
    if not folder.checkpoint_path.exists():
        raise checkpoint.CheckpointError(
            f"{str(folder.path)!r} has no checkpoint yet (no update has finished)"
        )
    state, payload = checkpoint.load(folder.checkpoint_path, state_template(spec), spec.to_json())
    return LoadedRun(spec, state, int(payload["update"]))


def load_policy(
    run_dir: str | Path, seed: int | None = None, stochastic: bool = False, sample_seed: int = 0
) -> Policy:
    """The policy of trained seed `seed` (default: the run's first) in `run_dir`'s latest
    checkpoint, ready for a gymnasium loop::

    policy = jaxppo.load_policy("runs/Pendulum-v1__fast__0__20261213-120000-123456")
    obs, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(policy(obs))

    `stochastic=True` samples actions, with noise seeded by `sample_seed`.
    """
    run = load_run(run_dir)
    return Policy(run.config, run.seed_state(seed), stochastic=stochastic, seed=sample_seed)
