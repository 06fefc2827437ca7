"""Rollouts from gymnasium's own vector env, feeding the same jitted `learn` as the jax backend.

The gymnasium backend's rollout (`env_backend="gymnasium"`): gymnasium's twin of the env with its
own RNG, float64 state and `TimeLimit`, stepped from Python (or, for a `gym:<id>`, gymnasium's
env itself, its observations flattened). The vector env runs in gymnasium's
SAME_STEP auto-reset mode, so every stored transition is a real one and the observation a
truncating step reached arrives in `info["final_obs"]`, exactly the contract of jaxppo's
`VecEnv`: a truncation still bootstraps from V(final obs). In that mode the info of a step
(or of the reset that followed an ended episode) describes the observation it returns, so
its `info["action_mask"]` is the mask the next action is drawn under.
"""

from __future__ import annotations

import contextlib
import functools
import warnings

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.envs.gymnasium_env import MASK_KEY, vector_mask
from jaxppo.errors import EnvFailed, env_call
from jaxppo.ppo.acting import sample_action
from jaxppo.ppo.networks import Network
from jaxppo.ppo.normalization import RunningStats
from jaxppo.ppo.rollout import EnvCarry, Transition, empty_transition
from jaxppo.reference.gym_env import make_gymnasium


def _sample_for_env(network: Network, params, stats, obs, noise, mask=None):
    """`sample_action` plus the env's form of the action: `(action, env action, log_prob,
    value)`."""
    sample = sample_action(network, params, stats, obs, noise, mask)
    to_env = network.distribution.to_env
    return sample.action, to_env(sample.action), sample.log_prob, sample.value


def make_act(network: Network):
    """The jitted draw a rollout acts with: `(params, stats, obs [B, O], noise [B, ...],
    mask [B, M] or None) -> (action, env action, log_prob [B], value [B])`."""
    return jax.jit(functools.partial(_sample_for_env, network))


# What gymnasium's AsyncVectorEnv warns when a worker's env raised (the worker's traceback),
# before it raises the error again here: `env_call` reports that error in one line instead.
_WORKER_REPORTS = r"(?s).*ERROR: (Traceback|Received the following error|Raising the last)"


@contextlib.contextmanager
def _no_worker_reports():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_WORKER_REPORTS, category=UserWarning)
        yield


def _end_workers(env) -> None:
    """Ends an async vector env's worker processes and marks it closed (its own close, and
    the one its `__del__` would try at exit, wait on a pipe a dead worker never answers)."""
    for process in getattr(env, "processes", ()):
        with contextlib.suppress(Exception):
            process.terminate()
            process.join(1)
    for pipe in getattr(env, "parent_pipes", ()):
        with contextlib.suppress(Exception):
            pipe.close()
    env.closed = True


