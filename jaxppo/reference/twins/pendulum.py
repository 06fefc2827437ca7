"""Pendulum-v1's gymnasium twin: the state `[θ, θ̇]`, the hard cases of its dynamics."""

from __future__ import annotations

import numpy as np
from scipy import stats

from jaxppo.envs.pendulum import PendulumParams
from jaxppo.reference.twins.base import Cases, Tolerances, Twin, concat_cases


class PendulumTwin(Twin):
    env_id = "Pendulum-v1"
    fields = ("theta", "theta_dot")
    make_kwargs = ("g",)
    # The state and observation are bit-identical; the reward is within two float32 ulps of
    # 0.001·u² (`reward_tolerance`), episodes within 1e-9.
    x64 = Tolerances(state=0.0, obs=0.0, reward=9.3e-10, episode_state=1e-9, episode_reward=1e-9)
    # 200 chaotic steps amplify float32 rounding: the episode bound is a drift bound.
    float32 = Tolerances(state=1e-5, obs=1e-5, reward=1e-4, episode_state=1e-2, episode_reward=1.0)
    exactness = (
        "the reward: gymnasium squares numpy scalars (`u**2`) with libm's powf, which is not "
        "correctly rounded in near-ties; jaxppo multiplies (correctly rounded), so the reward "
        "may differ by up to two float32 ulps of 0.001·u² (≤ 9.3e-10); state and observation "
        "are bit-identical"
    )

    def observe(self, env) -> np.ndarray:
        theta, theta_dot = env.unwrapped.state
        return np.array([np.cos(theta), np.sin(theta), theta_dot], np.float32)

    def random_cases(self, rng: np.random.Generator, n: int, params: PendulumParams) -> Cases:
        speed, torque = float(params.max_speed), float(params.max_torque)
        return Cases(
            {
                "theta": rng.uniform(-2 * np.pi, 2 * np.pi, n),
                "theta_dot": rng.uniform(-speed, speed, n),
            },
            rng.uniform(-1.25 * torque, 1.25 * torque, (n, 1)).astype(np.float32),
        )

    def hard_cases(self, params: PendulumParams) -> Cases:
        """Actions beyond ±max_torque (clipped), |θ̇| at and just below max_speed (the speed
        clip), θ at multiples of π (where `angle_normalize` wraps), |θ| ≫ 2π (never wrapped)."""
        speed, torque = float(params.max_speed), float(params.max_torque)
        below = np.nextafter(speed, 0.0)
        speeds = np.array([speed, -speed, below, -below, speed - 1e-3, -speed + 1e-3, 0.0])
        angles = np.concatenate([np.arange(-6, 7) * np.pi, [1e3, -1e3, 12345.678, -98765.4321]])
        actions = torque * np.array([-5.0, -1.25, -1.0, -0.5, 0.0, 0.5, 1.0, 1.25, 5.0])
        grid = np.stack(np.meshgrid(angles, speeds, actions, indexing="ij")).reshape(3, -1)
        return concat_cases(
            Cases(
                {"theta": grid[0], "theta_dot": grid[1]},
                grid[2].astype(np.float32)[:, None],
            )
        )

    def reset_distribution(self, params: PendulumParams) -> dict:
        # gymnasium's default bounds (its reset options are not make kwargs).
        ref = PendulumParams()
        return {
            "theta": stats.uniform(-ref.x_init, 2 * ref.x_init),
            "theta_dot": stats.uniform(-ref.y_init, 2 * ref.y_init),
        }

    def reward_tolerance(self, cases: Cases, x64: bool) -> np.ndarray | float:
        """Under x64: two float32 ulps of `0.001·u²` per case (gymnasium's powf), plus the
        float64 `pow` of the other two squares (≲ 1e-14)."""
        if not x64:
            return self.float32.reward * self.float32_scale(cases)
        u = np.clip(np.asarray(cases.actions, np.float32)[..., 0], -2.0, 2.0)
        torque_cost = np.float32(0.001) * (u * u)
        return 2.0 * np.spacing(torque_cost).astype(np.float64) + 1e-13

    def float32_scale(self, cases: Cases) -> np.ndarray:
        # float32's spacing near θ = 1e5 is itself larger than 1e-5.
        return np.maximum(1.0, np.abs(cases.states["theta"]) / (2 * np.pi))
