"""A run's agents over one process per core of this machine.

The agents (combinations x seeds) split into `processes` equal shares (`RunSpec.shard`);
process `k`, pinned to its own core, trains share `k` into `shards/<k>/` (`share.py`), and
this parent merges the finished shares into the run folder. Process 0 compiles (on every
core) while the others start and trace, and they then load its program from the persistent
compilation cache, so spreading a run over the cores does not multiply its compile time.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from jaxppo.errors import EXIT_USAGE, ProcessError, RunFolderError, TrainingInterrupted
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.shards import SHARDS, ShardTail, load_shards, read_shard_rows, shard_folder
from jaxppo.store.spec import RunSpec
from jaxppo.system.machine import available_cores
from jaxppo.training.clock import clock_since
from jaxppo.training.progress import Progress
from jaxppo.training.result import TrainResult, write_merged
from jaxppo.training.share import COMPILED

# A second process costs its own start-up, a slower compile for process 0 (the second one
# traces meanwhile), the load of the cached program and the merge (seconds on a CPU), so it
# pays only for work that takes one core several times that: each process gets at least
# this many env steps (all its agents together). `jaxppo bench`'s seeds table (whole
# commands) shows where two processes start to pay.
MIN_STEPS_PER_PROCESS = 2_000_000


def _work(spec: RunSpec) -> int:
    """Env steps the run takes, all its agents together."""
    return spec.config.num_updates * spec.config.batch_size * spec.agents


def default_processes(spec: RunSpec) -> int:
    """As many processes as cores, at most one per agent and one per `MIN_STEPS_PER_PROCESS`
    steps of work, splitting the agents evenly."""
    most = min(len(available_cores()), spec.agents, max(1, _work(spec) // MIN_STEPS_PER_PROCESS))
    for k in range(most, 0, -1):
        if spec.num_seeds % k == 0 or len(spec.combos) % k == 0:
            return k
    return 1


def describe_processes(spec: RunSpec, processes: int) -> str:
    """The one line a run prints about the processes it chose itself."""
    agents = spec.agents
    if processes > 1:
        return f"{processes} processes, one per core, share the {agents} agents"
    cores = len(available_cores())
    if agents <= 1 or cores <= 1:
        return ""
    if _work(spec) < 2 * MIN_STEPS_PER_PROCESS:
        return (
            f"1 process: {_work(spec):,} env steps in all is too little work to repay a second "
            f"process's start-up (two need {2 * MIN_STEPS_PER_PROCESS:,}, "
            f"{MIN_STEPS_PER_PROCESS:,} each; --processes {cores} to force it)"
        )
    return (
        f"1 process: the {agents} agents do not split evenly over {min(cores, agents)} "
        "processes (--processes K, K dividing the seeds or the combinations, to split them)"
    )


def train_local_processes(
    folder: RunFolder, spec: RunSpec, start: float, progress: bool
) -> TrainResult:
    """Trains `spec` in `spec.processes` pinned processes on this machine (the caller holds
    the run folder's lock), merges their shares and returns the merged `TrainResult`.

    All processes start at once; process 0 compiles and says when it has, and the others,
    having traced theirs meanwhile, then load the same program from the persistent
    compilation cache instead of compiling it again.
    """
    env = dict(os.environ)
    own_cache = None
    if env.get("JAXPPO_COMPILE_CACHE", "").lower() in ("0", "off", "false", "no"):
        # The processes share their one compile through a cache, so give them one.
        own_cache = tempfile.TemporaryDirectory(prefix="jaxppo-xla-")
        env["JAXPPO_COMPILE_CACHE"] = own_cache.name
    # One clock for every share: the run's seconds since this call started, after the
    # seconds its earlier calls took (the shards would otherwise each count from their own
    # start, and process 0 starts before the others).
    shares = _Shares(folder, env, clock_since(start, _run_wall(folder, spec)))
    watch = _SharesProgress(folder, spec, start, progress)
    failed: int | None = None  # the first process seen to fail (the others are then stopped)
    try:
        shares.start(spec.processes)
        while shares.running():
            failed = shares.first_failed()
            if failed is not None:
                break  # stop the others rather than merge a partial run
            time.sleep(1.0)
            watch.report()
        watch.report()  # the rows of the last second
    except KeyboardInterrupt:
        shares.stop()
        raise TrainingInterrupted(_interrupted(folder, spec)) from None
    finally:
        watch.close()
        messages = shares.end()
        if own_cache is not None:
            own_cache.cleanup()
    codes = [c.returncode for c in shares.children]
    if any(codes) or len(codes) < spec.processes:
        k = failed if failed is not None else next((i for i, c in enumerate(codes) if c), 0)
        if codes[k] == 130:
            raise TrainingInterrupted(_interrupted(folder, spec))
        raise _failure(k, spec.processes, codes[k], messages[k])
    try:
        return merge_shards(folder, spec, start)
    except KeyboardInterrupt:  # the shares are complete: a resume merges them again
        raise TrainingInterrupted(_interrupted(folder, spec)) from None


class _Shares:
    """A run's share processes: started together, watched, and ended together."""

    def __init__(self, folder: RunFolder, env: dict[str, str], clock) -> None:
        self.folder, self.env, self.clock = folder, env, clock
        self.cores = available_cores()
        self.children: list[subprocess.Popen] = []
        self.logs = []  # each child's stderr, read for its last one-line message

    def _launch(self, k: int) -> subprocess.Popen:
        log = tempfile.TemporaryFile(mode="w+")
        self.logs.append(log)
        # -P: the working directory is not searched first (envs.env_modules), as in the parent.
        cmd = [sys.executable, "-P", "-m", "jaxppo.training.share", str(self.folder.path)]
        cmd += ["--share", str(k), "--core", str(self.cores[k % len(self.cores)])]
        cmd += ["--parent", str(os.getpid())]  # a child dies with this process
        cmd += self.clock.to_args()
        child = subprocess.Popen(
            cmd,
            env=self.env,
            stdin=subprocess.PIPE if k else subprocess.DEVNULL,  # the go to load the program
            stdout=subprocess.PIPE,
            stderr=log,
            text=True,
        )
        self.children.append(child)
        return child

    def start(self, processes: int) -> None:
        """Starts every share; once process 0 has compiled (or ended), gives the others the
        go to load its program (a line), or, if it failed, an end of input."""
        first = self._launch(0)
        for k in range(1, processes):
            self._launch(k)  # they trace while process 0 compiles, then wait for its program
        compiled = False
        for line in first.stdout:  # until process 0 has compiled (or ended)
            if line.strip() == COMPILED:
                compiled = True
                break
        for child in self.children[1:]:
            with contextlib.suppress(OSError):  # a child that has already ended
                if compiled:
                    child.stdin.write("go\n")
                child.stdin.close()

    def running(self) -> bool:
        return any(c.poll() is None for c in self.children)

    def first_failed(self) -> int | None:
        """The first share whose process has ended with an error, if any."""
        return next((k for k, c in enumerate(self.children) if c.poll() not in (None, 0)), None)

    def stop(self) -> None:
        """Ctrl-C reached the whole process group; a SIGTERM reached only this process: pass
        it on. Each process stops at its next chunk boundary and keeps its last checkpoint."""
        for c in self.children:
            if c.poll() is None:
                c.send_signal(signal.SIGTERM)
        for c in self.children:
            c.wait()

    def end(self) -> list[str]:
        """Ends what still runs once one has failed, waits for all; each one's last message."""
        for c in self.children:
            if c.poll() is None and any(other.poll() for other in self.children):
                c.terminate()
        for c in self.children:
            c.wait()
            if c.stdout is not None:
                c.stdout.close()
        return [_last_message(log) for log in self.logs]


class _SharesProgress:
    """The run's progress bar, fed from the shards' metrics.csv as the shares write them."""

    def __init__(self, folder: RunFolder, spec: RunSpec, start: float, progress: bool) -> None:
        self.start, self.steps_per_row = start, spec.config.batch_size
        total = spec.config.num_updates * self.steps_per_row * spec.agents
        self.bar = Progress(total, 0, enabled=progress)
        self.tails = [ShardTail(shard_folder(folder, k)) for k in range(spec.processes)]
        self.shown = 0  # rows the bar has counted

    def report(self) -> None:
        for tail in self.tails:
            tail.poll()
        rows = sum(t.rows for t in self.tails)
        if rows > self.shown:
            # Every process's newest chunk: the mean of their mean returns.
            recent = [t.recent_return for t in self.tails if math.isfinite(t.recent_return)]
            sps = rows * self.steps_per_row / (time.perf_counter() - self.start)
            self.bar.update(
                (rows - self.shown) * self.steps_per_row,
                sps=sps,
                episode_return=float(np.mean(recent)) if recent else math.nan,
            )
            self.shown = rows

    def close(self) -> None:
        self.bar.close()


def _run_wall(folder: RunFolder, spec: RunSpec) -> float:
    """The run's `wall_s` so far: the largest any shard's metrics.csv holds (0 for none)."""
    wall = 0.0
    for k in range(spec.processes):
        shard = shard_folder(folder, k)
        if shard.holds_run():
            rows, _ = shard.read_metrics()
            wall = max([wall, *(float(r["wall_s"]) for r in rows)])
    return wall


def _interrupted(folder: RunFolder, spec: RunSpec) -> str:
    """What an interrupted multi-process run says: what its shards hold, and how to go on."""
    saved = [k for k in range(spec.processes) if shard_folder(folder, k).checkpoint_path.exists()]
    resume = folder.resume_hint(resumable=True)  # runs over processes are the jax backend's
    if not saved:
        return f"interrupted before any share finished an update ({resume})"
    return (
        f"interrupted; the last checkpoint of {len(saved)} of {spec.processes} shares is kept "
        f"in {folder.path / SHARDS} ({resume})"
    )


def _failure(k: int, processes: int, code: int, message: str) -> Exception:
    """The parent's one line for the process that failed first: its own line passed on (its
    exit status kept: 2 bad input, such as a corrupt checkpoint; 1 otherwise), or how it
    died."""
    detail = message.removeprefix("jaxppo: ").removeprefix("error: ")
    if code < 0:
        name = signal.Signals(-code).name if -code in signal.valid_signals() else str(-code)
        detail = detail or f"killed by {name}"
    where = f"process {k} of {processes} failed: {detail or f'exit {code}'}"
    return RunFolderError(where) if code == EXIT_USAGE else ProcessError(where)


def _last_message(log) -> str:
    """The last one-line message a process printed (`jaxppo: ...`), for the parent's error."""
    log.seek(0)
    lines = [line for line in log.read().splitlines() if line.startswith("jaxppo:")]
    log.close()
    return lines[-1] if lines else ""


def merge_shards(folder: RunFolder, spec: RunSpec, start: float) -> TrainResult:
    """Writes the run folder's merged metrics, checkpoint, curve and summary from its
    finished shards (all on this machine); returns the merged `TrainResult`."""
    state, updates = load_shards(folder, spec)
    if len(set(updates)) != 1:
        raise RunFolderError(
            f"the shards of {str(folder.path)!r} stand at different updates "
            f"({sorted(set(updates))}); finish them with jaxppo train --resume {folder.path}"
        )
    rows = read_shard_rows(folder, spec, upto_update=updates[0])
    summaries = [shard_folder(folder, k).read_summary() or {} for k in range(spec.processes)]
    timings = np.array(
        [
            [s.get("compile_s") or 0.0, s.get("steady_sps") or np.nan, s.get("total_s") or 0.0]
            for s in summaries
        ],
        float,
    )
    return write_merged(folder, spec, state, rows, timings, start)
