"""Probe environments: tasks so small that what PPO must learn on them is known exactly.

Each isolates one thing a trainer can get wrong, so a failure points at it: the value
target (a constant reward), value regression on the observation, the policy gradient (a
reward that depends on the action), credit carried back one step by GAE, and bootstrapping
at a time limit (truncated, not terminated). Observations are `[1]` float32; episodes are
one or two steps unless said otherwise.

`registered(monkeypatch)` puts them in jaxppo's env registry under their ids for one test,
so `Config(env=...)` trains on them like any native env.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxppo.envs.environment import Environment
from jaxppo.envs.spaces import Box, Discrete, MultiDiscrete


@struct.dataclass
class ProbeState:
    time: jax.Array  # [] int32, steps taken in this episode
    obs: jax.Array  # [1] float32, what the agent sees
    first_action: jax.Array  # [] int32, the action taken at step 0 (two-step credit)


@struct.dataclass
class ProbeParams:
    # What an evaluator runs an episode to at most (the probes end in one or two steps).
    max_episode_steps: int = struct.field(pytree_node=False, default=8)


def _state(time, obs, first_action=0) -> ProbeState:
    return ProbeState(
        time=jnp.asarray(time, jnp.int32),
        obs=jnp.asarray(obs, jnp.float32).reshape(1),
        first_action=jnp.asarray(first_action, jnp.int32),
    )


@dataclasses.dataclass(frozen=True)
class _Probe(Environment[ProbeState, ProbeParams]):
    id: str = "probe"

    @property
    def default_params(self) -> ProbeParams:
        return ProbeParams()

    @property
    def observation_space(self) -> Box:
        return Box(low=np.full(1, -1.0, np.float32), high=np.full(1, 1.0, np.float32))

    @property
    def action_space(self) -> Discrete:
        return Discrete(2)

    def observe(self, state: ProbeState, params: ProbeParams) -> jax.Array:
        return state.obs

    def reset(self, key, params):
        state = _state(0, 0.0)
        return state.obs, state

    def _end(self, state, reward, terminated, truncated=False):
        zero = jnp.zeros((), bool)
        return (
            state.obs,
            state,
            jnp.asarray(reward, jnp.float32),
            zero | terminated,
            zero | truncated,
            {},
        )


@dataclasses.dataclass(frozen=True)
class ConstantReward(_Probe):
    """One step, reward 1 whatever is done: the value of the start converges to 1."""

    id: str = "probe/ConstantReward"

    def step(self, key, state, action, params):
        return self._end(state, 1.0, True)


@dataclasses.dataclass(frozen=True)
class ObservedReward(_Probe):
    """One step from an observation of -1 or +1 (a coin flip), rewarded with that
    observation: the value must follow the observation (V(-1) = -1, V(+1) = +1)."""

    id: str = "probe/ObservedReward"

    def reset(self, key, params):
        state = _state(0, jnp.where(jax.random.bernoulli(key), 1.0, -1.0))
        return state.obs, state

    def step(self, key, state, action, params):
        return self._end(state, state.obs[0], True)


@dataclasses.dataclass(frozen=True)
class ActionReward(_Probe):
    """One step, reward +1 for action 1 and -1 for action 0: the policy must come to pick
    action 1 (and the value to approach 1)."""

    id: str = "probe/ActionReward"

    def step(self, key, state, action, params):
        return self._end(state, jnp.where(action == 1, 1.0, -1.0), True)


@dataclasses.dataclass(frozen=True)
class DelayedReward(_Probe):
    """Two steps: step 0 (observation 0) picks an action and earns nothing; step 1
    (observation 1, whatever was picked) earns +1 if step 0's action was 1, else -1. Step 0's
    own TD error is the same for both actions (step 1 looks the same after either), so only
    step 1's TD error, carried back by GAE (lambda > 0), teaches step 0's choice."""

    id: str = "probe/DelayedReward"

    def step(self, key, state, action, params):
        first = state.time == 0
        reward = jnp.where(first, 0.0, jnp.where(state.first_action == 1, 1.0, -1.0))
        after = _state(
            state.time + 1, 1.0, jnp.where(first, action.astype(jnp.int32), state.first_action)
        )
        return self._end(after, reward, ~first)


@dataclasses.dataclass(frozen=True)
class TimeLimit(_Probe):
    """Reward 1 on every step, never terminated, truncated after `LIMIT` steps; the
    observation is always 0, so the agent cannot tell how long is left. Bootstrapped at the
    time limit, the value is the infinite discounted sum 1 / (1 - gamma); treated as a
    termination it would be the mean of the partial sums, far below it."""

    id: str = "probe/TimeLimit"
    LIMIT = 5

    def step(self, key, state, action, params):
        after = _state(state.time + 1, 0.0)
        return self._end(after, 1.0, False, after.time >= self.LIMIT)


def _coin_reset(key):
    state = _state(0, jnp.where(jax.random.bernoulli(key), 1.0, -1.0))
    return state.obs, state


@dataclasses.dataclass(frozen=True)
class MaskedReward(_Probe):
    """One step from an observation of -1 or +1 (a coin flip), Discrete(3). Action 2 is legal
    only at +1, where it pays 1; at -1 it is masked, and taking it anyway would pay 5. Actions
    0 and 1 pay 0. Under masks the best mean return is 0.5 and no episode can pay more than 1;
    a learner that ignores the mask learns to take action 2 everywhere (mean 3)."""

    id: str = "probe/MaskedReward"
    has_action_mask = True
    ILLEGAL_PAY = 5.0

    @property
    def action_space(self) -> Discrete:
        return Discrete(3)

    def reset(self, key, params):
        return _coin_reset(key)

    def action_mask(self, state, params):
        return jnp.stack([True, True, state.obs[0] > 0])

    def step(self, key, state, action, params):
        legal = state.obs[0] > 0
        reward = jnp.where(action == 2, jnp.where(legal, 1.0, self.ILLEGAL_PAY), 0.0)
        return self._end(state, reward, True)


@dataclasses.dataclass(frozen=True)
class FactoredReward(_Probe):
    """One step from an observation of -1 or +1, MultiDiscrete((3, 2)): the first dimension
    pays 1 for choosing 2, the second pays 1 for matching the observation's sign (1 at +1, 0
    at -1). Both must be learned at once, each from its own categorical: best return 2."""

    id: str = "probe/FactoredReward"

    @property
    def action_space(self) -> MultiDiscrete:
        return MultiDiscrete((3, 2))

    def reset(self, key, params):
        return _coin_reset(key)

    def step(self, key, state, action, params):
        sign = (state.obs[0] > 0).astype(jnp.int32)
        reward = (action[0] == 2).astype(jnp.float32) + (action[1] == sign).astype(jnp.float32)
        return self._end(state, reward, True)


@dataclasses.dataclass(frozen=True)
class RecallReward(_Probe):
    """Two steps: step 0 shows -1 or +1 (a coin flip) and pays nothing whatever is done;
    step 1 shows 0 and pays 1 for action 1 if the coin was +1, for action 0 if it was -1.
    Step 1's observation is the same after either coin, so only a policy that remembers step
    0 can do better than half (best return 1; without memory 0.5)."""

    id: str = "probe/RecallReward"

    def reset(self, key, params):
        coin = jnp.where(jax.random.bernoulli(key), 1.0, -1.0)
        state = _state(0, coin, (coin > 0).astype(jnp.int32))
        return state.obs, state

    def step(self, key, state, action, params):
        first = state.time == 0
        reward = jnp.where(first, 0.0, (action == state.first_action).astype(jnp.float32))
        after = _state(state.time + 1, 0.0, state.first_action)
        return self._end(after, reward, ~first)


@struct.dataclass
class GridState:
    grid: jax.Array  # [4 * 4 * 1] float32: one lit cell
    left: jax.Array  # [] bool: whether it is in the left half


@dataclasses.dataclass(frozen=True)
class GridReward(Environment[GridState, ProbeParams]):
    """One step from a 4 x 4 grid (one channel) with one random cell lit; Discrete(2): action
    1 pays 1 when the cell is in the left half, action 0 pays 1 when it is in the right. The
    observation is the env's `observation_grid`, so a CNN torso reads it as a grid."""

    id: str = "probe/GridReward"
    GRID = (4, 4, 1)

    @property
    def default_params(self) -> ProbeParams:
        return ProbeParams()

    @property
    def observation_space(self) -> Box:
        return Box(low=np.zeros(16, np.float32), high=np.ones(16, np.float32))

    @property
    def observation_grid(self) -> tuple[int, ...]:
        return self.GRID

    @property
    def action_space(self) -> Discrete:
        return Discrete(2)

    def observe(self, state, params):
        return state.grid

    def reset(self, key, params):
        cell = jax.random.randint(key, (), 0, 16)
        state = GridState(jax.nn.one_hot(cell, 16, dtype=jnp.float32), cell % 4 < 2)
        return state.grid, state

    def step(self, key, state, action, params):
        right = jnp.where(state.left, action == 1, action == 0)
        zero = jnp.zeros((), bool)
        return state.grid, state, right.astype(jnp.float32), ~zero, zero, {}


PROBES = (
    ConstantReward,
    ObservedReward,
    ActionReward,
    DelayedReward,
    TimeLimit,
    MaskedReward,
    FactoredReward,
    GridReward,
    RecallReward,
)


def registered(monkeypatch) -> None:
    """Makes every probe's id a known env id for the rest of the test."""
    from jaxppo import envs

    for probe in PROBES:
        monkeypatch.setitem(envs._REGISTRY, probe.id, probe)
