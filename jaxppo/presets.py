"""Named starting points: a `Preset` is a config and hyperparameters that reach a stated
result, and `resolve` layers a run's settings (flags over a config file over a preset).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from jaxppo.config import HPARAM_FIELDS, Config, HyperParams, apply_overrides
from jaxppo.config_files import load_toml
from jaxppo.envs.native import NATIVE_ENVS
from jaxppo.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Preset:
    """A named pair of static config and hyperparameters."""

    config: Config
    hparams: HyperParams
    summary: str
    # The mean return every seed's deterministic policy is promised to reach, where it is not
    # the env's own solved line (`Environment.solved_return`); None: that line.
    target: float | None = None


# The recipe of the brax presets (see them below). They name brax's `spring` pipeline, the
# fastest on a CPU (`benchmarks/brax_pipelines.py` measures each), on which they were tuned; a
# name alone (`--env brax:inverted_pendulum`) means brax's own default, `generalized`.
_BRAX_CONFIG = Config(
    env="brax:inverted_pendulum",
    env_kwargs={"backend": "spring"},
    total_steps=2_000_000,
    num_envs=64,
    num_steps=64,
    minibatch_size=512,
    num_epochs=4,
    shared_backbone=False,
    anneal_lr=True,
    normalize_obs=True,
)
_BRAX_HPARAMS = HyperParams(lr=1e-3, gamma=0.99, gae_lambda=0.9, ent_coef=0.0, reward_scale=0.1)

PRESETS: dict[str, Preset] = {
    "article": Preset(
        Config(),
        HyperParams(),
        "the article's workload: 1 env x 2048 steps, 64-sample minibatches, 10 epochs, 1M steps",
    ),
    "fast": Preset(
        # Tuned on a small CPU: 64 x 64 keeps every update one large batch; 4 epochs of
        # 512-sample minibatches halve the gradient FLOPs of the article's 10 x 64; a smaller
        # discount, scaled rewards and normalised observations make the critic easy to fit.
        # GAE lambda 0.9, chosen by the worst of seeds 0-9 in gymnasium (`benchmarks/
        # preset_sweeps.py fast-2`): at 0.95 a seed could fail to swing up from some starts.
        Config(
            total_steps=500_000,
            num_envs=64,
            num_steps=64,
            minibatch_size=512,
            num_epochs=4,
            anneal_lr=True,
            normalize_obs=True,
        ),
        HyperParams(lr=2e-3, gamma=0.95, gae_lambda=0.9, ent_coef=0.0, reward_scale=0.1),
        "solve Pendulum-v1 in the least wall time on a CPU",
    ),
    # brax's envs need the brax extra (pip install -e '.[brax]'). Tuned from the fast preset:
    # separate actor and critic (with a shared torso some seeds drifted into the rail's end),
    # a longer run and GAE lambda 0.9. Not every seed keeps the pole up on every CPU: the
    # preset's seeds are scored by `benchmarks/presets.py`.
    "brax-inverted-pendulum": Preset(
        _BRAX_CONFIG,
        _BRAX_HPARAMS,
        "aims to balance brax's inverted_pendulum for its 1000 steps (spring pipeline)",
    ),
    # The same recipe on a shorter budget; the target is brax's own published PPO return.
    "brax-inverted-double-pendulum": Preset(
        dataclasses.replace(
            _BRAX_CONFIG, env="brax:inverted_double_pendulum", total_steps=1_000_000
        ),
        _BRAX_HPARAMS,
        "aims to balance brax's inverted_double_pendulum (spring pipeline)",
    ),
    # gymnasium's classic control: `benchmarks/presets.py` trains each preset on
    # several seeds and scores them in gymnasium's own env.
    # rl-zoo's tuned PPO for CartPole-v1, its clip range annealed from 0.2 to 0 held at 0.1
    # (jaxppo's clip is constant) and an entropy bonus of 0.01, chosen by the worst of seeds
    # 0-9 in gymnasium (`benchmarks/preset_sweeps.py cartpole-4`: the same program, only
    # traced values): without them some seeds collapsed.
    "cartpole": Preset(
        Config(
            env="CartPole-v1",
            total_steps=100_000,
            num_envs=8,
            num_steps=32,
            minibatch_size=256,
            num_epochs=20,
            anneal_lr=True,
        ),
        HyperParams(lr=1e-3, gamma=0.98, gae_lambda=0.8, ent_coef=0.01, clip_eps=0.1),
        "balance CartPole-v1 for its 500 steps (gymnasium's threshold 475) in seconds",
    ),
    # The fast preset's batch shape, an annealed rate, scaled rewards and raw observations
    # (the recipes tried with normalised ones never swung up).
    "acrobot": Preset(
        Config(
            env="Acrobot-v1",
            total_steps=300_000,
            num_envs=16,
            num_steps=128,
            minibatch_size=512,
            num_epochs=4,
            anneal_lr=True,
        ),
        HyperParams(lr=2.5e-3, reward_scale=0.1),
        "swing Acrobot-v1's tip above the bar (gymnasium's threshold -100)",
    ),
    # MountainCar-v0 is the known hard case of PPO's dithering exploration: random actions
    # almost never reach the flag within the time limit, so the learner sees no reward other
    # than -1. rl-zoo's PPO recipe is kept as the preset; it does not reach the flag.
    "mountain-car": Preset(
        Config(
            env="MountainCar-v0",
            total_steps=1_000_000,
            num_envs=16,
            num_steps=16,
            minibatch_size=64,
            num_epochs=4,
            normalize_obs=True,
        ),
        HyperParams(gae_lambda=0.98, ent_coef=0.0),
        "rl-zoo's PPO recipe for MountainCar-v0; PPO's exploration does not reach the flag",
    ),
    # What did it: normalised observations. Gaussian action noise reaches the flag in a few
    # random episodes; with raw observations (a velocity far smaller than the position) the
    # policy learns to stop pushing (return 0) before it credits those, with normalised ones
    # it learns to swing. A smaller rate and entropy bonus, chosen by the worst of seeds 0-9
    # in gymnasium (`benchmarks/preset_sweeps.py mountain-car-continuous-1`), keep every seed
    # clear of the threshold.
    "mountain-car-continuous": Preset(
        Config(
            env="MountainCarContinuous-v0",
            total_steps=1_000_000,
            num_envs=32,
            num_steps=256,
            minibatch_size=1024,
            num_epochs=4,
            normalize_obs=True,
        ),
        HyperParams(lr=3e-4, ent_coef=0.005),
        "drive MountainCarContinuous-v0 up the hill (gymnasium's threshold 90)",
    ),
    # gymnax's envs need the gymnax extra (pip install -e '.[gymnax]'); their targets are the
    # returns of gymnax's own PPO checkpoints (gymnax-blines, listed in gymnax's README), and
    # `benchmarks/presets.py` scores their seeds.
    # bsuite's Catch: a 10 x 5 grid, a ball falling for 9 steps, +1 caught and -1 missed.
    "gymnax-catch": Preset(
        Config(
            env="gymnax:Catch-bsuite",
            total_steps=100_000,
            num_envs=16,
            num_steps=64,
            minibatch_size=256,
            num_epochs=4,
            anneal_lr=True,
        ),
        HyperParams(lr=2.5e-3, gamma=0.99, ent_coef=0.01),
        "catch every ball of bsuite's Catch (gymnax), return 1, in seconds",
    ),
    # misc's FourRooms (Sutton et al. 1999): four rooms joined by doorways, a fixed start
    # and goal, a move that slips with probability 1/3, +1 at the goal, 500 steps at most.
    "gymnax-four-rooms": Preset(
        Config(
            env="gymnax:FourRooms-misc",
            total_steps=500_000,
            num_envs=32,
            num_steps=128,
            minibatch_size=1024,
            num_epochs=4,
            anneal_lr=True,
        ),
        HyperParams(lr=2.5e-3, gamma=0.99, ent_coef=0.01),
        "reach FourRooms' goal (gymnax misc) every episode, return 1",
    ),
    # CartPole without its velocities: a GRU infers them from the positions and angles it
    # has seen. The cartpole preset's layout, with rollouts of whole 32-step windows.
    "stateless-cartpole": Preset(
        Config(
            env="StatelessCartPole-v1",
            total_steps=600_000,
            num_envs=16,
            num_steps=32,
            minibatch_size=128,
            num_epochs=8,
            anneal_lr=True,
            memory="gru",
        ),
        HyperParams(lr=2.5e-3, gamma=0.99, gae_lambda=0.9, ent_coef=0.003),
        "balance CartPole-v1 seeing only position and angle, with a GRU (threshold 475)",
    ),
    # bsuite's MemoryChain (gymnax) with a 10-step memory: the context bit is shown at the
    # start and asked for 10 steps later; without memory a policy can only guess (return 0).
    "gymnax-memory-chain": Preset(
        Config(
            env="gymnax:MemoryChain-bsuite",
            env_kwargs={"memory_length": 10},
            total_steps=200_000,
            num_envs=32,
            num_steps=32,
            minibatch_size=256,
            num_epochs=4,
            anneal_lr=True,
            memory="gru",
        ),
        HyperParams(lr=1e-3, gamma=0.99, ent_coef=0.01),
        "remember bsuite MemoryChain's context bit for 10 steps with a GRU (gymnax), return 1",
        target=0.9,  # gymnax-blines' 0.1 is what guessing gets
    ),
    # MinAtar's Breakout (gymnax): 10 x 10 x 4 grids, read by the CNN torso (torso "auto"
    # picks it for a grid); a budget this CPU trains five seeds of in minutes.
    "gymnax-breakout": Preset(
        Config(
            env="gymnax:Breakout-MinAtar",
            total_steps=1_000_000,
            num_envs=64,
            num_steps=128,
            minibatch_size=1024,
            num_epochs=4,
            anneal_lr=True,
        ),
        HyperParams(lr=5e-4, gamma=0.99, ent_coef=0.01),
        "break MinAtar Breakout's bricks with a CNN torso (gymnax), at a CPU's budget",
    ),
    # gymnasium's Taxi-v4, stepped by gymnasium (a gym: env), under the legal-action masks its
    # infos give: pickups and drop-offs only where they can succeed, no move into a wall.
    "taxi": Preset(
        Config(
            env="gym:Taxi-v4",
            total_steps=400_000,
            num_envs=16,
            num_steps=128,
            minibatch_size=512,
            num_epochs=4,
            anneal_lr=True,
            normalize_obs=True,
        ),
        # The fast preset's discount, lambda and reward scale; an entropy bonus keeps every
        # legal move tried while the one-hot states are still being learned.
        HyperParams(lr=1e-3, gamma=0.95, gae_lambda=0.9, ent_coef=0.01, reward_scale=0.1),
        "deliver every Taxi-v4 passenger (gymnasium) under its action masks, no illegal move",
    ),
}
DEFAULT_PRESET = "fast"
# The preset that trains each native env (what `jaxppo check --env ID` trains and compares).
ENV_PRESETS = {entry.id: entry.preset for entry in NATIVE_ENVS}


def preset_for_env(env_id: str) -> str:
    """The name of the preset that trains `env_id` (ConfigError for an env without one)."""
    try:
        return ENV_PRESETS[env_id]
    except KeyError:
        raise ConfigError(
            f"env: no preset trains {env_id}; envs with one: {', '.join(ENV_PRESETS)}"
        ) from None


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"preset must be one of {', '.join(PRESETS)}; got {name!r}") from None


def preset_of(config: Config, hparams: HyperParams) -> str | None:
    """The name of the preset that is exactly `config` and `hparams`, else None."""
    wanted = config.resolved()  # `auto` compared as the backend it means
    for name, preset in PRESETS.items():
        if wanted != preset.config.resolved():
            continue
        try:  # traced leaves may be arrays: a batch of settings is no preset
            if all(
                float(getattr(hparams, f)) == float(getattr(preset.hparams, f))
                for f in HPARAM_FIELDS
            ):
                return name
        except (TypeError, ValueError):
            return None
    return None


def starting_preset(preset: str | None, config_file: str | Path | None) -> str:
    """The name of the preset `resolve(preset, config_file, ...)` starts from: `preset`, else
    the file's `preset = "..."`, else the default."""
    if preset is not None:
        return preset
    named = load_toml(config_file).get("preset") if config_file is not None else None
    return named if isinstance(named, str) else DEFAULT_PRESET


def resolve(
    preset: str | None, config_file: str | Path | None, overrides: dict[str, Any]
) -> tuple[Config, HyperParams]:
    """A run's config and hyperparameters: the preset, then the config file's fields, then
    `overrides` (the flags). The file may name its own preset (`preset = "cartpole"`), which
    a `preset` given here (the `--preset` flag) overrides."""
    fields = load_toml(config_file) if config_file is not None else {}
    named = fields.pop("preset", None)
    if named is not None and not isinstance(named, str):
        raise ConfigError(f"config file {str(config_file)!r}: preset must be a name, got {named!r}")
    start = get_preset(preset or named or DEFAULT_PRESET)
    config, hparams = apply_overrides(start.config, start.hparams, fields)
    return apply_overrides(config, hparams, overrides)
