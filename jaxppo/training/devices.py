"""What a run over several devices (`Config.devices`) needs of the devices it finds, checked
before anything is written or compiled: one line for each refusal."""

from __future__ import annotations

import jax

from jaxppo.config import ALL_DEVICES, Config
from jaxppo.errors import ConfigError
from jaxppo.ppo.memory import GIB, estimate_training
from jaxppo.ppo.placement import device_count
from jaxppo.store.spec import RunSpec

# Platforms whose devices one jitted program can span with jax.sharding.
SHARDABLE_PLATFORMS = ("cpu", "gpu", "cuda", "rocm", "tpu")


def check_devices(spec: RunSpec, hosts: bool = False) -> None:
    """`spec`'s devices exist, are of one kind that can be sharded over, and divide its work:
    its agents (with `hosts`, a `jax.distributed` job's: each process's share over its own
    devices), or (data parallel) each agent's envs and minibatches; and the work fits each
    device's memory where the device says how much it has."""
    config = spec.config
    if config.devices == 1:
        return
    if spec.processes > 1 and not hosts:
        raise ConfigError(
            f"devices and processes: a run spans {_asked(config)} devices in one process or "
            f"splits over {spec.processes} processes, not both; drop --processes"
        )
    present = jax.local_devices()
    count = device_count(config)
    if count > len(present):
        raise ConfigError(
            f"devices: {count} asked for, but this process has {len(present)} "
            f"({present[0].platform}){_cpu_hint(present[0].platform, count)}"
        )
    platforms = sorted({d.platform for d in present[:count]})
    if len(platforms) > 1 or platforms[0] not in SHARDABLE_PLATFORMS:
        raise ConfigError(
            f"devices: this process's devices are {', '.join(platforms)}; a run spans devices "
            f"of one kind among {', '.join(SHARDABLE_PLATFORMS)}"
        )
    agents = spec.agents // spec.processes if hosts else spec.agents  # this process's
    if not config.data_parallel and agents % count:
        where = f" per process of {spec.processes}" if hosts else ""
        raise ConfigError(
            f"devices: {agents} agents{where} ({spec.num_seeds} seed(s) x {len(spec.combos)} "
            f"combination(s) in all) do not split evenly over {count} devices; train a "
            f"multiple of {count}, or --data-parallel to split each agent"
        )
    if config.data_parallel:
        _check_data_split(config, count)
    _check_device_memory(config, agents, count, present[0])


def _asked(config: Config) -> str:
    return "all its" if config.devices == ALL_DEVICES else str(config.devices)


def _cpu_hint(platform: str, count: int) -> str:
    if platform != "cpu":
        return ""
    return (
        f"; a CPU shows {count} devices with "
        f"XLA_FLAGS=--xla_force_host_platform_device_count={count} set before jaxppo starts"
    )


def _check_data_split(config: Config, count: int) -> None:
    """Data parallel: every device steps the same number of envs and takes the same share of
    each minibatch (of samples, or of whole env sequences with memory)."""
    sequences = config.memory != "none"
    per_minibatch = (
        config.minibatch_size // config.num_steps if sequences else config.minibatch_size
    )
    unit = "env sequences" if sequences else "samples"
    if config.num_envs % count:
        raise ConfigError(
            f"data_parallel: num_envs {config.num_envs} does not split evenly over {count} devices"
        )
    if per_minibatch % count:
        raise ConfigError(
            f"data_parallel: a minibatch's {per_minibatch} {unit} do not split evenly over "
            f"{count} devices"
        )


def _check_device_memory(config: Config, agents: int, count: int, device) -> None:
    """Each device's share of the run fits the memory the device reports (a CPU's devices
    share the host's memory, which `check_training_fits` counts whole)."""
    try:
        limit = (device.memory_stats() or {}).get("bytes_limit")
    except Exception:  # a backend without memory statistics
        limit = None
    if not limit:
        return
    need = per_device_bytes(config, agents, count)
    if need > limit:
        raise ConfigError(
            f"devices: each of the {count} devices needs about {need / GIB:.3g} GiB but has "
            f"{limit / GIB:.3g} GiB; use more devices, or lower num_envs, num_steps or the seeds"
        )


def per_device_bytes(config: Config, agents: int, count: int) -> int:
    """The memory one of `count` devices needs: its share of the agents, or (data parallel)
    every agent's parameters and its share of each one's batch."""
    if not config.data_parallel:
        return estimate_training(config, -(-agents // count)).total
    one = estimate_training(config, agents)
    shared = (
        one.total
        * one.params
        / max(1, one.params + one.rollout + one.minibatches + one.activations)
    )
    return int(shared + (one.total - shared) / count)
