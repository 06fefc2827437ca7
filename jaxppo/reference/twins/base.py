"""What `jaxppo check` needs to know of one env's gymnasium twin: the `Twin` protocol.

A twin says how to build gymnasium's env from jaxppo's parameters, how to inject a state into
it and read one back, which (state, action) cases are worth testing, how its reset is
distributed, and how close the two sides must agree (with the reason wherever x64 cannot be
bit-exact). The parity engine (`reference.bridge`) and `jaxppo check` are generic over it:
a new env is one env module and one twin module.

States cross the border as a mapping `field -> value` (numpy float64 scalars, or `[N]`
arrays for a batch of cases), the fields named as in the jaxppo env's state dataclass and
ordered as gymnasium's `env.unwrapped.state` holds them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from jaxppo.envs.spaces import Box, Discrete, Space


class Cases(NamedTuple):
    """A batch of injected (state, action) cases."""

    states: dict[str, np.ndarray]  # field -> [N] float64
    actions: np.ndarray  # [N, *action_shape], as gymnasium takes them (float32 Box, int64 Discrete)

    @property
    def size(self) -> int:
        return int(self.actions.shape[0])


def concat_cases(*parts: Cases) -> Cases:
    """One batch of the cases of every part, in order."""
    fields = parts[0].states
    return Cases(
        {f: np.concatenate([p.states[f] for p in parts]).astype(np.float64) for f in fields},
        np.concatenate([p.actions for p in parts]),
    )


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """The largest differences from gymnasium a section accepts (absolute)."""

    state: float  # any state field, one injected step
    obs: float  # the float32 observation, one injected step (0.0: bit-identical)
    reward: float  # the reward, one injected step
    episode_state: float  # any state field, over a whole open-loop episode
    episode_reward: float  # the reward, over a whole open-loop episode


class Twin:
    """The gymnasium side of one jaxppo env (subclass per env; instances are stateless)."""

    env_id: str
    fields: tuple[str, ...]  # gymnasium's `unwrapped.state`, in its order
    # gymnasium constructor parameters that jaxppo's env shares (besides `max_episode_steps`,
    # which `gymnasium.make` takes for every env); others are refused for comparisons.
    make_kwargs: tuple[str, ...] = ()
    x64: Tolerances
    float32: Tolerances
    # Where x64 is not bit-exact, and why (shown in the check's report); "" when it is.
    exactness: str = ""
    # In float32, the share of open-loop episodes that must end on gymnasium's step with its
    # flags (a chaotic system's float32 trajectory may part from float64's; x64 needs all).
    float32_same_ends: float = 1.0
    # In float32, the share of evaluation episodes from the same injected start whose returns
    # must agree within 1e-3 (a discrete action flips where a chaotic trajectory parts).
    float32_same_returns: float = 1.0

    # --- the border --------------------------------------------------------------------------

    def inject(self, env: Any, state: Mapping[str, float]) -> None:
        """Puts `state` into gymnasium's env (`env` may be wrapped) as if it had been reached.

        Per-episode bookkeeping the env keeps besides the state is reset here, as `reset`
        would (e.g. CartPole's `steps_beyond_terminated`).
        """
        env.unwrapped.state = np.array([state[f] for f in self.fields], np.float64)

    def read(self, env: Any) -> dict[str, float]:
        """gymnasium's current state, `field -> float`."""
        values = np.asarray(env.unwrapped.state, np.float64).reshape(-1)
        return {f: float(v) for f, v in zip(self.fields, values, strict=True)}

    def wrapped_observation(self, obs: np.ndarray) -> np.ndarray:
        """What gymnasium's wrapped env returns for its core's observation `obs` (the same,
        unless a wrapper of the twin's changes it)."""
        return obs

    def observe(self, env: Any) -> np.ndarray:
        """The observation gymnasium's env would return for its current state (float32)."""
        return np.asarray(env.unwrapped.state, np.float32)

    # --- what is worth testing ---------------------------------------------------------------

    def random_cases(self, rng: np.random.Generator, n: int, params: Any) -> Cases:
        """`n` states and actions spread over (and a little beyond) the ordinary region."""
        raise NotImplementedError

    def hard_cases(self, params: Any) -> Cases:
        """The cases where a twin is most likely to differ: thresholds to the last float,
        clips, walls, wraps, actions beyond the space's bounds."""
        raise NotImplementedError

    def episode_start(self, rng: np.random.Generator, params: Any) -> dict[str, float]:
        """A start state for an open-loop episode (by default, a draw from the reset)."""
        dist = self.reset_distribution(params)
        return {
            f: float(d) if isinstance(d, int | float) else float(d.rvs(random_state=rng))
            for f, d in dist.items()
        }

    def episode_actions(self, rng: np.random.Generator, steps: int, space: Space) -> np.ndarray:
        """`[steps, *action_shape]` open-loop actions (uniform over the space, a Box's a
        quarter beyond its bounds)."""
        if isinstance(space, Discrete):
            return rng.integers(space.start, space.start + space.n, steps).astype(np.int64)
        assert isinstance(space, Box)
        span = space.high - space.low
        low, high = space.low - span / 8, space.high + span / 8
        return rng.uniform(low, high, (steps, *space.shape)).astype(space.dtype)

    def reset_distribution(self, params: Any) -> dict[str, Any]:
        """`field -> scipy.stats frozen distribution` of gymnasium's reset (a float where the
        reset sets the field to a constant)."""
        raise NotImplementedError

    def reward_tolerance(self, cases: Cases, x64: bool) -> np.ndarray | float:
        """Per-case bound on |reward - gymnasium's| (`[N]` or one number)."""
        return (self.x64 if x64 else self.float32).reward

    def float32_scale(self, cases: Cases) -> np.ndarray:
        """`[N]` factors on the float32 tolerances: where a state's own float32 spacing is
        coarser than the tolerance (an angle of 1e5 rad), the bound grows with it."""
        return np.ones(cases.size)

    def float32_knife_edges(self, next_states: Mapping[str, np.ndarray], params: Any) -> np.ndarray:
        """`[N]`: cases whose (gymnasium's) next state lies within a float32 ulp of a threshold
        the step tests. There float32 itself rounds the threshold (float32(2.4) > 2.4), so
        `terminated` (and what depends on it) may differ from gymnasium's float64 verdict in
        float32 mode; the float32 check compares those cases' states only."""
        return np.zeros(np.shape(next(iter(next_states.values()))), bool)
