"""TensorBoard event files of a run, written alongside metrics.csv (via tensorboardX).

`TensorBoardLog(run_dir, members, flat_config)` writes one TensorBoard run per agent of the
run (`RunSpec.members`: a sweep combination and a seed; plain seeds also do):

    run_dir/tb/                       one agent
    run_dir/tb/seed-<seed>/           several seeds
    run_dir/tb/combo-<c>/             a sweep, one seed
    run_dir/tb/combo-<c>/seed-<seed>/ a sweep with several seeds

so `tensorboard --logdir runs/` shows every run and agent. `write(rows)` takes metrics.csv rows
(`store.metrics.COLUMNS`) and writes, per row, one event at `step = env_steps` (that
agent's environment steps):

    charts/episodic_return  charts/learning_rate  charts/SPS (once per chunk)
    losses/policy_loss  losses/value_loss  losses/entropy  losses/approx_kl
    losses/clipfrac  losses/explained_variance

CleanRL's names for the same quantities, so that one `tensorboard --logdir` compares jaxppo's
curves with CleanRL's (and their dashboards) tag by tag.

SPS is the agent's environment steps per second of wall time over the chunk (a chunk's rows
share its `wall_s`; the first chunk of a call includes compiling). A non-finite value (an
update in which no episode finished has a NaN return) is left out. Each agent's config (a
sweep combination's hyperparameters applied, its own seed) is written once, as a markdown
table (Text tab) and as hparams (HParams tab, where a sweep's combinations compare).

Resuming: a log built with the rows the checkpoint kept (`previous_rows`) starts a new event
file with a `SessionLog.START` at the next step, which tells TensorBoard to drop whatever an
earlier process wrote past the checkpoint; the resumed run then writes those steps again.

A multi-process run's shards log into `shards/<k>/tb/` while they train; `rewrite_log` then
writes the merged run's `tb/` from the merged rows, from scratch (so a merge that runs again
after a resume never duplicates an event), with the layout and tags of a one-process run.

Writing is synchronous and cheap per row (tensorboardX's FileWriter would add a thread, a
process queue and an fsync per flush, which cost more than the writing).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import socket
import struct
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from jaxppo.store.files import refuse_link
from jaxppo.store.run_folder import TB_DIR
from jaxppo.store.spec import RUN_FIELDS

# metrics.csv column -> TensorBoard tag, as CleanRL's ppo_continuous_action.py names it.
TAGS: dict[str, str] = {
    "episode_return": "charts/episodic_return",
    "policy_loss": "losses/policy_loss",
    "value_loss": "losses/value_loss",
    "entropy": "losses/entropy",
    "approx_kl": "losses/approx_kl",
    "clip_frac": "losses/clipfrac",
    "explained_variance": "losses/explained_variance",
    "learning_rate": "charts/learning_rate",
}
SPS_TAG = "charts/SPS"
CONFIG_TAG = "config"

AgentKey = tuple[int, int]  # (combo, seed)

_file_counter = itertools.count()


def import_tensorboardx():
    """tensorboardX's protobuf classes and CRC (a core dependency; imported when first used,
    since it costs most of a second)."""
    from tensorboardX.proto.event_pb2 import Event, SessionLog
    from tensorboardX.proto.summary_pb2 import Summary
    from tensorboardX.record_writer import masked_crc32c
    from tensorboardX.summary import hparams, text

    return Event, SessionLog, Summary, masked_crc32c, hparams, text


def _event_file_name() -> str:
    """TensorBoard's `events.out.tfevents.<seconds>.<host>` plus a suffix: TensorBoard reads a
    folder's files in name order, and the suffix keeps logs opened within one second (a quick
    resume) apart and in the order they were opened."""
    now = time.time_ns()
    return (
        f"events.out.tfevents.{now // 10**9:010d}.{socket.gethostname()}"
        f".{now:020d}.{os.getpid()}.{next(_file_counter):06d}"
    )


class _EventFile:
    """One event file: records of `uint64 length, uint32 masked crc32c(length), data,
    uint32 masked crc32c(data)`, `data` a serialized `Event`. TensorBoard reads a torn last
    record as the end of the file, so there is no fsync."""

    def __init__(self, logdir: Path, masked_crc32c):
        self._crc = masked_crc32c
        self._file = open(logdir / _event_file_name(), "xb")  # never another log's file

    def write(self, event) -> None:
        data = event.SerializeToString()
        header = struct.pack("<Q", len(data))
        crc = struct.Struct("<I").pack
        self._file.write(header + crc(self._crc(header)) + data + crc(self._crc(data)))

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _agent_keys(members: Iterable[Any]) -> tuple[AgentKey, ...]:
    """`(combo, seed)` of each member; a plain int is a seed of combination 0."""
    keys = []
    for m in members:
        combo, seed = (0, m) if isinstance(m, int) else m
        keys.append((int(combo), int(seed)))
    return tuple(keys)


def _row_key(row: dict[str, Any]) -> AgentKey:
    return int(row.get("combo", 0)), int(row["seed"])  # exact: seeds reach 2^64 - 1


def agent_dir(
    run_dir: str | Path, members: Sequence[Any], member: Any, name_agents: bool = False
) -> Path:
    """Where `member`'s events go (see the module's docstring); `name_agents` names the
    seed's folder even when `members` holds one seed (a shard of a multi-process run)."""
    keys = _agent_keys(members)
    ((combo, seed),) = _agent_keys([member])
    path = Path(run_dir) / TB_DIR
    if len({c for c, _ in keys}) > 1:
        path = path / f"combo-{combo}"
    if name_agents or len({s for _, s in keys}) > 1:
        path = path / f"seed-{seed}"
    return path


