"""What each training backend is, as far as the layers below the driver must know."""

from __future__ import annotations

from typing import NamedTuple


class BackendTraits(NamedTuple):
    """What a training backend is, as far as the layers below the driver must know; the
    driver's side of each (its program, its refusals) is `training.backends`."""

    envs_in_state: bool  # the run's state carries its envs (else the host holds them)
    resumable: bool  # a checkpoint restores the whole run, its envs included


BACKEND_TRAITS = {
    "jax": BackendTraits(envs_in_state=True, resumable=True),
    # gymnasium's vector env lives in the host process: it cannot be checkpointed.
    "gymnasium": BackendTraits(envs_in_state=False, resumable=False),
}
BACKENDS = tuple(BACKEND_TRAITS)  # what `env_backend="auto"` resolves to one of
