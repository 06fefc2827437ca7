"""The gymnasium twins of MountainCar-v0 and MountainCarContinuous-v0: the state
`[position, velocity]`, the wall, the clips and the goal to the last float."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium
import numpy as np
from scipy import stats

from jaxppo.envs.mountain_car import MountainCarContinuousParams, MountainCarParams
from jaxppo.reference.twins.base import Cases, Tolerances, Twin, concat_cases

FIELDS = ("position", "velocity")


def _around(value: float, ulps: int, dtype=np.float64) -> np.ndarray:
    """`value` and the `ulps` floats of `dtype` either side of it, in increasing order."""
    value = dtype(value)
    out = [value]
    below = above = value
    for _ in range(ulps):
        below, above = np.nextafter(below, dtype(-np.inf)), np.nextafter(above, dtype(np.inf))
        out = [below, *out, above]
    return np.array(out, np.float64)


def _grid(positions, velocities, actions: np.ndarray) -> Cases:
    """Every combination of the positions, velocities and actions (`[K, ...]`)."""
    positions, velocities = np.asarray(positions, np.float64), np.asarray(velocities, np.float64)
    p, v, k = np.meshgrid(positions, velocities, np.arange(len(actions)), indexing="ij")
    return Cases({"position": p.ravel(), "velocity": v.ravel()}, actions[k.ravel()])


def _first_true(predicate: Callable[[float], bool], lo: float, hi: float, dtype) -> float | None:
    """The smallest float of `dtype` in `(lo, hi]` where `predicate` holds, given that it
    flips once in between (bisection to the last float); None if it fails at `hi` or holds
    at `lo` (parameters for which that threshold is out of this bracket's reach)."""
    lo, hi = dtype(lo), dtype(hi)
    if predicate(float(lo)) or not predicate(float(hi)):
        return None
    while True:
        mid = dtype((np.float64(lo) + np.float64(hi)) / 2)
        if mid in (lo, hi):
            return float(hi)
        if predicate(float(mid)):
            hi = mid
        else:
            lo = mid


class _Oracle:
    """gymnasium's own step from an injected state (float64 as a reset leaves it, or float32
    as a step does): how the hard cases find the last float before each threshold."""

    def __init__(self, env_id: str, goal_velocity: float, state_dtype):
        self.env = gymnasium.make(env_id, goal_velocity=goal_velocity).unwrapped
        self.env.reset(seed=0)
        self.dtype = state_dtype

    def __call__(self, position: float, velocity: float, action) -> tuple[float, float, bool]:
        self.env.state = np.array([position, velocity], self.dtype)
        _, _, terminated, _, _ = self.env.step(action)
        p, v = np.asarray(self.env.state, np.float64)
        return float(p), float(v), bool(terminated)


def _edges_of_one_action(oracle: _Oracle, one: np.ndarray, params, dtype) -> list[Cases]:
    """The cases three floats around each threshold that one action's step meets (see
    `mountain_car_hard_cases`); a threshold out of reach for these parameters is left out."""
    action = one[0]
    lo, speed = float(params.min_position), float(params.max_speed)
    goal, goal_v = float(params.goal_position), float(params.goal_velocity)
    faster, past = goal_v + 0.01, goal + 0.02

    def terminated_from_below(p: float) -> bool:
        return oracle(p, faster, action)[2]

    def terminated_past_the_goal(v: float) -> bool:
        return oracle(past, v, action)[2]

    def clipped_past_the_goal(v: float) -> bool:
        return oracle(past, v, action)[1] >= speed

    # The wall: from (min_position, 0) the step's velocity is the increment itself.
    _, increment, _ = oracle(lo, 0.0, action)
    parts = [_grid([lo], _around(-increment, 3, dtype), one)]
    # The goal position, reached from below a little faster than the goal velocity.
    p_star = _first_true(terminated_from_below, goal - 0.05, goal, dtype)
    if p_star is not None:
        parts.append(_grid(_around(p_star, 3, dtype), [faster], one))
    # The goal velocity, from a position past the goal.
    v_star = _first_true(terminated_past_the_goal, goal_v - 0.01, goal_v + 0.01, dtype)
    if v_star is not None:
        parts.append(_grid([past], _around(v_star, 3, dtype), one))
    # A step that lands on +max_speed past the goal (the clip meets the goal test).
    v_clip = _first_true(clipped_past_the_goal, speed - 0.01, speed + 0.01, dtype)
    if v_clip is not None:
        parts.append(_grid([past], _around(v_clip, 3, dtype), one))
    return parts


def mountain_car_hard_cases(
    env_id: str, params, actions: np.ndarray, state_dtype=np.float64
) -> Cases:
    """The hard cases of either car, for every action in `actions` (`[K, ...]`):

    - the left wall: position at `min_position` (and one float either side) with velocities
      that push into it (-max_speed, -0.01, -1e-300, the smallest subnormal), ±0.0 and
      positive ones; and, per action, the velocities three floats around the one whose step
      ends at velocity 0 exactly, so the new velocity is 0, a tiny negative or a tiny positive
      number at the wall;
    - the goal: per action, the start positions three floats around the last one whose step
      does not reach `goal_position` (velocity `goal_velocity + 0.01`), and the start
      velocities three floats around the last one whose step ends below `goal_velocity`
      (position just past the goal);
    - the speed clip: velocities at, one float inside and beyond ±max_speed, and per action
      three floats around the start velocity whose step (past the goal) lands on +max_speed;
    - the right end: positions at and just below `max_position` with positive velocities.

    `state_dtype` is the dtype of the state gymnasium starts from (float32 for states a step
    left, which is how the continuous car computes): the cases are floats of that dtype.
    """
    dtype = np.dtype(state_dtype).type
    oracle = _Oracle(env_id, float(params.goal_velocity), state_dtype)
    lo, hi = float(params.min_position), float(params.max_position)
    speed, goal = float(params.max_speed), float(params.goal_position)
    tiny = float(np.finfo(dtype).smallest_subnormal)
    parts = [
        _grid(
            _around(lo, 1, dtype),
            [-speed, -0.01, -1e-30 if dtype is np.float32 else -1e-300, -tiny, -0.0, 0.0, tiny],
            actions,
        ),
        _grid(
            [-1.0, -0.5, 0.0, goal + 0.01, goal + 0.02],
            [speed, -speed, *_around(speed, 1, dtype)[:1], *-_around(speed, 1, dtype)[:1]]
            + [speed + 1e-3, -speed - 1e-3, 1.5 * speed, -1.5 * speed],
            actions,
        ),
        _grid(_around(hi, 1, dtype)[:2], [0.0, 0.01, speed], actions),
    ]
    for k in range(len(actions)):
        parts += _edges_of_one_action(oracle, actions[k : k + 1], params, dtype)
    return concat_cases(*parts)


def _random_states(rng: np.random.Generator, n: int, params) -> dict[str, np.ndarray]:
    """Nine tenths over the region an episode lives in, a tenth a little beyond it."""
    lo, hi, speed = float(params.min_position), float(params.max_position), float(params.max_speed)
    near = n - n // 10
    far = n - near
    margin = 0.1 * (hi - lo)
    return {
        "position": np.concatenate(
            [rng.uniform(lo, hi, near), rng.uniform(lo - margin, hi + margin, far)]
        ),
        "velocity": np.concatenate(
            [rng.uniform(-speed, speed, near), rng.uniform(-1.5 * speed, 1.5 * speed, far)]
        ),
    }


def _reset_distribution(defaults) -> dict:
    # gymnasium's default bounds (its reset options are not make kwargs); velocity 0.
    low, high = float(defaults.reset_low), float(defaults.reset_high)
    return {"position": stats.uniform(low, high - low), "velocity": 0.0}


def float32_knife_edges(next_states: dict, params) -> np.ndarray:
    """`[N]`: where gymnasium's next state is within one float32 ulp of a threshold it tests
    (the goal, the wall, the speed clip). float32 rounds the thresholds themselves
    (float32(0.45) < 0.45), so there `terminated`, the wall and the clips may differ from
    gymnasium's float64 arithmetic (the first step after a reset)."""
    out = np.zeros(np.shape(next_states["position"]), bool)
    for field, thresholds in (
        ("position", (params.goal_position, params.min_position, params.max_position)),
        ("velocity", (params.goal_velocity, params.max_speed, -params.max_speed)),
    ):
        for t in thresholds:
            t = float(t)
            spacing = max(np.spacing(np.float32(abs(t))), np.spacing(np.float32(0.07)))
            out |= np.abs(next_states[field] - t) <= spacing
    return out


class MountainCarTwin(Twin):
    env_id = "MountainCar-v0"
    fields = FIELDS
    make_kwargs = ("goal_velocity",)
    # Bit-identical under x64: next state, observation, reward and terminated.
    x64 = Tolerances(state=0.0, obs=0.0, reward=0.0, episode_state=0.0, episode_reward=0.0)
    # One float32 step against gymnasium's float64 one: half a float32 ulp of |position| ≤ 1.2
    # (6.23e-8 measured), one ulp in the observation; 200 steps drift to 2.7e-7 (20 episodes).
    float32 = Tolerances(state=7e-8, obs=1.2e-7, reward=0.0, episode_state=1e-6, episode_reward=0.0)
    exactness = ""

    def random_cases(self, rng: np.random.Generator, n: int, params: MountainCarParams) -> Cases:
        return Cases(_random_states(rng, n, params), rng.integers(0, 3, n).astype(np.int64))

    def hard_cases(self, params: MountainCarParams) -> Cases:
        """`mountain_car_hard_cases` for the three actions."""
        return mountain_car_hard_cases(self.env_id, params, np.arange(3, dtype=np.int64))

    def reset_distribution(self, params: MountainCarParams) -> dict:
        return _reset_distribution(MountainCarParams())

    def float32_knife_edges(self, next_states: dict, params: MountainCarParams) -> np.ndarray:
        return float32_knife_edges(next_states, params)


# Forces inside, on and beyond the bounds, to the last float32 (gymnasium clips the force but
# not the reward's penalty).
CONTINUOUS_ACTIONS = np.array(
    [
        -10.0,
        -1.5,
        -np.nextafter(np.float32(1), np.float32(2)),
        -1.0,
        -np.nextafter(np.float32(1), np.float32(0)),
        -0.5,
        -1e-30,
        0.0,
        1e-30,
        0.3,
        np.nextafter(np.float32(1), np.float32(0)),
        1.0,
        np.nextafter(np.float32(1), np.float32(2)),
        1.5,
        10.0,
    ],
    np.float32,
)[:, None]


class MountainCarContinuousTwin(Twin):
    """gymnasium's float64 state after a reset (what `inject` writes: jaxppo's `time == 0`);
    the float32 state its step leaves is covered by `hard_cases(params, np.float32)`."""

    env_id = "MountainCarContinuous-v0"
    fields = FIELDS
    make_kwargs = ("goal_velocity",)
    # Bit-identical under x64: next state, observation, reward and terminated, from float64
    # (reset) and float32 (stepped) states.
    x64 = Tolerances(state=0.0, obs=0.0, reward=0.0, episode_state=0.0, episode_reward=0.0)
    # One float32 step (cos(3x) in float32): a float32 ulp of the position (1.19e-7
    # measured); the reward half a float32 ulp of 100 + 0.1·a² (3.79e-6 measured); 999 steps
    # drift to 6.6e-6 (40 episodes) and 2.5e-5 (`jaxppo check`'s 50).
    float32 = Tolerances(
        state=1.2e-7, obs=1.2e-7, reward=3.9e-6, episode_state=1e-4, episode_reward=4e-6
    )
    exactness = ""

    def random_cases(
        self, rng: np.random.Generator, n: int, params: MountainCarContinuousParams
    ) -> Cases:
        lo, hi = float(params.min_action), float(params.max_action)
        span = hi - lo
        actions = rng.uniform(lo - span / 8, hi + span / 8, (n, 1)).astype(np.float32)
        return Cases(_random_states(rng, n, params), actions)

    def hard_cases(self, params: MountainCarContinuousParams, state_dtype=np.float64) -> Cases:
        """`mountain_car_hard_cases` for `CONTINUOUS_ACTIONS`; `state_dtype=np.float32` gives
        the cases of a stepped (float32) state, injected with `inject_float32`."""
        return mountain_car_hard_cases(self.env_id, params, CONTINUOUS_ACTIONS, state_dtype)

    def inject_float32(self, env, state) -> None:
        """Injects `state` as gymnasium's step leaves it: a float32 array (jaxppo's
        `time > 0`), from which gymnasium computes its next step in float32."""
        env.unwrapped.state = np.array([state[f] for f in self.fields], np.float32)

    def reset_distribution(self, params: MountainCarContinuousParams) -> dict:
        return _reset_distribution(MountainCarContinuousParams())

    def float32_knife_edges(
        self, next_states: dict, params: MountainCarContinuousParams
    ) -> np.ndarray:
        return float32_knife_edges(next_states, params)
