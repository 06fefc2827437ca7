"""The run folder: the one module that names, writes, reads and validates a run's files.

A run folder holds one training run of one or more seeds (trained together, stacked):

    config.json         the config, hyperparameters, first seed and number of seeds
    metrics.csv         one row per (update, seed), written before the checkpoint covering it
    checkpoint.msgpack  every seed's TrainState at one update, checksummed, written atomically
    summary.json        the machine-readable summary of the last training call
    curve.png           the learning curve (mean over seeds, with a band)
    .lock               held (flock) while one process writes the folder; removed after

Consistency: a chunk's metrics rows are appended and fsynced *before* the checkpoint that
covers them is renamed into place, so a kill at any instant leaves the rows of every update
the checkpoint holds; rows beyond the checkpoint (a kill between the two writes, or a torn
last line) are dropped on resume by an atomic rewrite. Every failure here is a
`RunFolderError` with one line naming the file.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import fcntl
import io
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from jaxppo.config import Config, ConfigError, HyperParams, from_dict, to_dict

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
CHECKPOINT_FILE = "checkpoint.msgpack"
SUMMARY_FILE = "summary.json"
CURVE_FILE = "curve.png"
LOCK_FILE = ".lock"
LOCK_ATTEMPTS = 5
RUN_FILES = (CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE)

FORMAT = 2  # of config.json: 2 added seeds, sweeps and processes (1 held one seed)
MAX_SEED = 2**64 - 1
FILE_MODE = 0o644


def _same_file(fd: int, path: Path) -> bool:
    """Whether `path` (not followed) still names the file open as `fd`."""
    try:
        there = os.stat(path, follow_symlinks=False)
    except OSError:
        return False
    here = os.fstat(fd)
    return (there.st_dev, there.st_ino) == (here.st_dev, here.st_ino)


class RunFolderError(ConfigError):
    """A run folder that cannot be used as asked: missing, corrupt, busy or unwritable."""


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

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(self.seed + i for i in range(self.num_seeds))

    @property
    def combos(self) -> tuple[Combo, ...]:
        return self.sweep or ((),)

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
        for combo in self.sweep:
            self.hparams.replace(**dict(combo)).validate()
        if self.processes > len(self.members):
            raise ConfigError(
                f"processes must be at most the number of agents ({len(self.members)}), "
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
        own = ("format", "seed", "num_seeds", "sweep", "processes")
        fields = {k: v for k, v in data.items() if k not in own}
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


# --- fault injection (tests) ---------------------------------------------------------------

FAULT_ENV = "JAXPPO_FAULT_INJECT"
_fault_hits: dict[str, int] = {}


def fault_point(name: str) -> None:
    """Kills this process with SIGKILL at a named instant when the environment asks for it.

    `JAXPPO_FAULT_INJECT=NAME:N` kills at the N-th time `NAME` is reached (e.g.
    `after-metrics:2`, `before-rename:metrics.csv:1`). The reliability tests use it to kill a
    real training process between two writes; unset (always, outside tests) it does nothing.
    """
    setting = os.environ.get(FAULT_ENV)
    if not setting:
        return
    target, _, count = setting.rpartition(":")
    if target != name:
        return
    _fault_hits[name] = _fault_hits.get(name, 0) + 1
    if _fault_hits[name] == int(count):
        os.kill(os.getpid(), 9)


# --- writing files ---------------------------------------------------------------------------


def write_atomic(path: Path, data: bytes) -> None:
    """Writes `data` to `path` via a same-folder temporary file, fsync and atomic rename.

    A reader (or a process killed at any instant) sees the old file or the new one, never a
    mix; the temporary file of a killed writer is named `.NAME.*.tmp` and never read.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, FILE_MODE)  # mkstemp's 0600 would differ from the folder's other files
        fault_point(f"before-rename:{path.name}")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _oserror(action: str, path: Path, e: OSError) -> RunFolderError:
    reason = "disk full" if e.errno == errno.ENOSPC else (e.strerror or str(e))
    return RunFolderError(f"cannot {action} {str(path)!r}: {reason}")


