"""`RunSpec`: what a run is, as its config.json records it, and how its agents split.

A run trains every sweep combination with every seed; each (combination, seed) is one
`Member`, one agent. `shard(k)` is the spec of the k-th of `processes` shares.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax

from jaxppo.config import Config, HyperParams, from_dict, stack_hparams, to_dict
from jaxppo.envs.brax_env import format2_kwargs
from jaxppo.errors import ConfigError, RunFolderError
from jaxppo.ppo.seeding import SEED_LIMIT, keys_from_seeds

# Of config.json: 3 names brax's pipeline, 2 added seeds, sweeps and processes (1: one seed).
FORMAT = 3
MAX_SEED = SEED_LIMIT - 1  # every seed names its own PRNG stream (ppo.seeding)
RUN_FIELDS = ("format", "seed", "num_seeds", "sweep", "processes")  # beside config's own
# Agents (combinations x seeds) of one run: far past what trains in memory here, and a bound
# checked arithmetically before any per-agent list is built (10^8 seeds would take 8 GB).
MAX_AGENTS = 100_000


def check_seed(seed: Any, name: str = "seed") -> int:
    """`seed` as an int in [0, 2^64); `RunFolderError`-style one-line `ConfigError` otherwise."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{name} must be an integer in [0, 2^64 - 1], got {seed!r}")
    return seed


Combo = tuple[tuple[str, float], ...]  # hyperparameter overrides of one sweep combination


class Member(NamedTuple):
    """One trained agent of a run: a hyperparameter combination and a seed."""

    combo: int  # index into `RunSpec.combos`
    seed: int


def combo_text(combo: Combo) -> str:
    """A sweep combination's overrides as `lr=0.001 ent_coef=0.01`."""
    return " ".join(
        f"{name}={value:g}" if isinstance(value, int | float) else f"{name}={value}"
        for name, value in combo
    )


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What `config.json` records: config, hyperparameters, seeds, sweep combinations and
    how many processes share the work.

    The run trains every combination with every seed (`members`, combination-major); one
    member is one agent. A plain run has one combination: `hparams` itself.
    """

    config: Config
    hparams: HyperParams
    seed: int = 0  # first seed; the run trains seed, seed + 1, ..., seed + num_seeds - 1
    num_seeds: int = 1
    sweep: tuple[Combo, ...] = ()  # per combination, overrides of `hparams` (empty: one)
    processes: int = 1  # one JAX process per share of the members (shards/<k>/)

    def __post_init__(self):
        # A run records the backend it trains on, never `auto` (naming it builds nothing;
        # the env's other defaults are `Config.resolved()`'s, which a new run calls first).
        config = self.config
        if isinstance(config, Config) and config.resolved_backend() != config.env_backend:
            backend = config.resolved_backend()
            object.__setattr__(self, "config", dataclasses.replace(config, env_backend=backend))

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(self.seed + i for i in range(self.num_seeds))

    @property
    def combos(self) -> tuple[Combo, ...]:
        return self.sweep or ((),)

    @property
    def agents(self) -> int:
        """How many agents the run trains: `len(members)`, without building them."""
        return len(self.combos) * self.num_seeds

    @property
    def members(self) -> tuple[Member, ...]:
        return tuple(Member(c, s) for c in range(len(self.combos)) for s in self.seeds)

    def member_hparams(self, member: Member) -> HyperParams:
        return self.hparams.replace(**dict(self.combos[member.combo]))

    def validate(self) -> RunSpec:
        self.config.validate()
        self.hparams.validate()
        check_seed(self.seed)
        for name in ("num_seeds", "processes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        check_seed(self.seed + self.num_seeds - 1, "seed + num_seeds - 1")
        if self.agents > MAX_AGENTS:
            raise ConfigError(
                f"num_seeds x sweep combinations must be at most {MAX_AGENTS:,} agents, got "
                f"{self.num_seeds:,} x {len(self.combos):,}"
            )
        for combo in self.sweep:
            self.hparams.replace(**dict(combo)).validate()
        if self.processes > self.agents:
            raise ConfigError(
                f"processes must be at most the number of agents ({self.agents}), "
                f"got {self.processes}"
            )
        self.shard(0)  # the members must split evenly over the processes
        return self

    def to_json(self) -> dict[str, Any]:
        data = {
            "format": FORMAT,
            **to_dict(self.config, self.hparams),
            "seed": self.seed,
            "num_seeds": self.num_seeds,
            "processes": self.processes,
        }
        if self.sweep:
            data["sweep"] = [dict(combo) for combo in self.sweep]
        return data

    @classmethod
    def from_json(cls, data: Any, where: str) -> RunSpec:
        if not isinstance(data, dict):
            raise RunFolderError(f"{where} must hold a JSON object, got {type(data).__name__}")
        if "seed" not in data:
            raise RunFolderError(f"{where} has no seed")
        fields = {k: v for k, v in data.items() if k not in RUN_FIELDS}
        if data.get("format", 1) in (1, 2) and isinstance(fields.get("env_kwargs", {}), dict):
            fields["env_kwargs"] = format2_kwargs(fields.get("env"), fields.get("env_kwargs", {}))
        try:
            config, hparams = from_dict(fields)
            sweep = data.get("sweep", [])
            if not isinstance(sweep, list) or not all(isinstance(c, dict) for c in sweep):
                raise ConfigError("sweep must be a list of objects")
            spec = cls(
                config,
                hparams,
                data["seed"],
                data.get("num_seeds", 1),
                tuple(tuple(sorted(c.items())) for c in sweep),
                data.get("processes", 1),
            ).validate()
        except ConfigError as e:
            raise RunFolderError(f"{where}: {e}") from None
        except (TypeError, ValueError) as e:
            raise RunFolderError(f"{where} holds an invalid value ({e})") from None
        return spec

    def shard(self, index: int) -> RunSpec:
        """The spec of the `index`-th of `processes` shares: a contiguous run of members.

        Shares split seeds, not combinations, whenever the seeds divide evenly (so every
        process runs the same compiled program); a shard of a sweep keeps its combinations.
        """
        if self.processes == 1:
            return self
        if self.num_seeds % self.processes == 0:
            per = self.num_seeds // self.processes
            return dataclasses.replace(
                self, seed=self.seed + index * per, num_seeds=per, processes=1
            )
        if len(self.combos) % self.processes == 0:
            per = len(self.combos) // self.processes
            return dataclasses.replace(
                self, sweep=self.combos[index * per : (index + 1) * per], processes=1
            )
        raise ConfigError(
            f"processes ({self.processes}) must divide num_seeds ({self.num_seeds}) or the "
            f"number of combinations ({len(self.combos)})"
        )

    def shard_members(self, index: int) -> tuple[Member, ...]:
        """The members of the `index`-th share, numbered as in this (the whole run's) spec.

        A share that holds some of a sweep's combinations numbers them from 0 in its own
        folder; here they are offset back to the run's combination indices.
        """
        share = self.shard(index)
        offset = 0
        if share.combos != self.combos:  # a share of the combinations, not of the seeds
            offset = index * len(share.combos)
        return tuple(Member(m.combo + offset, m.seed) for m in share.members)


def member_inputs(spec: RunSpec) -> tuple[jax.Array, HyperParams]:
    """Keys `[S]` and stacked hyperparameters `[S]` of the run's members, in stack order."""
    members = spec.members
    keys = keys_from_seeds([m.seed for m in members])
    return keys, stack_hparams([spec.member_hparams(m) for m in members])
