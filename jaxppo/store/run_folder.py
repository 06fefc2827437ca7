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
import datetime
import errno
import fcntl
import io
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from jaxppo.envs import env_modules
from jaxppo.errors import RunFolderError
from jaxppo.store.files import FILE_MODE, read_bounded, read_json, refuse_link, write_atomic
from jaxppo.store.metrics import COLUMNS, parse_row
from jaxppo.store.spec import RunSpec

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
CHECKPOINT_FILE = "checkpoint.msgpack"
SUMMARY_FILE = "summary.json"
CURVE_FILE = "curve.png"
LOCK_FILE = ".lock"
TB_DIR = "tb"  # TensorBoard's event files (store.tensorboard)
SHARDS_DIR = "shards"  # the shares of a run over processes (store.shards)
LOCK_ATTEMPTS = 5
RUN_FILES = (CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE)


RUNS_DIR = "runs"  # where a run without --out goes
NO_PRESET = "custom"  # the name part of a run that started from no preset


def _safe(part: str) -> str:
    """`part` as one folder name: every character but letters, digits, `.`, `_` and `-`
    becomes `-` (`brax:ant` -> `brax-ant`; an env id may hold `:` or `/`)."""
    return re.sub(r"[^A-Za-z0-9._-]", "-", part).strip(".") or "-"


def default_run_path(
    env_id: str,
    preset: str | None,
    seed: int,
    num_seeds: int = 1,
    now: datetime.datetime | None = None,
) -> Path:
    """`runs/<env>__<preset>__<seed>__<time>`, CleanRL's layout, so a folder says what it
    trained: `runs/CartPole-v1__cartpole__0__20261213-120000-123456` (seeds `0-15` for
    several; `custom` for no preset; microseconds keep runs started together apart)."""
    seeds = str(seed) if num_seeds == 1 else f"{seed}-{seed + num_seeds - 1}"
    when = (now or datetime.datetime.now()).strftime("%Y%m%d-%H%M%S-%f")
    parts = (_safe(env_id), _safe(preset or NO_PRESET), seeds, when)
    return Path(RUNS_DIR) / "__".join(parts)


def _same_file(fd: int, path: Path) -> bool:
    """Whether `path` (not followed) still names the file open as `fd`."""
    try:
        there = os.stat(path, follow_symlinks=False)
    except OSError:
        return False
    here = os.fstat(fd)
    return (there.st_dev, there.st_ino) == (here.st_dev, here.st_ino)


def _oserror(action: str, path: Path, e: OSError) -> RunFolderError:
    reason = "disk full" if e.errno == errno.ENOSPC else (e.strerror or str(e))
    return RunFolderError(f"cannot {action} {str(path)!r}: {reason}")


# --- reading files ---------------------------------------------------------------------------

# A run folder may come from someone else: its files are read only up to the size the run
# they claim to hold can write, checked before a byte is read (a 20 GB sparse checkpoint or a
# 1 GB metrics.csv of short lines would otherwise take gigabytes of memory).
MAX_JSON_BYTES = 1 << 20  # config.json, summary.json: a few KiB even for a sizeable sweep
MAX_FIELD_BYTES = 32  # of one metrics.csv value: a 64-bit seed (20 digits), a float's repr


def admit_env_module(data: Any, folder: Path, where: Path) -> None:
    """Before a received folder's spec is parsed (which makes its env): the module its
    `gym:` env id names is imported from installed packages only (`envs.env_modules`); a
    one-line `RunFolderError` otherwise."""
    env = data.get("env") if isinstance(data, dict) else None
    try:
        env_modules.admit_received(env, folder)
    except ValueError as e:
        raise RunFolderError(f"{str(where)!r}: {e}") from None


def metrics_limit(spec: RunSpec) -> int:
    """The most bytes metrics.csv of `spec` can hold: a header and one row per update and
    agent, each field at most `MAX_FIELD_BYTES`."""
    rows = 1 + spec.config.num_updates * spec.agents
    return rows * (MAX_FIELD_BYTES + 1) * len(COLUMNS)


class LockedFolder:
    """A folder one jaxppo process writes at a time: `lock()` creates it, holds its `.lock`
    and refuses symlinks among its own entries. `kind` names it in messages; `entries` are
    the names a writer must never follow through a symlink."""

    kind = "folder"
    entries: tuple[str, ...] = ()

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r})"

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
                        f"{str(lock_path)!r} is a symlink; a {self.kind}'s files must be plain "
                        "files (remove it if you trust the folder)"
                    ) from None
                raise _oserror("write to", self.path, e) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise RunFolderError(
                    f"{self.kind} {str(self.path)!r} is in use by another jaxppo process "
                    f"(pid {holder}); wait for it or use another --out"
                ) from None
            if _same_file(fd, lock_path):
                break
            # A holder removed the file between our open and our flock: lock the new one.
            os.close(fd)
        else:
            raise RunFolderError(f"could not lock {self.kind} {str(self.path)!r}; try again")
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self._refuse_links()
            yield
        finally:
            # Removed while still held, so a process that opened it meanwhile sees (above)
            # that its file is no longer the folder's and starts again.
            with contextlib.suppress(OSError):
                os.unlink(lock_path)
            os.close(fd)  # releases the lock

    def _refuse_links(self) -> None:
        """A writer never writes through a symlink among the folder's own entries (a folder
        received from someone else could point metrics, checkpoints or logs anywhere)."""
        for name in self.entries:
            refuse_link(self.path / name)

    def _make_folder(self) -> None:
        if str(self.path) in ("", "."):
            raise RunFolderError(f"the {self.kind} must be a named folder, not the current one")
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"{self.kind} {str(self.path)!r} exists and is not a folder")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise _oserror(f"create {self.kind}", self.path, e) from None
        if not os.access(self.path, os.W_OK | os.X_OK):
            raise RunFolderError(
                f"cannot write to {self.kind} {str(self.path)!r}: permission denied"
            )