# --- metrics -----------------------------------------------------------------------------------


INTEGER_COLUMNS = ("combo", "seed", "update", "env_steps")


def _parse_row(row: dict[str, str], columns: Sequence[str], where: str) -> dict[str, float]:
    """A metrics row as numbers: integers exactly (a seed may be 2^64 - 1), the rest floats."""
    out = {}
    for name in columns:
        text = row.get(name)
        try:
            out[name] = int(text) if name in INTEGER_COLUMNS else float(text)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            kind = "an integer" if name in INTEGER_COLUMNS else "a number"
            raise RunFolderError(f"{where}: {name} must be {kind}, got {text!r}") from None
    return out


class RunFolder:
    """One run folder on disk. Readers use `open`; the single writer uses `create`/`resume`
    inside `lock()`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    # paths
    config_path = property(lambda self: self.path / CONFIG_FILE)
    metrics_path = property(lambda self: self.path / METRICS_FILE)
    checkpoint_path = property(lambda self: self.path / CHECKPOINT_FILE)
    summary_path = property(lambda self: self.path / SUMMARY_FILE)
    curve_path = property(lambda self: self.path / CURVE_FILE)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    # --- the one writer -------------------------------------------------------------------

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Holds the folder's write lock (creating the folder); refuses a second writer.

        `flock` is released by the kernel when its process dies, so a killed run never leaves
        a stale lock behind; the holder's pid is written into the lock file for the message.
        The lock file is never followed through a symlink (a folder received from someone
        else may plant one to make jaxppo truncate another file) and is removed on release.
        """
        self._make_folder()
        lock_path = self.path / LOCK_FILE
        flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
        for _ in range(LOCK_ATTEMPTS):
            try:
                fd = os.open(lock_path, flags, FILE_MODE)
            except OSError as e:
                if e.errno == errno.ELOOP:
                    raise RunFolderError(
                        f"{str(lock_path)!r} is a symlink; a run folder's files must be plain "
                        "files (remove it if you trust the folder)"
                    ) from None
                raise _oserror("write to", self.path, e) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise RunFolderError(
                    f"run folder {str(self.path)!r} is in use by another jaxppo process "
                    f"(pid {holder}); wait for it or use another --out"
                ) from None
            if _same_file(fd, lock_path):
                break
            # A holder removed the file between our open and our flock: lock the new one.
            os.close(fd)
        else:
            raise RunFolderError(f"could not lock run folder {str(self.path)!r}; try again")
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            yield
        finally:
            # Removed while still held, so a process that opened it meanwhile sees (above)
            # that its file is no longer the folder's and starts again.
            with contextlib.suppress(OSError):
                os.unlink(lock_path)
            os.close(fd)  # releases the lock

    def _make_folder(self) -> None:
        if str(self.path) in ("", "."):
            raise RunFolderError("the run folder must be a named folder, not the current one")
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"run folder {str(self.path)!r} exists and is not a folder")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise _oserror("create run folder", self.path, e) from None
        if not os.access(self.path, os.W_OK | os.X_OK):
            raise RunFolderError(
                f"cannot write to run folder {str(self.path)!r}: permission denied"
            )

    def owns(self, path: Path) -> bool:
        """Whether `path` is one of this folder's own files (when it holds a run): what no
        other command may write over."""
        own = (*RUN_FILES, CURVE_FILE, SUMMARY_FILE, LOCK_FILE)
        return path.parent == self.path and path.name in own and self.holds_run()

    def holds_run(self) -> bool:
        return any((self.path / name).exists() for name in RUN_FILES)

    def create(self, spec: RunSpec) -> None:
        """Starts a new run here (the folder must not hold one); call inside `lock()`."""
        if self.holds_run():
            raise RunFolderError(
                f"{str(self.path)!r} already holds a run; continue it with "
                f"jaxppo train --resume {self.path}, or pick another --out"
            )
        self._write_json(self.config_path, spec.to_json())
        self.rewrite_metrics([], spec.config)

    def write_summary(self, summary: dict[str, Any]) -> None:
        self._write_json(self.summary_path, summary)

    def _write_json(self, path: Path, data: dict) -> None:
        text = json.dumps(data, indent=2, allow_nan=False) + "\n"
        try:
            write_atomic(path, text.encode())
        except OSError as e:
            raise _oserror("write", path, e) from None

    @staticmethod
    def metric_columns(config: Config | None = None) -> tuple[str, ...]:
        from jaxppo.ppo.update import UpdateMetrics

        del config  # the same columns for every config today
        return ("combo", "seed", "update", "env_steps", "wall_s", *UpdateMetrics._fields[1:-1])

    def rewrite_metrics(self, rows: list[dict[str, Any]], config: Config | None = None) -> None:
        """Replaces metrics.csv with `rows` atomically (temp file + rename)."""
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=self.metric_columns(config), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        try:
            write_atomic(self.metrics_path, buffer.getvalue().encode())
        except OSError as e:
            raise _oserror("write", self.metrics_path, e) from None

    def append_metrics(self, rows: list[dict[str, Any]], config: Config | None = None) -> None:
        """Appends rows and fsyncs them (before the checkpoint that covers them is written)."""
        buffer = io.StringIO()
        csv.DictWriter(
            buffer, fieldnames=self.metric_columns(config), lineterminator="\n"
        ).writerows(rows)
        try:
            with self.metrics_path.open("a", newline="") as f:
                f.write(buffer.getvalue())
                f.flush()
                os.fsync(f.fileno())
        except OSError as e:
            raise _oserror("append to", self.metrics_path, e) from None

    # --- reading ----------------------------------------------------------------------------

    def read_spec(self) -> RunSpec:
        """The run's `RunSpec` from config.json; one-line `RunFolderError` when unusable."""
        if not self.path.is_dir():
            raise RunFolderError(f"{str(self.path)!r} is not a run folder (no such folder)")
        if not self.config_path.is_file():
            raise RunFolderError(f"{str(self.path)!r} is not a run folder (no {CONFIG_FILE})")
        try:
            data = json.loads(self.config_path.read_text())
        except (OSError, UnicodeDecodeError) as e:
            raise RunFolderError(f"cannot read {str(self.config_path)!r} ({e})") from None
        except json.JSONDecodeError as e:
            raise RunFolderError(f"{str(self.config_path)!r} is not valid JSON ({e})") from None
        return RunSpec.from_json(data, repr(str(self.config_path)))

    def read_metrics(self, upto_update: int | None = None) -> tuple[list[dict], bool]:
        """Rows of metrics.csv with `update <= upto_update` (all when None), as numbers.

        A torn last line (a kill mid-append) is dropped. Returns `(rows, clean)`, `clean`
        False when the file held anything beyond the returned rows (so a writer rewrites it).
        """
        path = self.metrics_path
        if not path.exists():
            return [], False
        if not path.is_file():
            raise RunFolderError(f"{str(path)!r} is not a file")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise RunFolderError(f"cannot read {str(path)!r} ({e})") from None
        columns = self.metric_columns()
        lines = text.split("\n")
        torn = bool(lines and lines[-1])  # a complete file ends with a newline
        if torn:
            lines = lines[:-1]
        lines = [line for line in lines if line]
        if not lines:
            return [], False
        if tuple(next(csv.reader([lines[0]]))) != columns:
            raise RunFolderError(f"{str(path)!r} has an unexpected header: {lines[0][:80]!r}")
        rows = []
        for number, line in enumerate(lines[1:], start=2):
            values = next(csv.reader([line]), [])
            if len(values) != len(columns):
                raise RunFolderError(f"{str(path)!r} line {number} is malformed: {line[:80]!r}")
            row = _parse_row(
                dict(zip(columns, values, strict=True)), columns, f"{path} line {number}"
            )
            if upto_update is None or row["update"] <= upto_update:
                rows.append(row)
        clean = not torn and len(rows) == len(lines) - 1
        return rows, clean

    def read_summary(self) -> dict[str, Any] | None:
        try:
            data = json.loads(self.summary_path.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            return None
        return data if isinstance(data, dict) else None
