"""CartPole-v1's gymnasium twin: the state `[x, ẋ, θ, θ̇]`, the thresholds to the last float."""

from __future__ import annotations

import numpy as np
from scipy import stats

from jaxppo.envs.cartpole import CartPoleParams
from jaxppo.envs.spaces import float_dtype
from jaxppo.reference.twins.base import Cases, Tolerances, Twin, concat_cases


def _around(value: float, ulps: int = 1, f32: bool = False) -> np.ndarray:
    """`value` and the `ulps` floats either side of it, in increasing order (float64s, or with
    `f32` the float32 nearest `value` and its float32 neighbours, as float64s)."""
    dtype = np.float32 if f32 else np.float64
    out = [dtype(value)]
    below = above = out[0]
    for _ in range(ulps):
        below, above = np.nextafter(below, dtype(-np.inf)), np.nextafter(above, dtype(np.inf))
        out = [below, *out, above]
    return np.array(out, np.float64)


def _f32_agrees(values: np.ndarray, threshold: float) -> np.ndarray:
    """Where a float32 state left in place is beyond `threshold` in gymnasium's float64 test
    exactly when it is beyond float32(threshold) in jaxppo's."""
    t32 = float(np.float32(threshold))
    return (np.abs(values) > threshold) == (np.abs(values) > t32)