class RunFolder(LockedFolder):
    """One run folder on disk. Readers use `open`; the single writer uses `create`/`resume`
    inside `lock()`."""

    kind = "run folder"
    entries = (*RUN_FILES, SUMMARY_FILE, CURVE_FILE, TB_DIR, SHARDS_DIR)

    # paths
    config_path = property(lambda self: self.path / CONFIG_FILE)
    metrics_path = property(lambda self: self.path / METRICS_FILE)
    checkpoint_path = property(lambda self: self.path / CHECKPOINT_FILE)
    summary_path = property(lambda self: self.path / SUMMARY_FILE)
    curve_path = property(lambda self: self.path / CURVE_FILE)

    def owns(self, path: Path) -> bool:
        """Whether `path` is one of this folder's own files (when it holds a run): what no
        other command may write over."""
        own = (*RUN_FILES, CURVE_FILE, SUMMARY_FILE, LOCK_FILE)
        return path.parent == self.path and path.name in own and self.holds_run()

    def holds_run(self) -> bool:
        return any((self.path / name).exists() for name in RUN_FILES)

    def resume_hint(self, resumable: bool) -> str:
        """How a stopped run in this folder goes on, for a backend whose runs are
        `resumable` or not: advice that works."""
        if resumable:
            return f"resume with: jaxppo train --resume {self.path}"
        return "gymnasium-backend runs cannot be resumed"

    def _held_backend(self) -> str | None:
        """The env_backend config.json records, read as plain JSON (nothing imported), or
        None when it cannot be read."""
        try:
            backend = json.loads(self.config_path.read_text()).get("env_backend")
        except (OSError, ValueError, AttributeError):
            return None
        return backend if isinstance(backend, str) else None

    def create(self, spec: RunSpec) -> None:
        """Starts a new run here (the folder must not hold one); call inside `lock()`."""
        if self.holds_run():
            if self._held_backend() == "gymnasium":
                how = "a gymnasium-backend run, which cannot be resumed"
            else:
                how = f"continue it with jaxppo train --resume {self.path}"
            raise RunFolderError(
                f"{str(self.path)!r} already holds a run ({how}); pick another --out"
            )
        self._write_json(self.config_path, spec.to_json())
        self.rewrite_metrics([])

    def write_summary(self, summary: dict[str, Any]) -> None:
        self._write_json(self.summary_path, summary)

    def _write_json(self, path: Path, data: dict) -> None:
        text = json.dumps(data, indent=2, allow_nan=False) + "\n"
        try:
            write_atomic(path, text.encode())
        except OSError as e:
            raise _oserror("write", path, e) from None

    def rewrite_metrics(self, rows: list[dict[str, Any]]) -> None:
        """Replaces metrics.csv with `rows` atomically (temp file + rename)."""
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        try:
            write_atomic(self.metrics_path, buffer.getvalue().encode())
        except OSError as e:
            raise _oserror("write", self.metrics_path, e) from None

    def append_metrics(self, rows: list[dict[str, Any]]) -> None:
        """Appends rows and fsyncs them (before the checkpoint that covers them is written)."""
        buffer = io.StringIO()
        csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n").writerows(rows)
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
        data = read_json(self.config_path, MAX_JSON_BYTES)
        admit_env_module(data, self.path, self.config_path)
        return RunSpec.from_json(data, repr(str(self.config_path)))

    def read_metrics(self, upto_update: int | None = None) -> tuple[list[dict], bool]:
        """Rows of metrics.csv with `update <= upto_update` (all when None), as numbers.

        A torn last line (a kill mid-append) is dropped. Returns `(rows, clean)`, `clean`
        False when the file held anything beyond the returned rows (so a writer rewrites it).
        """
        path = self.metrics_path
        if not path.exists() and not path.is_symlink():
            return [], False
        limit = metrics_limit(self.read_spec())
        try:
            text = read_bounded(path, limit).decode()
        except UnicodeDecodeError as e:
            raise RunFolderError(f"cannot read {str(path)!r} ({e})") from None
        columns = COLUMNS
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
            row = parse_row(dict(zip(columns, values, strict=True)), f"{path} line {number}")
            if upto_update is None or row["update"] <= upto_update:
                rows.append(row)
        clean = not torn and len(rows) == len(lines) - 1
        return rows, clean

    def read_summary(self) -> dict[str, Any] | None:
        try:
            data = json.loads(read_bounded(self.summary_path, MAX_JSON_BYTES).decode())
        except (RunFolderError, json.JSONDecodeError, UnicodeDecodeError):
            return None
        return data if isinstance(data, dict) else None
