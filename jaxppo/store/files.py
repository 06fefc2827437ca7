"""Reading and writing a folder's files safely: atomic writes, bounded reads that never follow
a symlink, and the one-line refusal of a link. Every failure is a `RunFolderError` naming the
file."""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

from jaxppo.errors import RunFolderError

FILE_MODE = 0o644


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
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_bounded(path: Path, limit: int) -> bytes:
    """The bytes of the plain file `path`, never followed through a symlink, refused in one
    line (`RunFolderError`) when it holds more than `limit` bytes."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError as e:
        if e.errno == errno.ELOOP:
            refuse_link(path)
        raise RunFolderError(f"cannot read {str(path)!r} ({e.strerror or e})") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise RunFolderError(f"{str(path)!r} is not a file")
    with os.fdopen(fd, "rb") as f:
        if info.st_size > limit:
            raise RunFolderError(
                f"{str(path)!r} holds {info.st_size:,} bytes, more than the {limit:,} its run "
                "can write; refused before reading (a damaged or planted file)"
            )
        return f.read(limit + 1)[:limit]


def read_json(path: Path, limit: int) -> Any:
    """The JSON value in `path`, read as `read_bounded` reads; one line when it is not text
    or not JSON."""
    try:
        return json.loads(read_bounded(path, limit).decode())
    except UnicodeDecodeError as e:
        raise RunFolderError(f"cannot read {str(path)!r} ({e})") from None
    except json.JSONDecodeError as e:
        raise RunFolderError(f"{str(path)!r} is not valid JSON ({e})") from None


def refuse_link(path: Path) -> None:
    """A one-line `RunFolderError` when `path` is a symlink (never followed by a writer)."""
    if path.is_symlink():
        raise RunFolderError(
            f"{str(path)!r} is a symlink; a run folder's files must be plain files "
            "(remove it if you trust the folder)"
        )