def agent_config(flat_config: dict[str, Any], combo: int, seed: int) -> dict[str, Any]:
    """One agent's config: `flat_config` (`RunSpec.to_json()`) with its sweep combination's
    hyperparameters applied and its own seed."""
    out = {k: v for k, v in flat_config.items() if k not in RUN_FIELDS}
    sweep = flat_config.get("sweep") or []
    if 0 <= combo < len(sweep):
        out.update(sweep[combo])
    if sweep:
        out["combo"] = combo
    out["seed"] = seed
    return out


def config_markdown(config: dict[str, Any]) -> str:
    """A config as a two-column markdown table."""
    lines = ["| field | value |", "| --- | --- |"]
    for name, value in config.items():
        shown = value if isinstance(value, str) else json.dumps(value)
        lines.append(f"| {name} | `{shown}` |")
    return "\n".join(lines)


def _hparam_values(config: dict[str, Any]) -> dict[str, bool | int | float | str]:
    """A config as hparams: numbers, bools and strings; lists and dicts as JSON text."""
    return {
        name: value if isinstance(value, bool | int | float | str) else json.dumps(value)
        for name, value in config.items()
    }


def _has_events(path: Path) -> bool:
    return path.is_dir() and any("tfevents" in p.name for p in path.iterdir() if p.is_file())


def _finite(value: Any) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


