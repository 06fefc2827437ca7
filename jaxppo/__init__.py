"""jaxppo: PPO in pure JAX, fast on a CPU (continuous and discrete actions).

The public API, imported lazily so that `jaxppo --help` does not pay for JAX's start-up:

- `Config`, `HyperParams`, `PRESETS`: what a run is (static shapes vs traced floats).
- `make_train(config) -> train(key, hparams)`: the whole run as one pure, vmappable function.
- `make_update(config)`, `make_init(config)`: its pieces.
- `train(config, hparams, seed, out_dir)`: the host driver (progress, metrics, checkpoints).
- `load_policy(run_dir)`: a trained policy as a numpy function.
- `envs`: the jittable environments.
"""

from __future__ import annotations

import importlib
from typing import Any

from jaxppo._version import __version__

_EXPORTS = {
    "Config": "jaxppo.config",
    "HyperParams": "jaxppo.config",
    "PRESETS": "jaxppo.presets",
    "ConfigError": "jaxppo.errors",
    "stack_hparams": "jaxppo.config",
    "make_train": "jaxppo.ppo.update",
    "make_update": "jaxppo.ppo.update",
    "make_init": "jaxppo.ppo.update",
    "TrainState": "jaxppo.ppo.update",
    "UpdateMetrics": "jaxppo.ppo.update",
    "train": "jaxppo.training.trainer",
    "TrainResult": "jaxppo.training.trainer",
    "TrainingDiverged": "jaxppo.errors",
    "load_policy": "jaxppo.analysis.policy",
    "Policy": "jaxppo.analysis.policy",
    "CheckpointError": "jaxppo.errors",
}
_SUBMODULES = {"envs"}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f"jaxppo.{name}")
    else:
        raise AttributeError(f"module 'jaxppo' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS, *_SUBMODULES])


__all__ = ["__version__", *_EXPORTS, *_SUBMODULES]
