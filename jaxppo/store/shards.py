"""The shards of a run split over processes: `shards/<k>/` holds share k as a run folder of
its own (its lock, metrics and checkpoints, so each share resumes by itself).

`load_shards` stacks their latest checkpoints and `read_shard_rows` merges their metrics (for a
run still training or interrupted, whose merged files are missing or old); `ShardTail`
follows a shard's metrics.csv as it grows.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.errors import RunFolderError
from jaxppo.store import checkpoint
from jaxppo.store.files import refuse_link
from jaxppo.store.run_folder import SHARDS_DIR, RunFolder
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
    """`(stacked state, updates)` from the shard checkpoints of a multi-process run (for a
    run still training or interrupted, whose merged checkpoint is missing or old): each
    shard's latest, so `updates` (one per member, in `spec.members` order) may differ while
    the shares train side by side. Read-only: nothing is locked or written."""
    parts, updates = [], []
    for k in range(spec.processes):
        share, shard = spec.shard(k), shard_folder(folder, k)
        if not shard.checkpoint_path.exists():
            raise RunFolderError(
                f"share {k} of {str(folder.path)!r} has no checkpoint yet (no update of it "
                "has finished)"
            )
        state, payload = checkpoint.load(
            shard.checkpoint_path, checkpoint.state_template(share), share.to_json()
        )
        parts.append(state)
        updates += [int(payload["update"])] * len(spec.shard_members(k))
    merged_members = [m for k in range(spec.processes) for m in spec.shard_members(k)]
    order = [merged_members.index(m) for m in spec.members]
    state = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[np.asarray(order)], *parts)
    return state, tuple(updates[i] for i in order)


def read_shard_rows(folder: RunFolder, spec: RunSpec, upto_update: int | None = None):
    """Every shard's metrics rows merged in the run's numbering (a share of a sweep numbers
    its combinations from 0), ordered by update then member; up to the update every shard
    has reached (`upto_update` lowers it). Read-only: a run still training may be read."""
    shards = [shard_folder(folder, k) for k in range(spec.processes)]
    per_shard = [s.read_metrics(upto_update)[0] if s.holds_run() else [] for s in shards]
    reached = min((max((r["update"] for r in rows), default=0) for rows in per_shard), default=0)
    rows = []
    for k, shard_rows in enumerate(per_shard):
        local = {
            (m.combo, m.seed): g
            for m, g in zip(spec.shard(k).members, spec.shard_members(k), strict=True)
        }
        for row in shard_rows:
            if row["update"] <= reached:
                row["combo"] = local[(row["combo"], row["seed"])].combo
                rows.append(row)
    rows.sort(key=lambda r: (r["update"], spec.members.index((r["combo"], r["seed"]))))
    return rows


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
