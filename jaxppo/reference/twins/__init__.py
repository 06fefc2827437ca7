"""gymnasium's twin of each native jaxppo env (`get(env_id)`), one module per env."""

from __future__ import annotations

from jaxppo.reference.twins.acrobot import AcrobotTwin
from jaxppo.reference.twins.base import Cases, Tolerances, Twin, concat_cases
from jaxppo.reference.twins.cartpole import CartPoleTwin
from jaxppo.reference.twins.mountain_car import MountainCarContinuousTwin, MountainCarTwin
from jaxppo.reference.twins.pendulum import PendulumTwin

_TWINS: dict[str, Twin] = {
    twin.env_id: twin
    for twin in (
        PendulumTwin(),
        CartPoleTwin(),
        AcrobotTwin(),
        MountainCarTwin(),
        MountainCarContinuousTwin(),
    )
}


def get(env_id: str) -> Twin:
    """The twin of `env_id`.

    Raises:
      KeyError: for an env without a twin (callers refuse it in one line).
    """
    return _TWINS[env_id]


def has_twin(env_id: str) -> bool:
    return env_id in _TWINS


def ids() -> tuple[str, ...]:
    return tuple(sorted(_TWINS))


__all__ = ["Cases", "Tolerances", "Twin", "concat_cases", "get", "has_twin", "ids"]