class TensorBoardLog:
    """TensorBoard event files for a run's agents.

    Args:
      run_dir: the run folder.
      members: the run's agents, `RunSpec.members` (or plain seeds: `RunSpec.seeds`).
      flat_config: `RunSpec.to_json()` of the same spec, written once per agent.
      previous_rows: on resume, the metrics rows the checkpoint covers (already logged by an
        earlier process): events past them are hidden, and SPS continues from the last one.
      name_agents: a `seed-<seed>/` folder even for one seed (for a shard of a multi-process
        run, whose TensorBoard run would otherwise be named only `shards/<k>/tb`).
    """

    def __init__(
        self,
        run_dir: str | Path,
        members: Sequence[Any],
        flat_config: dict[str, Any],
        previous_rows: Iterable[dict[str, Any]] = (),
        *,
        name_agents: bool = False,
        clock_start: float | None = None,
    ):
        self.members = _agent_keys(members)
        # An event's wall time: now, or (a log written after the fact) the time its row
        # records, `clock_start + wall_s`, so TensorBoard's relative-time axis still holds.
        self._clock_start = clock_start
        self._writers: dict[AgentKey, _EventFile] = {}
        self._last: dict[AgentKey, tuple[float, float]] = dict.fromkeys(self.members, (0.0, 0.0))
        self.open = True
        self._Event, SessionLog, self._Summary, masked_crc32c, hparams, text = import_tensorboardx()

        last_step: dict[AgentKey, int] = {}
        for row in previous_rows:
            key, steps, wall = _row_key(row), int(row["env_steps"]), float(row["wall_s"])
            last_step[key] = max(last_step.get(key, -1), steps)
            self._last[key] = (float(steps), wall)

        for key in self.members:
            logdir = agent_dir(run_dir, self.members, key, name_agents)
            purge_step = None
            if key in last_step:
                purge_step = last_step[key] + 1
            elif _has_events(logdir):  # events of a run no checkpoint kept: hide them all
                purge_step = 0
            logdir.mkdir(parents=True, exist_ok=True)
            writer = _EventFile(logdir, masked_crc32c)
            self._writers[key] = writer
            writer.write(self._Event(wall_time=time.time(), file_version="brain.Event:2"))
            if purge_step is not None:
                start = SessionLog(status=SessionLog.START)
                writer.write(self._Event(step=purge_step, wall_time=time.time(), session_log=start))
            if purge_step in (None, 0):  # no earlier event file kept the config
                config = agent_config(flat_config, *key)
                experiment, session, _ = hparams(
                    _hparam_values(config), {TAGS["episode_return"]: math.nan}
                )
                table = text(CONFIG_TAG, config_markdown(config))
                for summary in (table, experiment, session):
                    self._add(writer, summary, 0, clock_start)

    def write(self, rows: Sequence[dict[str, Any]]) -> None:
        """Writes metrics.csv rows (one chunk's or several chunks', in update order), then
        flushes. Values may be numbers or the strings metrics.csv holds."""
        if not self.open or not rows:
            return
        by_agent: dict[AgentKey, list[dict[str, Any]]] = {}
        for row in rows:
            by_agent.setdefault(_row_key(row), []).append(row)
        for key, agent_rows in by_agent.items():
            writer = self._writers.get(key)
            if writer is None:
                raise ValueError(f"(combo, seed) {key} is not one of this log's {self.members}")
            self._write_agent(writer, key, agent_rows)
        self.flush()

    def _write_agent(self, writer: _EventFile, key: AgentKey, rows: list[dict[str, Any]]) -> None:
        Summary = self._Summary
        for i, row in enumerate(rows):
            step = int(row["env_steps"])
            values = []
            for column, tag in TAGS.items():
                value = _finite(row.get(column))
                if value is not None:
                    values.append(Summary.Value(tag=tag, simple_value=value))
            # A chunk's rows share its wall_s (the time it ended): SPS is the chunk's steps
            # over the chunk's seconds, written at the chunk's last row.
            wall = float(row["wall_s"])
            if i + 1 == len(rows) or float(rows[i + 1]["wall_s"]) != wall:
                last_steps, last_wall = self._last[key]
                if wall > last_wall and step > last_steps:
                    sps = (step - last_steps) / (wall - last_wall)
                    values.append(Summary.Value(tag=SPS_TAG, simple_value=sps))
                self._last[key] = (float(step), wall)
            if values:
                when = None if self._clock_start is None else self._clock_start + wall
                self._add(writer, Summary(value=values), step, when)

    def _add(self, writer: _EventFile, summary, step: int, when: float | None = None) -> None:
        wall_time = time.time() if when is None else when
        writer.write(self._Event(step=step, wall_time=wall_time, summary=summary))

    def flush(self) -> None:
        for writer in self._writers.values():
            writer.flush()

    def close(self) -> None:
        """Flushes and closes the event files; safe to call twice (later writes do nothing)."""
        writers, self._writers = self._writers, {}
        self.open = False
        for writer in writers.values():
            writer.close()

    def __enter__(self) -> TensorBoardLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


MERGE_PREFIX = ".tb-merge-"  # a merged log being written; a stale one (a killed merge) is removed


def rewrite_log(
    run_dir: str | Path,
    members: Sequence[Any],
    flat_config: dict[str, Any],
    rows: Sequence[dict[str, Any]],
) -> Path:
    """Replaces `run_dir/tb/` with a log of `rows` (metrics.csv rows of every member, in
    update order): a merged multi-process run's series, one per agent, exactly as one
    process would have written them. Returns the new `tb/`.

    Written from scratch in a hidden sibling folder, then swapped in by two renames (the old
    log, if any, moved aside and removed): readers see the old log or the new one, and a
    kill between the renames leaves no `tb/`, which the next merge writes again. Events are
    stamped `now - (last wall_s - wall_s)`, as if each row were logged when it was trained.
    """
    run_dir = Path(run_dir)
    target = run_dir / TB_DIR
    refuse_link(target)
    for stale in run_dir.glob(f"{MERGE_PREFIX}*"):
        shutil.rmtree(stale, ignore_errors=True)
    staging = run_dir / f"{MERGE_PREFIX}{os.getpid()}-{time.time_ns()}"
    staging.mkdir()
    try:
        last_wall = max((float(r["wall_s"]) for r in rows), default=0.0)
        with TensorBoardLog(
            staging, members, flat_config, clock_start=time.time() - last_wall
        ) as log:
            log.write(rows)
        old = staging / "old"
        if target.exists():
            target.rename(old)
        (staging / TB_DIR).rename(target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target