def _grid(**axes) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Every combination of the values of `x, x_dot, theta, theta_dot, action`."""
    names = ("x", "x_dot", "theta", "theta_dot", "action")
    mesh = np.meshgrid(*(np.asarray(axes[k], np.float64) for k in names), indexing="ij")
    flat = [m.reshape(-1) for m in mesh]
    return dict(zip(names[:4], flat[:4], strict=True)), flat[4].astype(np.int64)


# Random-action episodes from gymnasium's resets (≤ 113 steps seen): float32 drift ≤ 1.8e-4
# over 5,000 of them, every termination on gymnasium's step. A 500-step balancing episode
# replayed open loop in float32 diverges (bang-bang control amplifies rounding) and ends early:
# only x64 replays whole 500-step episodes (bit for bit).
EPISODE_F32 = 5e-4


class CartPoleTwin(Twin):
    env_id = "CartPole-v1"
    fields = ("x", "x_dot", "theta", "theta_dot")
    make_kwargs = ("sutton_barto_reward",)
    # Bit-identical under x64: next state, observation, reward and terminated (measured over
    # 50,000 random + 1,456 hard cases in both reward modes, 5,000 random-action episodes and
    # 10 balancing episodes of 500 steps, params traced or closed over).
    x64 = Tolerances(state=0.0, obs=0.0, reward=0.0, episode_state=0.0, episode_reward=0.0)
    # float32: one step is within ~1 float32 ulp of the case's magnitude (`float32_scale`:
    # 1.06e-7 relative seen over 20,000 random cases, 1.41e-7 with the hard cases);
    # `terminated` and the reward are identical on these cases, whose float32 hard cases leave
    # out the sliver between a threshold and its float32 (`float32_knife_edges`).
    float32 = Tolerances(
        state=2.5e-7, obs=2.5e-7, reward=0.0, episode_state=EPISODE_F32, episode_reward=0.0
    )
    exactness = ""

    def inject(self, env, state) -> None:
        super().inject(env, state)
        # As reset: the next termination is the episode's first (reward 1.0, or -1.0).
        env.unwrapped.steps_beyond_terminated = None

    def random_cases(self, rng: np.random.Generator, n: int, params: CartPoleParams) -> Cases:
        """Three quarters over the region an episode lives in (a little beyond both
        thresholds), a quarter far outside it (|θ| up to π, velocities up to 50)."""
        x_max, theta_max = (
            1.1 * float(params.x_threshold),
            1.25 * float(params.theta_threshold_radians),
        )
        near = n - n // 4
        far = n - near
        states = {
            "x": np.concatenate([rng.uniform(-x_max, x_max, near), rng.uniform(-5, 5, far)]),
            "x_dot": np.concatenate([rng.uniform(-3, 3, near), rng.uniform(-50, 50, far)]),
            "theta": np.concatenate(
                [rng.uniform(-theta_max, theta_max, near), rng.uniform(-np.pi, np.pi, far)]
            ),
            "theta_dot": np.concatenate([rng.uniform(-4, 4, near), rng.uniform(-50, 50, far)]),
        }
        return Cases(states, rng.integers(0, 2, n).astype(np.int64))

    def hard_cases(self, params: CartPoleParams) -> Cases:
        """The termination thresholds to the last float, steps that land on them, both
        actions, large velocities and angles.

        - `x` at ±x_threshold and one float either side with `ẋ = 0` (so the step leaves `x`
          unchanged and `terminated` tests exactly that float; ±0.0 both);
        - `θ` at ±θ_threshold and one float either side with `θ̇ = 0`; both at once;
        - starts three floats either side of `threshold - τ·velocity` (velocity ±1), so the
          step's own rounding decides whether the new state crosses;
        - large velocities (up to 1e15: θ̇², the next state and its float32 observation
          stay finite) and angles (±π/2, ±π, 1e4).

        "Float" is the precision jaxppo runs in (`float_dtype()`). In float32 the threshold
        itself rounds (float32(2.4) = 2.4000000954 > 2.4), so a state in between (the float32
        nearest the threshold, a step landing there) terminates in gymnasium's float64 test and
        not in jaxppo's: in float32 those cases are left out (`float32_knife_edges` marks them).
        """
        f32 = np.dtype(float_dtype()) == np.float32
        tau = float(params.tau)
        xt, tt = float(params.x_threshold), float(params.theta_threshold_radians)
        actions = [0, 1]
        x_edges = np.concatenate([_around(xt, f32=f32), _around(-xt, f32=f32)])
        t_edges = np.concatenate([_around(tt, f32=f32), _around(-tt, f32=f32)])
        if f32:
            x_edges = x_edges[_f32_agrees(x_edges, xt)]
            t_edges = t_edges[_f32_agrees(t_edges, tt)]
        parts = [
            _grid(x=x_edges, x_dot=[0.0, -0.0], theta=[0.0, 0.1], theta_dot=[0.0], action=actions),
            _grid(x=[0.0, 1.0], x_dot=[0.0, 1.0], theta=t_edges, theta_dot=[0.0], action=actions),
            _grid(x=x_edges, x_dot=[0.0], theta=t_edges, theta_dot=[0.0], action=actions),
        ]
        for v in (1.0, -1.0):  # land on the threshold from inside or outside
            for t, pos, vel in ((xt, "x", "x_dot"), (tt, "theta", "theta_dot")):
                starts = np.concatenate(
                    [_around(t - tau * v, 3, f32=f32), _around(-t - tau * v, 3, f32=f32)]
                )
                if f32:  # gymnasium's float64 landing `start + τ·v`, and jaxppo's float32 one
                    landed = starts + tau * v
                    ours = (starts.astype(np.float32) + np.float32(tau) * np.float32(v)).astype(
                        np.float64
                    )
                    keep = (np.abs(landed) > t) == (np.abs(ours) > float(np.float32(t)))
                    starts = starts[keep]
                axes = {"x": [0.0], "x_dot": [0.0], "theta": [0.0], "theta_dot": [0.0]}
                axes[pos], axes[vel] = starts, [v]
                parts.append(_grid(**axes, action=actions))
        big = [0.0, 1e3, -1e3, 1e6, -1e6, 1e12, -1e15]
        parts.append(
            _grid(
                x=[0.0, 2.0],
                x_dot=big,
                theta=[0.0, 0.2, -np.pi / 2, np.pi, -np.pi, 1e4],
                theta_dot=big,
                action=actions,
            )
        )
        return concat_cases(*(Cases(states, action) for states, action in parts))

    def float32_scale(self, cases: Cases) -> np.ndarray:
        """`[N]`: the magnitude a case's float32 rounding scales with (float32 tolerances are
        multiplied by it): its largest state field, or `1e-3·θ̇²` (the centrifugal term that
        dominates the next θ̇ for large θ̇), at least 1."""
        s = cases.states
        largest = np.max([np.abs(s[f]) for f in self.fields], axis=0)
        return np.maximum(1.0, np.maximum(largest, 1e-3 * np.square(s["theta_dot"])))

    def float32_knife_edges(self, next_states: dict, params: CartPoleParams) -> np.ndarray:
        """`[N]`: where gymnasium's next state is within one float32 ulp of a threshold. In
        float32 the thresholds themselves round (float32(2.4) = 2.4000000954 > 2.4), so there
        `terminated` (and the Sutton-Barto reward) may differ from gymnasium's float64 test."""
        out = np.zeros(np.shape(next_states["x"]), bool)
        for f, t in (("x", params.x_threshold), ("theta", params.theta_threshold_radians)):
            t = float(t)
            out |= np.abs(np.abs(next_states[f]) - t) <= np.spacing(np.float32(t))
        return out

    def reset_distribution(self, params: CartPoleParams) -> dict:
        # Every field ~ U(reset_low, reset_high) (gymnasium's default -0.05, 0.05).
        low, high = float(params.reset_low), float(params.reset_high)
        return {f: stats.uniform(low, high - low) for f in self.fields}
