"""`train(config, hparams, seed, num_seeds=...)`: what a script calls (and what `jaxppo
train` runs). It validates, locks and creates the run folder, then trains in this process
(`local`) or over one process per core (`processes`). Its seeds train together as one
stack; the run folder is locked for the whole call.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from jaxppo.config import Config, HyperParams
from jaxppo.envs import env_modules
from jaxppo.errors import ConfigError, TrainingInterrupted
from jaxppo.ppo.memory import check_training_fits
from jaxppo.presets import DEFAULT_PRESET, PRESETS, preset_of
from jaxppo.store.run_folder import RunFolder, default_run_path
from jaxppo.store.shards import check_shards
from jaxppo.store.spec import Combo, RunSpec
from jaxppo.system import compile_cache
from jaxppo.training.backends import check_backend, resume_hint
from jaxppo.training.devices import check_devices
from jaxppo.training.local import train_locked
from jaxppo.training.processes import default_processes, describe_processes, train_local_processes
from jaxppo.training.result import TrainResult
from jaxppo.training.sinks import Sink


def train(
    config: Config | str | None,
    hparams: HyperParams | None = None,
    seed: int = 0,
    out_dir: str | Path | None = None,
    *,
    num_seeds: int = 1,
    sweep: tuple[Combo, ...] = (),
    processes: int | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
    log_every: int | None = None,
    sinks: Sequence[Sink] = (),
    devices: int | None = None,
) -> TrainResult:
    """Trains `num_seeds` agents (seeds `seed`, `seed + 1`, ...) of every sweep combination in
    one compile, writing the run folder `out_dir` (default
    `runs/<env>__<preset>__<seed>__<timestamp>/`, the preset that `config` and `hparams`
    are or `custom`; see `run_folder`).

    Args:
      config, hparams: the run; validated before anything compiles (ignored when resuming).
        `config` may be a preset's name (`"cartpole"`: its config and, when `hparams` is
        None, its hyperparameters) or an env id (`"CartPole-v1"`: the default preset's
        settings on that env, as `jaxppo train --env CartPole-v1` starts from).
      seed: the first seed, in [0, 2^64); every seed is its own PRNG stream.
      out_dir: the run folder; with `resume=True`, an existing run to continue.
      num_seeds: how many seeds to train as one stack.
      sweep: hyperparameter overrides, one tuple of `(name, value)` pairs per combination;
        every combination trains with every seed.
      processes: how many processes share the agents, one per core (None: as many as the
        cores allow while dividing the agents evenly; 1: this process only).
      resume: continue from the folder's checkpoint; the result equals an uninterrupted run.
      progress: show progress (a bar on a terminal, a line every few seconds otherwise).
      stop_after: stop after about this many updates in this call (whole chunks); the
        checkpoint lets a later `resume=True` call finish the run (one process only).
      log_every: print one line (update, env steps, recent return, losses, entropy, SPS)
        every this many updates, terminal or not (one process only; None: none).
      sinks: objects with `write(chunk)` and `close()`, handed each finished chunk after the
        run's own outputs (`training.sinks.Chunk`: its metrics rows, the agents' state on
        the host, the updates done, SPS, the recent return): a live plot, a logger. They run
        in this process, so a run with sinks trains here (`processes` None or 1).
      devices: the local devices to train on (0: all), in place of `config.devices`; with
        `resume=True`, in place of the run's own: an agent's state does not depend on how
        many devices it trained on, so a run resumes on another count.

    Raises:
      ConfigError (and its RunFolderError, CheckpointError): bad input, one line.
      TrainingDiverged: a loss or parameter became non-finite (last good checkpoint kept).
      TrainingInterrupted: Ctrl-C or SIGTERM (the last checkpoint is kept).
    """
    start = time.perf_counter()
    compile_cache.enable_unless_configured()  # the command line's cache, for scripts too
    if resume:
        if out_dir is None:
            raise ConfigError("resume needs out_dir, the run folder to continue")
        folder, choice = RunFolder(out_dir), ""
        spec = folder.read_spec()
        if devices is not None:
            spec = dataclasses.replace(spec, config=spec.config.replace(devices=devices))
    else:
        folder, spec, choice = _new_run(
            config, hparams, seed, num_seeds, tuple(sweep), out_dir, processes, bool(sinks), devices
        )
    if sinks and spec.processes != 1:
        raise ConfigError(
            f"sinks run in this process: train them with processes=1 (got {spec.processes})"
        )
    check_trainable(spec, resume)
    if not resume and progress and choice:  # said once the run is known to be trainable
        print(f"jaxppo: {choice}", file=sys.stderr)
    with folder.lock():
        check_shards(folder, spec)  # a prepared folder too: no planted shard link is followed
        if not resume:
            folder.create(spec)
        try:
            if spec.processes > 1:
                return train_local_processes(folder, spec, start, progress)
            return train_locked(
                folder,
                spec,
                start,
                resume,
                progress,
                stop_after,
                log_every=log_every,
                sinks=tuple(sinks),
            )
        except TrainingInterrupted:
            raise
        except KeyboardInterrupt:  # while compiling: the folder holds the run, no update
            how = resume_hint(spec, folder)
            raise TrainingInterrupted(
                f"interrupted before the first update; {folder.path} holds the run's "
                f"settings ({how})"
            ) from None


def _new_run(config, hparams, seed, num_seeds, sweep, out_dir, processes, has_sinks, devices):
    """`train`'s new run: `(folder, spec, choice)`, `choice` saying the processes the run chose
    itself ("" when the caller chose); `devices` (None: the config's) replaces the config's,
    a preset's named one included. Validated, nothing written."""
    if config is None:
        raise ConfigError("train needs a config (or resume=True with an existing run)")
    if isinstance(config, str):
        config, named_hparams = config_of_name(config)
        hparams = hparams if hparams is not None else named_hparams
    if not isinstance(config, Config):
        raise ConfigError(
            f"config must be a Config, a preset's name or an env id, got {type(config).__name__}"
        )
    if devices is not None:
        config = config.replace(devices=devices)
    hparams = hparams if hparams is not None else HyperParams()
    # The env's defaults made explicit, once: what config.json records and compiles.
    spec = RunSpec(config.resolved(), hparams, seed, num_seeds, sweep).validate()
    env_modules.trust_named(config.env)  # the caller named it: the run may import it again
    if out_dir is None:
        out_dir = default_run_path(config.env, preset_of(config, hparams), seed, num_seeds)
    choice = ""
    if processes is None and (has_sinks or config.devices != 1):
        processes = 1  # the sinks are this process's objects; devices span one process
    if processes is None:
        processes = default_processes(spec)
        choice = describe_processes(spec, processes)
    return RunFolder(out_dir), dataclasses.replace(spec, processes=processes).validate(), choice


def config_of_name(name: str) -> tuple[Config, HyperParams]:
    """What `train(name)` trains: the preset `name`, or the default preset's settings on the
    env `name` (ConfigError, one line, for neither)."""
    if name in PRESETS:
        return PRESETS[name].config, PRESETS[name].hparams
    start = PRESETS[DEFAULT_PRESET]
    config = dataclasses.replace(start.config, env=name)  # Config checks the id
    return config.validate(), start.hparams


def check_trainable(spec: RunSpec, resume: bool, hosts: bool = False) -> None:
    """What is refused before anything is written or compiled (one line each); `hosts`: a
    process of a `jax.distributed` job, whose `spec.processes` are the job's."""
    check_backend(spec, resume)
    check_training_fits(spec.config, spec.agents, spec.processes)
    check_devices(spec, hosts)
