"""The sweep folder: the one module that names, writes and reads a sweep's own files.

    sweep.json   what the sweep is: every group's run (its spec) and how to train it,
                 written atomically before the first group trains, so `jaxppo sweep
                 --resume DIR` needs no flags
    runs/<group>/  one run folder per static combination (`run_folder`)
    sweep.md, sweep.csv, results.json, sweep.png, curves.png, best.toml
                 the reports (`analysis.sweep_report`), written once every group finished
    .lock        held (flock) while one process writes the folder

Every file is written through `files.write_atomic` inside `lock()`; symlinks among the
folder's own entries are refused, and every failure is a one-line `RunFolderError`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

from jaxppo.errors import RunFolderError
from jaxppo.store.files import read_json, refuse_link, write_atomic
from jaxppo.store.run_folder import LOCK_FILE, LockedFolder, RunFolder, admit_env_module
from jaxppo.store.spec import RunSpec

# sweep.json: every group's spec; far past what a sweep of the most agents a run allows needs,
# checked before reading (a planted file could claim gigabytes).
MAX_PLAN_BYTES = 64 << 20

PLAN_FILE = "sweep.json"
RUNS_DIR = "runs"
TABLE_MD = "sweep.md"
TABLE_CSV = "sweep.csv"
RESULTS_JSON = "results.json"
FIGURE = "sweep.png"
CURVES = "curves.png"
BEST = "best.toml"
REPORTS = (TABLE_MD, TABLE_CSV, RESULTS_JSON, FIGURE, CURVES, BEST)
FORMAT = 1  # of sweep.json
# What a sweep's report may rank by (`jaxppo sweep --rank`; `analysis.sweep_report` says how
# each orders), the first the default.
RANKINGS = ("iqm", "worst", "mean")


class PlannedGroup(NamedTuple):
    """One static combination: its run folder's name under `runs/` and the run it trains."""

    label: str  # e.g. "num_envs=16" ("all" when nothing static is swept)
    spec: RunSpec  # `processes` 1 here; `SweepPlan.processes` says how to split it


class SweepPlan(NamedTuple):
    """What `sweep.json` records: the groups, in training order, and the sweep's axes."""

    groups: tuple[PlannedGroup, ...]
    traced: tuple[str, ...]  # hyperparameters swept within each group's one compile
    static: tuple[str, ...]  # config fields whose values make the groups
    processes: int | None  # as `--processes` gave it (None: each run chooses)
    rank: str = RANKINGS[0]  # what the report ranks by (`--rank`), so a resume ranks alike

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "traced": list(self.traced),
            "static": list(self.static),
            "processes": self.processes,
            "rank": self.rank,
            "groups": [{"label": g.label, "run": g.spec.to_json()} for g in self.groups],
        }

    @classmethod
    def from_json(cls, data: Any, where: str) -> SweepPlan:
        try:
            if data.get("format") != FORMAT:
                raise RunFolderError(f"{where} has format {data.get('format')!r}, not {FORMAT}")
            groups = tuple(
                PlannedGroup(_label(g["label"], where), RunSpec.from_json(g["run"], where))
                for g in data["groups"]
            )
            processes = data["processes"]
            if processes is not None and (not isinstance(processes, int) or processes < 1):
                raise RunFolderError(f"{where}: processes must be null or a positive integer")
            rank = data.get("rank", RANKINGS[0])  # a plan from before --rank: the default
            if rank not in RANKINGS:
                raise RunFolderError(f"{where}: rank must be one of {', '.join(RANKINGS)}")
            traced, static = tuple(data["traced"]), tuple(data["static"])
            plan = cls(groups, traced, static, processes, rank)
        except (AttributeError, KeyError, TypeError) as e:
            reason = f"{type(e).__name__}: {e}"
            raise RunFolderError(f"{where} is not a sweep record ({reason})") from None
        if not plan.groups:
            raise RunFolderError(f"{where} lists no groups")
        return plan


def _label(label: Any, where: str) -> str:
    """A group's folder name: one plain name under `runs/` (a record could name `../x`)."""
    if not isinstance(label, str) or label in ("", ".", "..") or "/" in label:
        raise RunFolderError(f"{where} names a group folder {label!r}; expected a plain name")
    return label


class SweepFolder(LockedFolder):
    """One sweep folder on disk; the single writer works inside `lock()`."""

    kind = "sweep folder"
    entries = (PLAN_FILE, RUNS_DIR, *REPORTS)

    plan_path = property(lambda self: self.path / PLAN_FILE)

    def run_folder(self, label: str) -> RunFolder:
        return RunFolder(self.path / RUNS_DIR / label)

    def owns(self, path: Path) -> bool:
        """Whether `path` is one of this folder's own files (when it holds a sweep): what no
        other command may write over."""
        own = (PLAN_FILE, *REPORTS, LOCK_FILE)
        return path.parent == self.path and path.name in own and self.plan_path.is_file()

    def check_new(self) -> None:
        """A new sweep writes a new, named folder: not the current one, not a file, not a
        folder that holds anything (one line, before anything trains)."""
        if str(self.path) in ("", "."):
            raise RunFolderError("the sweep folder must be a named folder, not the current one")
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"sweep folder {str(self.path)!r} exists and is not a folder")
        if self.plan_path.exists():
            raise RunFolderError(
                f"sweep folder {str(self.path)!r} already holds a sweep; finish it with "
                f"jaxppo sweep --resume {self.path}, or pick another --out"
            )
        if self.path.is_dir() and any(self.path.iterdir()):
            raise RunFolderError(
                f"sweep folder {str(self.path)!r} is not empty; pick another --out"
            )

    def write_plan(self, plan: SweepPlan) -> None:
        self.write(PLAN_FILE, (json.dumps(plan.to_json(), indent=2) + "\n").encode())

    def read_plan(self) -> SweepPlan:
        """The sweep's record; a one-line `RunFolderError` when there is none or it is bad."""
        where = repr(str(self.plan_path))
        if not self.path.is_dir():
            raise RunFolderError(f"{str(self.path)!r} is not a sweep folder (no such folder)")
        refuse_link(self.plan_path)
        if not self.plan_path.is_file():
            raise RunFolderError(f"{str(self.path)!r} is not a sweep folder (no {PLAN_FILE})")
        data = read_json(self.plan_path, MAX_PLAN_BYTES)
        if not isinstance(data, dict):
            raise RunFolderError(f"{where} must hold a JSON object")
        groups = data.get("groups")
        for group in groups if isinstance(groups, list) else ():
            run = group.get("run") if isinstance(group, dict) else None
            admit_env_module(run, self.path, self.plan_path)
        return SweepPlan.from_json(data, where)

    def write(self, name: str, data: bytes) -> Path:
        """Writes one of the sweep's own files atomically (call inside `lock()`)."""
        path = self.path / name
        refuse_link(path)
        try:
            write_atomic(path, data)
        except OSError as e:
            raise RunFolderError(f"cannot write {str(path)!r}: {e.strerror or e}") from None
        return path

    def remove(self, name: str) -> None:
        """Removes a stale report (a `best.toml` a resumed sweep no longer names)."""
        path = self.path / name
        refuse_link(path)
        path.unlink(missing_ok=True)
