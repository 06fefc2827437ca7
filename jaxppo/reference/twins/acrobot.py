"""Acrobot-v1's gymnasium twin: the state `[θ1, θ2, θ̇1, θ̇2]`, the wraps, clips and the
termination height to the last float."""

from __future__ import annotations

import functools

import numpy as np
from scipy import stats

from jaxppo.envs.acrobot import AcrobotParams
from jaxppo.reference.twins.base import Cases, Tolerances, Twin, concat_cases

FIELDS = ("theta1", "theta2", "dtheta1", "dtheta2")


def _around(value: float, ulps: int = 1) -> np.ndarray:
    """`value` and the `ulps` float64s either side of it, in increasing order."""
    out = [value]
    below = above = value
    for _ in range(ulps):
        below, above = np.nextafter(below, -np.inf), np.nextafter(above, np.inf)
        out = [below, *out, above]
    return np.array(out, np.float64)


def _grid(**axes) -> Cases:
    """Every combination of the values of `theta1, theta2, dtheta1, dtheta2, action`."""
    names = (*FIELDS, "action")
    mesh = np.meshgrid(*(np.asarray(axes[k], np.float64) for k in names), indexing="ij")
    flat = [m.reshape(-1) for m in mesh]
    return Cases(dict(zip(FIELDS, flat[:4], strict=True)), flat[4].astype(np.int64))


def _gymnasium_step(state: tuple[float, ...], action: int) -> tuple[np.ndarray, bool]:
    """gymnasium's own next state and `terminated` from `state` (its unwrapped env)."""
    env = _gymnasium_env()
    env.state = np.array(state, np.float64)
    _, _, terminated, _, _ = env.step(action)
    return np.asarray(env.state, np.float64), bool(terminated)


@functools.cache
def _gymnasium_env():
    from gymnasium.envs.classic_control.acrobot import AcrobotEnv

    env = AcrobotEnv()
    env.reset(seed=0)
    return env


def _flip(outcome, lo: float, hi: float) -> tuple[float, float] | None:
    """Adjacent float64s `(a, b)` between `lo` and `hi` where `outcome(x)` (a bool) changes,
    by bisection; None when it does not change between the ends."""
    at_lo = outcome(lo)
    if at_lo == outcome(hi):
        return None
    while True:
        mid = lo + (hi - lo) / 2
        if mid in (lo, hi):
            return lo, hi
        if outcome(mid) == at_lo:
            lo = mid
        else:
            hi = mid


