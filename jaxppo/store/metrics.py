"""metrics.csv's columns and rows: the one place that turns a chunk's metrics into rows,
rows into per-agent column arrays, and back.

A row is one (update, agent): the agent's combination and seed, the update, its env steps,
the wall time when the row was written, then `LOGGED_METRICS`. Rows are
update-major (every agent of update u, then u + 1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from jaxppo.errors import RunFolderError
from jaxppo.ppo.update import UpdateMetrics
from jaxppo.store.spec import Member

KEY_COLUMNS = ("combo", "seed", "update", "env_steps", "wall_s")
# The fields of `UpdateMetrics` a run logs per update and agent (metrics.csv, TensorBoard), in
# column order; env_steps is the step axis and params_finite only a check, so neither is here.
LOGGED_METRICS = (
    "episode_return",
    "episodes",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_frac",
    "explained_variance",
    "learning_rate",
)
COLUMNS = (*KEY_COLUMNS, *LOGGED_METRICS)
INTEGER_COLUMNS = frozenset(("combo", "seed", "update", "env_steps"))


def chunk_rows(
    metrics: UpdateMetrics,
    members: Sequence[Member],
    first_update: int,
    count: int,
    wall_s: float,
) -> list[dict[str, Any]]:
    """Rows of one chunk's metrics (leaves `[S, L]`, the first `count` updates valid)."""
    rows = []
    for i in range(count):
        for k, (combo, seed) in enumerate(members):
            row = {
                "combo": combo,
                "seed": seed,
                "update": first_update + i,
                "env_steps": int(metrics.env_steps[k, i]),
                "wall_s": f"{wall_s:.3f}",
            }
            row.update({name: float(getattr(metrics, name)[k, i]) for name in LOGGED_METRICS})
            rows.append(row)
    return rows


def rows_to_columns(rows: Sequence[Mapping], members: Sequence[Member]) -> dict[str, np.ndarray]:
    """Rows as column arrays `[S, U]` in `members` order (every member's rows present)."""
    by_member: dict[Member, list[Mapping]] = {m: [] for m in members}
    for r in rows:
        by_member[Member(r["combo"], r["seed"])].append(r)
    return {
        name: np.asarray([[float(r[name]) for r in by_member[m]] for m in members], float).reshape(
            len(members), -1
        )
        for name in COLUMNS
    }


def columns_to_rows(columns: Mapping[str, np.ndarray], members: Sequence[Member]) -> list[dict]:
    """The inverse of `rows_to_columns`: update-major rows; combination and seed come from
    `members` (exact: a float column cannot hold the seed 2^64 - 1)."""
    rows = []
    for u in range(columns["update"].shape[1]):
        for k, (combo, seed) in enumerate(members):
            row: dict[str, Any] = {"combo": combo, "seed": seed}
            row["update"] = int(columns["update"][k, u])
            row["env_steps"] = int(columns["env_steps"][k, u])
            row["wall_s"] = f"{float(columns['wall_s'][k, u]):.3f}"
            row.update({name: float(columns[name][k, u]) for name in LOGGED_METRICS})
            rows.append(row)
    return rows


def parse_row(row: Mapping[str, str], where: str) -> dict[str, float]:
    """A row read from the file as numbers: integers exactly (a seed may be 2^64 - 1), the
    rest floats; `RunFolderError` naming the field otherwise."""
    out = {}
    for name in COLUMNS:
        text = row.get(name)
        try:
            out[name] = int(text) if name in INTEGER_COLUMNS else float(text)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            kind = "an integer" if name in INTEGER_COLUMNS else "a number"
            raise RunFolderError(f"{where}: {name} must be {kind}, got {text!r}") from None
    return out
