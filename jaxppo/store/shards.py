"""The shards of a run split over processes: `shards/<k>/` holds share k as a run folder of
its own (its lock, metrics and checkpoints, so each share resumes by itself).

`load_shards` merges their checkpoints (for a run still training or interrupted, whose merged
checkpoint is missing or old); `ShardTail` follows a shard's metrics.csv as it grows.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.errors import RunFolderError
from jaxppo.store import checkpoint
from jaxppo.store.run_folder import SHARDS_DIR, RunFolder, refuse_link
from jaxppo.store.spec import RunSpec

SHARDS = SHARDS_DIR


def shard_folder(folder: RunFolder, index: int) -> RunFolder:
    return RunFolder(folder.path / SHARDS / str(index))


def check_shards(folder: RunFolder, spec: RunSpec) -> None:
    """Refuses, in one line, shards a resume must not use: a `shards` folder or a shard that
    is a symlink (a received folder could point a run's writes anywhere), or a number of
    shards the spec's processes cannot have made (an edited config.json: resuming would
    silently retrain every agent from scratch)."""
    root = folder.path / SHARDS
    refuse_link(root)
    if not root.exists():
        return
    shards = sorted(p for p in root.iterdir() if p.name.isdigit())
    for path in shards:
        refuse_link(path)
    # Fewer shards than processes is an interrupted start (a share not begun yet).
    if shards and (spec.processes == 1 or len(shards) > spec.processes):
        raise RunFolderError(
            f"{str(folder.path)!r} holds {len(shards)} shards but its config.json says "
            f"processes {spec.processes}; a run cannot change how its agents split (set "
            f"processes back to {len(shards)})"
        )


def load_shards(folder: RunFolder, spec: RunSpec):
    """`(stacked state, update)` merged from the shard checkpoints of a multi-process run
    (for a run still training or interrupted, whose merged checkpoint is missing or old)."""
    parts, updates = [], []
    for k in range(spec.processes):
        share, shard = spec.shard(k), shard_folder(folder, k)
        state, payload = checkpoint.load(
            shard.checkpoint_path, checkpoint.state_template(share), share.to_json()
        )
        parts.append(state)
        updates.append(int(payload["update"]))
    if len(set(updates)) != 1:
        raise RunFolderError(
            f"the shards of {str(folder.path)!r} stand at different updates ({updates}); "
            f"finish them with jaxppo train --resume {folder.path}"
        )
    merged_members = [m for k in range(spec.processes) for m in spec.shard_members(k)]
    order = [merged_members.index(m) for m in spec.members]
    state = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[np.asarray(order)], *parts)
    return state, updates[0]


class ShardTail:
    """Follows a shard's metrics.csv as it grows (for the parent's progress line): how many
    rows it holds and the mean return of the episodes its newest chunk finished."""

    def __init__(self, folder: RunFolder):
        self.path = folder.metrics_path
        self.offset = 0  # bytes of whole lines read so far
        self.rows = 0
        self.recent_return = math.nan
        self._column: int | None = None  # episode_return's index, from the header

    def poll(self) -> None:
        try:
            with self.path.open("rb") as f:
                if os.fstat(f.fileno()).st_size < self.offset:  # rewritten on resume: restart
                    self.offset, self.rows, self._column = 0, 0, None
                f.seek(self.offset)
                data = f.read()
        except OSError:
            return
        whole = data[: data.rfind(b"\n") + 1]  # a line still being written waits
        if not whole:
            return
        self.offset += len(whole)
        lines = whole.decode(errors="replace").splitlines()
        if self._column is None:
            self._column = lines.pop(0).split(",").index("episode_return")
        returns = []
        for line in lines:
            fields = line.split(",")
            try:
                returns.append(float(fields[self._column]))
            except (IndexError, ValueError):
                continue
        self.rows += len(lines)
        finite = [r for r in returns if math.isfinite(r)]
        if finite:
            self.recent_return = sum(finite) / len(finite)
