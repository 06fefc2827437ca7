"""What the envs of another package have in common: an id `<prefix><name>`, the package's env
built once per `(name, kwargs)` (cached by the adapter's `build`), and `from_id`, which builds
it at once so that a bad name or kwarg fails in `make`, in one line, not at the first trace.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

from jaxppo.envs.environment import Environment, TParams, TState


@dataclasses.dataclass(frozen=True)
class AdaptedEnv(Environment[TState, TParams]):
    """An env another package provides, named `PREFIX + name`.

    `kwargs` are the sorted `(name, value)` pairs its package is given, so that the env is
    hashable and a valid static argument of `jit`."""

    name: str
    kwargs: tuple[tuple[str, Any], ...] = ()
    PREFIX: ClassVar[str] = ""

    @staticmethod
    def build(name: str, kwargs: tuple[tuple[str, Any], ...]) -> Any:
        """The package's env for `(name, kwargs)` and what the adapter reads of it; the
        subclass caches it (one build per process)."""
        raise NotImplementedError

    @classmethod
    def from_id(cls, env_id: str, **kwargs) -> AdaptedEnv:
        """`make(PREFIX + name, **kwargs)`: the env, built now."""
        env = cls(env_id[len(cls.PREFIX) :], tuple(sorted(kwargs.items())))
        env.built  # noqa: B018 -- errors belong to make, not to the first trace
        return env

    @property
    def id(self) -> str:  # type: ignore[override]
        return self.PREFIX + self.name

    @property
    def built(self) -> Any:
        return self.build(self.name, self.kwargs)
