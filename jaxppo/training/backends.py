"""The training backends (`Config.env_backend`) as the driver sees them: what each refuses
before anything is written and how its program is built. The driver asks `backend_of(spec)`
and branches on nothing else; what the layers below need (whether the state carries the envs,
whether a run resumes) is `config.BACKEND_TRAITS`.

- `jax`: jaxppo's env inside the compiled update; any number of agents; resumable.
- `gymnasium`: gymnasium's own vector env stepped from Python, feeding the same jitted update;
  one agent per run, and no resume (gymnasium's env state cannot be checkpointed).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from jaxppo.errors import ConfigError
from jaxppo.store.spec import RunSpec
from jaxppo.training.program import Program


class Backend(NamedTuple):
    """What one `env_backend` value means to the driver."""

    name: str
    check: Callable[[RunSpec], None] | None  # one-line ConfigError for what it cannot train
    # (spec, chunk length, before_compile) -> the run's program
    compile: Callable[[RunSpec, int, Callable[[], None] | None], Program]


def _compile_jax(spec, length, before_compile) -> Program:
    from jaxppo.training.jax_program import compile_jax

    return compile_jax(spec, length, before_compile)


def _check_gymnasium(spec: RunSpec) -> None:
    from jaxppo.reference.gym_env import check_gymnasium_can_run

    if spec.agents != 1:
        raise ConfigError(
            "env_backend='gymnasium' trains one agent at a time: one seed and no swept "
            f"hyperparameters (got {spec.num_seeds} seed(s) x {len(spec.combos)} "
            "combination(s)); sweep its static fields only, or use a jax env"
        )
    config = spec.config
    check_gymnasium_can_run(config.env, "train with env_backend='jax'", config.env_kwargs)


def _compile_gymnasium(spec, length, before_compile) -> Program:
    del before_compile  # it trains no shares: nothing waits for its compile
    from jaxppo.training.gymnasium_program import compile_gymnasium  # gymnasium when asked

    return compile_gymnasium(spec, length)


BACKENDS = {
    "jax": Backend("jax", None, _compile_jax),  # trains any config `validate` admits
    "gymnasium": Backend("gymnasium", _check_gymnasium, _compile_gymnasium),
}


def backend_of(spec: RunSpec) -> Backend:
    """The backend `spec`'s config trains on."""
    return BACKENDS[spec.config.resolved_backend()]


def check_backend(spec: RunSpec, resume: bool) -> None:
    """What `spec`'s backend refuses (one line each): a resume it cannot do, or a run it
    cannot train."""
    backend = backend_of(spec)
    if resume and not spec.config.backend_traits().resumable:
        raise ConfigError(
            "resume needs env_backend='jax' (gymnasium's environments cannot be restored)"
        )
    if backend.check is not None:
        backend.check(spec)


def resume_hint(spec: RunSpec, folder) -> str:
    """How a stopped run of `spec` in `folder` (a `RunFolder`) goes on: advice that works
    for its backend."""
    return folder.resume_hint(spec.config.backend_traits().resumable)
