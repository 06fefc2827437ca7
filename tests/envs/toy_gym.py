"""Two small gymnasium envs written here, as a user's package would: importing this module
registers them (`gym:tests.envs.toy_gym:jaxppo-test/Corridor-v0`), and `Drift` is also
trained as an unregistered class (`--env-entry-point tests.envs.toy_gym:Drift`).

* `Corridor`: cells 0..length-1, start in the middle, Discrete(2) steps left or right;
  reaching the right end pays +1 and terminates, each step costs 0.01; the registry's time
  limit (40 steps) truncates. Observations are a Dict (the cell, one-hot, and the steps
  taken), so they reach jaxppo only through flattening.
* `Drift`: a point on [-1, 1] pushed by a Box(1) action in [-1, 1]; reward -x^2; it never
  terminates (a time limit comes from `max_episode_steps`).
* `Switches`: a MultiDiscrete((3, 2)) action (or gymnasium's MultiBinary(3) with
  `binary=True`) that must match a target shown one-hot, one point per matching dimension,
  10 steps (registered `jaxppo-test/Switches-v0`).
* `Doors`: Discrete(4), a random door of 0..2 locked each step (`info["action_mask"]`, as
  Taxi gives); the two open doors pay 1, door 3 pays 0 and is always open, and opening the
  locked door raises, so a run ends in an error if an illegal action is ever taken; with
  `fault="short"` its steps' masks lose an entry, with `fault="none"` they vanish, and with
  `fault="text"` they are words.
* `Misbehaving`: `Drift` with a fault (its step or reset raises, or its observations are
  wrong), an env as broken as a user's can be.
"""

from __future__ import annotations

import os

import gymnasium
import numpy as np
from gymnasium import spaces


class _Frames:
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def _frame(self, where: float) -> np.ndarray:
        frame = np.zeros((32, 64, 3), np.uint8)
        column = int(round(where * 63))
        frame[12:20, max(0, column - 2) : column + 3] = (255, 200, 0)
        return frame


class Corridor(_Frames, gymnasium.Env):
    def __init__(self, length: int = 7, render_mode: str | None = None):
        self.length = int(length)
        self.render_mode = render_mode
        self.observation_space = spaces.Dict(
            {"cell": spaces.Discrete(self.length), "steps": spaces.Box(0.0, 1.0, (1,))}
        )
        self.action_space = spaces.Discrete(2)

    def _obs(self):
        return {"cell": self.cell, "steps": np.array([min(self.t / 40, 1.0)], np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cell = self.length // 2 + int(self.np_random.integers(-1, 2))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.cell = int(np.clip(self.cell + (1 if int(action) == 1 else -1), 0, self.length - 1))
        self.t += 1
        terminated = self.cell == self.length - 1
        reward = 1.0 if terminated else -0.01
        return self._obs(), reward, terminated, False, {}

    def render(self):
        return self._frame(self.cell / (self.length - 1))


class Drift(_Frames, gymnasium.Env):
    def __init__(self, push: float = 0.1, render_mode: str | None = None):
        self.push = float(push)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1.0, 1.0))
        return np.array([self.x], np.float32), {}

    def step(self, action):
        a = float(np.clip(np.asarray(action, np.float64).reshape(-1)[0], -1.0, 1.0))
        self.x = float(np.clip(self.x + self.push * a, -1.0, 1.0))
        return np.array([self.x], np.float32), -(self.x**2), False, False, {}

    def render(self):
        return self._frame((self.x + 1) / 2)


class TwoButtons(gymnasium.Env):
    """An action space jaxppo does not take (a Tuple)."""

    def __init__(self):
        self.observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = spaces.Tuple((spaces.Discrete(2), spaces.Discrete(2)))


class Switches(gymnasium.Env):
    def __init__(self, binary: bool = False):
        self.binary = bool(binary)
        self.nvec = (2, 2, 2) if self.binary else (3, 2)
        self.observation_space = spaces.Box(0.0, 1.0, (sum(self.nvec),), np.float32)
        self.action_space = (
            spaces.MultiBinary(3) if self.binary else spaces.MultiDiscrete(self.nvec)
        )

    def _obs(self):
        obs = np.zeros(sum(self.nvec), np.float32)
        obs[np.concatenate([[0], np.cumsum(self.nvec)[:-1]]) + self.target] = 1.0
        return obs

    def _draw(self):
        self.target = np.array([self.np_random.integers(n) for n in self.nvec])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._draw()
        return self._obs(), {}

    def step(self, action):
        action = np.asarray(action)
        assert self.action_space.contains(action), action  # gymnasium's own dtype and shape
        reward = float(np.sum(action == self.target))
        self._draw()
        return self._obs(), reward, False, False, {}


class Doors(gymnasium.Env):
    def __init__(self, fault: str = ""):
        self.fault = fault
        self.observation_space = spaces.Box(0.0, 1.0, (3,), np.float32)
        self.action_space = spaces.Discrete(4)

    def _observed(self):
        self.locked = int(self.np_random.integers(3))
        obs = np.zeros(3, np.float32)
        obs[self.locked] = 1.0
        mask = np.ones(4, np.int8)
        mask[self.locked] = 0
        return obs, {"action_mask": mask}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._observed()

    def step(self, action):
        action = int(action)
        if action == self.locked:
            raise RuntimeError(f"door {action} is locked")
        reward = 0.0 if action == 3 else 1.0
        obs, info = self._observed()
        if self.fault == "short":
            info["action_mask"] = info["action_mask"][:3]
        if self.fault == "none":
            del info["action_mask"]
        if self.fault == "text":
            info["action_mask"] = "open sesame"
        return obs, reward, False, False, info


class Misbehaving(Drift):
    """`Drift` that misbehaves as `fault` says: "step" raises from its 30th step on, "exit"
    ends its process there, "reset" raises, "shape" and "text" return observations of
    another shape or of no numbers, "render" draws None, "resize" draws frames that grow
    after its first step."""

    def __init__(self, fault: str = "step", render_mode: str | None = None):
        super().__init__(render_mode=render_mode)
        self.fault, self.t = fault, 0

    def reset(self, *, seed=None, options=None):
        if self.fault == "reset":
            raise ValueError("no reset today")
        self.t = 0
        return super().reset(seed=seed, options=options)

    def step(self, action):
        self.t += 1
        obs, *rest = super().step(action)
        if self.fault == "step" and self.t >= 30:
            raise RuntimeError("the step broke")
        if self.fault == "exit" and self.t >= 30:
            os._exit(3)  # an async vector env's worker process dies
        if self.fault == "shape":
            obs = np.zeros(3, np.float32)
        if self.fault == "text":
            obs = "hello"
        return obs, *rest

    def render(self):
        if self.fault == "render":
            return None
        frame = super().render()
        if self.fault == "resize" and frame is not None and self.t > 1:
            frame = np.concatenate([frame, frame])
        return frame


gymnasium.register("jaxppo-test/Corridor-v0", entry_point=Corridor, max_episode_steps=40)
gymnasium.register("jaxppo-test/Drift-v0", entry_point=Drift, max_episode_steps=40)
gymnasium.register("jaxppo-test/Switches-v0", entry_point=Switches, max_episode_steps=10)
gymnasium.register("jaxppo-test/Doors-v0", entry_point=Doors, max_episode_steps=10)
