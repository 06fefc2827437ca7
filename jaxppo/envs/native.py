"""The native envs, one entry each: what registering an env means.

An entry names the env's class (its id, spaces, parameters and gymnasium threshold are the
class's own), its gymnasium twin (the class `jaxppo check --env` verifies it against, in
`jaxppo.reference.twins`) and the preset that trains it (`presets.PRESETS`). `envs.make`'s
registry, the twins and the env presets are all read from this table, so adding an env is
its module, its twin's module and one entry here.
"""

from __future__ import annotations

from typing import NamedTuple

from jaxppo.envs.acrobot import Acrobot
from jaxppo.envs.cartpole import CartPole
from jaxppo.envs.environment import Environment
from jaxppo.envs.mountain_car import MountainCar, MountainCarContinuous
from jaxppo.envs.pendulum import Pendulum
from jaxppo.envs.stateless_cartpole import StatelessCartPole


class NativeEnv(NamedTuple):
    """One native env's registration."""

    env: type[Environment]
    # Its twin as `module.Class` of `jaxppo.reference.twins` (named, not imported: the twins
    # live above the envs, with gymnasium).
    twin: str
    preset: str  # the preset that trains it (what `jaxppo check --env ID` trains)

    @property
    def id(self) -> str:
        return self.env.id


NATIVE_ENVS = (
    NativeEnv(Pendulum, "pendulum.PendulumTwin", "fast"),
    NativeEnv(CartPole, "cartpole.CartPoleTwin", "cartpole"),
    NativeEnv(Acrobot, "acrobot.AcrobotTwin", "acrobot"),
    NativeEnv(MountainCar, "mountain_car.MountainCarTwin", "mountain-car"),
    NativeEnv(
        MountainCarContinuous, "mountain_car.MountainCarContinuousTwin", "mountain-car-continuous"
    ),
    NativeEnv(StatelessCartPole, "stateless_cartpole.StatelessCartPoleTwin", "stateless-cartpole"),
)