class AcrobotTwin(Twin):
    env_id = "Acrobot-v1"
    fields = FIELDS
    make_kwargs = ()
    # Bit-identical under x64 (CPU): next state, observation, reward and terminated, measured
    # over 100,000 random cases, the hard cases and whole episodes (open-loop random actions
    # and an energy-pumping policy that terminates).
    x64 = Tolerances(state=0.0, obs=0.0, reward=0.0, episode_state=0.0, episode_reward=0.0)
    # float32: one RK4 step of dt = 0.2 is badly conditioned at high speed (at |θ̇2| ≈ 9π
    # the next θ̇2 moves 12,000× any change of θ2), so float32's roundings of the stages grow
    # to 5.4e-3 (largest of 100,000 random cases; ≤ 4e-7 near rest); times `float32_scale`
    # for huge input angles. A next angle within float32 error of ±π may wrap to the other
    # end and a height within it of the bar may (not) terminate: `float32_knife_edges`.
    # Over 500 chaotic steps float32 trajectories decorrelate entirely, so the episode bounds
    # say only "the same range": velocities ≤ 2·max_vel_2 apart, every step's reward -1 or 0.
    float32 = Tolerances(
        state=8e-3, obs=8e-3, reward=0.0, episode_state=2 * 9 * np.pi, episode_reward=1.0
    )
    # The float32 knife edges' half-width: 2.5× the largest float32 angle error of a step
    # (4.1e-5 over 100,000 random cases), and the height's, which moves at most 3× as fast.
    # Open-loop float32 episodes part from float64's (the double pendulum is chaotic): 49 of
    # `jaxppo check`'s 50 ended on gymnasium's step, 94 of 100 closed-loop pumping episodes.
    float32_same_ends = 0.9
    # The same in closed loop: 93 of 100 evaluation episodes of a trained policy from the same
    # injected starts scored alike in float32 (x64: all, bit for bit).
    float32_same_returns = 0.85
    float32_angle_band = 1e-4
    float32_height_band = 3e-4
    exactness = ""

    def observe(self, env) -> np.ndarray:
        """gymnasium's `_get_ob`: `[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]` as float32."""
        s = np.asarray(env.unwrapped.state, np.float64)
        return np.array(
            [np.cos(s[0]), np.sin(s[0]), np.cos(s[1]), np.sin(s[1]), s[2], s[3]], np.float32
        )

    def random_cases(self, rng: np.random.Generator, n: int, params: AcrobotParams) -> Cases:
        """Three quarters over the whole reachable box (angles a little beyond ±π, so the
        input itself needs no wrap only mostly; velocities 10% beyond their bounds), a quarter
        near the hanging rest where episodes start."""
        v1, v2 = float(params.max_vel_1), float(params.max_vel_2)
        wide = n - n // 4
        near = n - wide
        reach = np.pi + 0.5

        def draw(bound_wide, bound_near):
            return np.concatenate(
                [
                    rng.uniform(-bound_wide, bound_wide, wide),
                    rng.uniform(-bound_near, bound_near, near),
                ]
            )

        states = {
            "theta1": draw(reach, 0.5),
            "theta2": draw(reach, 0.5),
            "dtheta1": draw(1.1 * v1, 1.0),
            "dtheta2": draw(1.1 * v2, 1.0),
        }
        return Cases(states, rng.integers(0, 3, n).astype(np.int64))

    def hard_cases(self, params: AcrobotParams) -> Cases:
        """The places where a twin is most likely to differ, each with all three actions.

        - θ̇1 at ±max_vel_1 and θ̇2 at ±max_vel_2 exactly and one float either side (inputs
          already at, inside and beyond the clip);
        - angles at ±π and one float either side, ±2π, ±3π, large (±20, ±1e3, 6e3: `wrap`'s
          loop runs up to ~950 times) and 0;
        - pairs of adjacent float64 starts, found by bisection on gymnasium's own step, where
          the next state (a) switches from alive to terminated, (b) wraps past +π or -π (θ1
          and θ2), (c) reaches a velocity clip (±max_vel_1, ±max_vel_2) — each pair with one
          more float either side.

        The bisections run gymnasium's default physics, so for other `params` those are
        merely near the thresholds.
        """
        v1, v2 = float(params.max_vel_1), float(params.max_vel_2)
        actions = [0, 1, 2]
        vel1 = np.concatenate([_around(v1), _around(-v1), [0.0, 3.0]])
        vel2 = np.concatenate([_around(v2), _around(-v2), [0.0, -5.0]])
        edges = np.concatenate([_around(np.pi), _around(-np.pi)])
        angles = np.concatenate(
            [edges, np.array([2, -2, 3, -3]) * np.pi, [0.0, 1.0, 20.0, -20.0, 1e3, -1e3, 6e3]]
        )
        parts = [
            _grid(
                theta1=[0.0, 2.0, -np.pi],
                theta2=[0.0, np.pi / 2],
                dtheta1=vel1,
                dtheta2=vel2,
                action=actions,
            ),
            _grid(theta1=angles, theta2=angles, dtheta1=[0.0, 1.0], dtheta2=[0.0], action=actions),
            _crossings(actions),
        ]
        return concat_cases(*parts)

    def float32_scale(self, cases: Cases) -> np.ndarray:
        """`[N]`: at least 1, and `|θ|/2π` for an input angle of many turns, which `wrap`'s
        loop takes back to [-π, π] one float32-rounded `2π` at a time."""
        s = cases.states
        turns = np.maximum(np.abs(s["theta1"]), np.abs(s["theta2"])) / (2 * np.pi)
        return np.maximum(1.0, turns)

    def float32_knife_edges(self, next_states: dict, params: AcrobotParams) -> np.ndarray:
        """`[N]`: where gymnasium's next state is within float32 error of a discontinuity of
        the step: an angle at ±π (float32 may wrap it to the other end, 2π away, the same
        angle) or the height `-cos θ1 - cos(θ2 + θ1)` at the bar 1.0 (`terminated` and the
        reward may differ)."""
        t1, t2 = np.asarray(next_states["theta1"]), np.asarray(next_states["theta2"])
        near_pi = (np.abs(np.abs(t1) - np.pi) <= self.float32_angle_band) | (
            np.abs(np.abs(t2) - np.pi) <= self.float32_angle_band
        )
        height = -np.cos(t1) - np.cos(t2 + t1)
        return near_pi | (np.abs(height - 1.0) <= self.float32_height_band)

    def reset_distribution(self, params: AcrobotParams) -> dict:
        # Every field ~ U(reset_low, reset_high) (gymnasium's default -0.1, 0.1), stored as
        # float32 by both sides (a rounding far below what a KS test resolves).
        low, high = float(params.reset_low), float(params.reset_high)
        return {f: stats.uniform(low, high - low) for f in self.fields}