class GymnasiumRollout:
    """`num_envs` gymnasium environments and a jitted policy, collecting `[T, B]` batches."""

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        network: Network,
        seed: int,
        env_kwargs=(),
        mode: str = "sync",
        act=None,
        masked: bool = False,
    ):
        # `env_kwargs` (a mapping or (name, value) pairs, as `Config.env_kwargs`): the
        # parameters of jaxppo's env, given to gymnasium's twin (ConfigError if it has none),
        # or a `gym:` env's own; `mode` is gymnasium's vectorization ("sync" or "async");
        # `masked`: act under the env's `info["action_mask"]`.
        vector_kwargs = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}
        if mode == "async":  # fresh worker processes: a fork of a process running JAX's
            vector_kwargs["context"] = "spawn"  # threads may deadlock
        with env_call(env_id, "construction"):
            self.env = make_gymnasium(
                env_id, env_kwargs, num_envs=num_envs, mode=mode, vector_kwargs=vector_kwargs
            )
        self.num_envs = num_envs
        self.distribution = network.distribution
        self.masked = masked
        # The jax rollout's own draw, (action [B, ...], log_prob [B], value [B]), and the
        # conversion to what the env takes (the same `to_env` as the jax rollout's); `act`, a
        # `make_act(network)` compiled before, saves its compile.
        self._act = act if act is not None else make_act(network)
        self.env_id = env_id
        self._obs_shape = (num_envs, *self.env.single_observation_space.shape)
        try:
            with env_call(env_id, "reset"):
                obs, info = self.env.reset(seed=seed)
            self._first_obs = self._checked_obs(obs, "reset")
            self._mask = self._checked_mask(info, "reset")
        except BaseException:
            self.close()  # an async vector env's worker processes
            raise

    def _checked_obs(self, obs, call: str) -> np.ndarray:
        """`obs` as float32 `[B, O]`; EnvFailed (one line) when the env returned another shape
        or something that is not numbers."""
        with env_call(self.env_id, call):
            array = np.asarray(obs, np.float32)
        if array.shape != self._obs_shape:
            raise EnvFailed(
                f"{self.env_id}: its {call} returned observations of shape {array.shape[1:]}; "
                f"its observation space has {self._obs_shape[1:]}"
            )
        return array

    def _checked_mask(self, info, call: str) -> np.ndarray | None:
        """The legal actions `[B, M]` bool of `info` (None unmasked); EnvFailed (one line)
        when a masked env's info has none or one of another shape. A MultiDiscrete env's mask
        may be gymnasium's tuple of one `[B, nvec[i]]` per dimension."""
        if not self.masked:
            return None
        expected = (self.num_envs, self.distribution.mask_size)
        with env_call(self.env_id, call):
            mask = vector_mask(info, self.num_envs)
        if mask is None or mask.shape != expected:
            got = "none" if mask is None else f"one of shape {mask.shape[1:]}"
            raise EnvFailed(
                f"{self.env_id}: its {call} gave {got} as info[{MASK_KEY!r}]; its action space "
                f"takes masks of shape {expected[1:]}"
            )
        return mask

    @staticmethod
    def carry_shape(num_envs: int, obs_shape: tuple[int, ...]) -> EnvCarry:
        """The shapes and dtypes of `initial_carry()`'s leaves."""
        return EnvCarry(
            env_state=(),
            obs=jax.ShapeDtypeStruct((num_envs, *obs_shape), jnp.float32),
            episode_return=jax.ShapeDtypeStruct((num_envs,), jnp.float32),
        )

    def initial_carry(self) -> EnvCarry:
        """The carry to start training from: the first reset's observations."""
        return EnvCarry(
            env_state=(),
            obs=jnp.asarray(self._first_obs),
            episode_return=jnp.zeros((self.num_envs,), jnp.float32),
        )

    def collect(
        self,
        key: jax.Array,
        carry: EnvCarry,
        params: jax.Array,
        stats: RunningStats | None,
        num_steps: int,
    ) -> tuple[EnvCarry, Transition]:
        """Steps every environment `num_steps` times with the current policy.

        The action noise is drawn exactly as the jax backend draws it (one batch from the
        rollout key's first split); the environments' randomness is gymnasium's own.
        """
        noise_key, _ = jax.random.split(key)
        noise = np.asarray(self.distribution.draw_noise(noise_key, (num_steps, self.num_envs)))
        obs = np.asarray(carry.obs, np.float32)
        running = np.asarray(carry.episode_return, np.float32).copy()
        # Host buffers `[T, B, ...]` filled row by row, then moved to the device in one call.
        rows = empty_transition(
            num_steps,
            self.num_envs,
            self._obs_shape[1:],
            self.distribution,
            zeros=np.zeros,
            masked=self.masked,
        )
        action_dtype = self.env.single_action_space.dtype
        with _no_worker_reports():
            for t in range(num_steps):
                action, env_action, rows.log_prob[t], rows.value[t] = self._act(
                    params, stats, obs, noise[t], self._mask
                )
                rows.obs[t], rows.action[t] = obs, action
                if self.masked:
                    rows.action_mask[t] = self._mask
                # In the dtype gymnasium's own space has (int64 for a Discrete, float32 for a
                # Box).
                env_action = np.asarray(env_action).astype(action_dtype)
                with env_call(self.env_id, "step"):
                    next_obs, reward, terminated, truncated, info = self.env.step(env_action)
                    rows.reward[t] = np.asarray(reward, np.float32).reshape(self.num_envs)
                    rows.terminated[t] = np.asarray(terminated, bool).reshape(self.num_envs)
                    rows.truncated[t] = np.asarray(truncated, bool).reshape(self.num_envs)
                    obs = self._checked_obs(next_obs, "step")
                    rows.final_obs[t] = obs  # and the final observations of ended episodes:
                    for i in np.flatnonzero(info.get("_final_obs", ())):
                        rows.final_obs[t, i] = info["final_obs"][i]
                self._mask = self._checked_mask(info, "step")
                running += rows.reward[t]
                done = rows.terminated[t] | rows.truncated[t]
                rows.episode_return[t] = np.where(done, running, 0.0)
                running[done] = 0.0
        return EnvCarry((), jnp.asarray(obs), jnp.asarray(running)), jax.device_put(rows)

    def close(self) -> None:
        """Closes the envs; after a worker of an async vector env failed, its processes are
        ended instead (a clean close would wait on the dead one)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "close while waiting for step"
            try:
                self.env.close()
            except Exception:
                _end_workers(self.env)
