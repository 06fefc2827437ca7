"""A trained policy as a plain function of numpy observations: `load_policy(run_dir)`."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.runs import checkpoint
from jaxppo.config import Config, HyperParams, from_dict
from jaxppo.runs.evaluate import make_act
from jaxppo.ppo.update import TrainState, acting_stats, checkpoint_template, make_components


class Policy:
    """The deterministic policy of a run: `policy(obs) -> action`, numpy in, numpy out.

    `obs` is `[O]` or `[N, O]` (float32); the action is `[A]` or `[N, A]`, float32, the
    Gaussian mean clipped to the action space. `stochastic=True` samples instead.
    """

    def __init__(self, config: Config, state: TrainState, stochastic: bool = False, seed: int = 0):
        parts = make_components(config)
        self.config = config
        self.params = state.params
        self.obs_stats = acting_stats(config, state)
        self.observation_space = parts.env.observation_space
        self.action_space = parts.env.action_space
        self.act_fn = jax.jit(make_act(parts.network, parts.env.action_space, stochastic))
        # `act_fn(params, stats, obs, key) -> action`: the compiled policy, for evaluators.
        self._key = jax.random.key(seed)

    def act(self, obs: jax.Array, key: jax.Array | None = None) -> jax.Array:
        """The jittable form: JAX arrays in and out."""
        key = self._key if key is None else key
        return self.act_fn(self.params, self.obs_stats, obs, key)

    def __call__(self, obs) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.shape[-1:] != self.observation_space.shape or obs.ndim not in (1, 2):
            raise ValueError(
                f"expected an observation of shape {self.observation_space.shape} or "
                f"[N, {self.observation_space.shape[0]}], got {obs.shape}"
            )
        self._key, sub = jax.random.split(self._key)
        return np.asarray(
            self.act_fn(self.params, self.obs_stats, jnp.asarray(obs), sub), np.float32
        )


def load_run(run_dir: str | Path) -> tuple[Config, HyperParams, dict, TrainState]:
    """Reads a run folder: its config, hyperparameters, flat config dict and last checkpoint."""
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    if not path.is_file():
        raise checkpoint.CheckpointError(f"{str(run_dir)!r} is not a run folder (no config.json)")
    try:
        flat = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise checkpoint.CheckpointError(f"{str(path)!r} is not valid JSON ({e})") from None
    config, hparams = from_dict({k: v for k, v in flat.items() if k != "seed"})
    state, _ = checkpoint.load(run_dir, checkpoint_template(config, hparams), flat)
    return config, hparams, flat, state


def load_policy(run_dir: str | Path, stochastic: bool = False, seed: int = 0) -> Policy:
    """The policy saved in `run_dir` (its latest checkpoint), ready for a gymnasium loop::

    policy = jaxppo.load_policy("runs/20261213-120000")
    obs, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(policy(obs))
    """
    config, _, _, state = load_run(run_dir)
    return Policy(config, state, stochastic=stochastic, seed=seed)