@functools.cache
def _crossings_cached(actions: tuple[int, ...]) -> Cases:
    pi, v1, v2 = np.pi, 4 * np.pi, 9 * np.pi
    # (varied field, its range, the other fields, what flips): `index` picks the next-state
    # field the outcome reads.
    searches = [
        # termination: the free end crosses the bar (-cos θ1 - cos(θ1 + θ2) = 1).
        ("theta1", (1.6, 2.4), {"theta2": 0.0, "dtheta1": 1.0, "dtheta2": 0.0}, "terminated"),
        ("theta1", (-2.4, -1.6), {"theta2": 0.0, "dtheta1": -1.0, "dtheta2": 0.0}, "terminated"),
        ("theta1", (1.0, 2.2), {"theta2": 0.5, "dtheta1": 2.0, "dtheta2": 1.0}, "terminated"),
        ("theta2", (-1.5, 0.5), {"theta1": 2.2, "dtheta1": 0.0, "dtheta2": 1.0}, "terminated"),
        # wraps: the new angle passes ±π.
        ("theta1", (pi - 0.9, pi), {"theta2": 0.0, "dtheta1": 2.0, "dtheta2": 0.0}, 0),
        ("theta1", (-pi, -pi + 0.9), {"theta2": 0.0, "dtheta1": -2.0, "dtheta2": 0.0}, 0),
        ("theta2", (pi - 1.5, pi), {"theta1": 0.0, "dtheta1": 0.0, "dtheta2": 4.0}, 1),
        ("theta2", (-pi, -pi + 1.5), {"theta1": 0.0, "dtheta1": 0.0, "dtheta2": -4.0}, 1),
        # clips: the new velocity reaches ±max_vel.
        ("dtheta1", (v1 - 4, v1 + 1), {"theta1": 1.0, "theta2": 0.0, "dtheta2": 0.0}, 2),
        ("dtheta1", (-v1 - 1, -v1 + 4), {"theta1": -1.0, "theta2": 0.0, "dtheta2": 0.0}, 2),
        ("dtheta2", (12.9, 20.9), {"theta1": -2.13, "theta2": 2.95, "dtheta1": 0.39}, 3),
        ("dtheta2", (-20.9, -12.9), {"theta1": 2.13, "theta2": -2.95, "dtheta1": -0.39}, 3),
    ]
    rows, acts = [], []
    for field, (lo, hi), others, what in searches:
        for action in actions:

            def start(x, field=field, others=others):
                values = {**others, field: x}
                return tuple(values[f] for f in FIELDS)

            def outcome(x, start=start, action=action, what=what):
                nxt, terminated = _gymnasium_step(start(x), action)
                if what == "terminated":
                    return terminated
                if what in (0, 1):  # wrapped: the sign flips
                    return bool(nxt[what] > 0)
                return bool(abs(nxt[what]) >= (v1 if what == 2 else v2))  # clipped

            pair = _flip(outcome, lo, hi)
            if pair is None:
                continue
            for x in (np.nextafter(pair[0], -np.inf), *pair, np.nextafter(pair[1], np.inf)):
                rows.append(start(float(x)))
                acts.append(action)
    values = np.array(rows, np.float64).reshape(-1, 4)
    return Cases({f: values[:, i].copy() for i, f in enumerate(FIELDS)}, np.array(acts, np.int64))


def _crossings(actions) -> Cases:
    """The bisected pairs of `hard_cases` (cached: ~2,000 gymnasium steps to find)."""
    cases = _crossings_cached(tuple(actions))
    return Cases({f: v.copy() for f, v in cases.states.items()}, cases.actions.copy())
