"""The one way tests run a `jaxppo` command, as a process or in this one, and the
one-line-error contract both are held to.

Every subprocess inherits the run's shared compile cache (`tests/conftest.py`) unless its
`env` says otherwise (`NO_CACHE`). `kill_at` runs the command under `tests/kill_at.py`,
which SIGKILLs it at a named instant; `cores` pins it to those CPU cores.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

TESTS = Path(__file__).parent
ROOT = TESTS.parent
KILL_AT = TESTS / "kill_at.py"
# No persistent cache: for a test whose subject is a real compile (one to interrupt, or
# numerics that a cached program from another process would not exercise).
NO_CACHE = {"JAXPPO_COMPILE_CACHE": "0"}
# A cluster's variables would make a subprocess join a job that is not there.
_CLUSTER_VARIABLES = ("SLURM_JOB_ID", "SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE")


def command(args: Iterable, kill_at: str | None = None, code: str | None = None) -> list[str]:
    """The argv of `jaxppo ARGS` run by this interpreter (under kill_at.py when asked), or
    of the script `code` with ARGS (`python -c CODE ARGS`: a run with a patched function)."""
    if code is not None:
        launcher = ["-c", code]
    else:
        launcher = ["-m", "jaxppo"] if kill_at is None else [str(KILL_AT), kill_at]
    return [sys.executable, *launcher, *map(str, args)]


def environment(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """This process's environment, less any cluster's variables, plus `env`."""
    out = {k: v for k, v in os.environ.items() if k not in _CLUSTER_VARIABLES}
    return {**out, **(env or {})}


def _pinned(cores):
    return None if cores is None else (lambda: os.sched_setaffinity(0, cores))


def jaxppo(
    *args,
    env: Mapping[str, str] | None = None,
    cwd: Path | str | None = None,
    timeout: float = 600,
    cores: Iterable[int] | None = None,
    kill_at: str | None = None,
    code: str | None = None,
) -> subprocess.CompletedProcess:
    """Runs `jaxppo ARGS` (or `python -c CODE ARGS`) to its end; stdout and stderr
    captured as text."""
    return subprocess.run(
        command(args, kill_at, code),
        capture_output=True,
        text=True,
        timeout=timeout,
        env=environment(env),
        cwd=cwd,
        preexec_fn=_pinned(cores),
    )


def start(
    *args,
    env: Mapping[str, str] | None = None,
    code: str | None = None,
    stdout: bool = True,
    **popen,
) -> subprocess.Popen:
    """Starts `jaxppo ARGS` (or `python -c CODE ARGS`) and returns at once, for a test that
    signals it or reads its folder live; stderr (and stdout unless told) piped as text."""
    pipes = {"stdout": subprocess.PIPE} if stdout else {}
    return subprocess.Popen(
        command(args, code=code),
        env=environment(env),
        text=True,
        stderr=subprocess.PIPE,
        **pipes,
        **popen,
    )


def one_line_error(proc, status=(1, 2)) -> str:
    """The failure contract: an exit status in `status`, one line on stderr, no traceback.
    Returns the line."""
    status = (status,) if isinstance(status, int) else tuple(status)
    assert proc.returncode in status, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr[-2000:]
    return lines[0]


def in_process_error(capsys, *args, status=(2,)) -> str:
    """Runs `main(ARGS)` in this process (no start-up, no compile when it fails early) and
    holds it to the same contract; returns the one line."""
    from jaxppo.cli import main

    capsys.readouterr()  # what came before is not this command's
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    status = (status,) if isinstance(status, int) else tuple(status)
    assert code in status, (code, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err[-2000:]
    return lines[0]


class Ran:
    """What `in_process` saw: the exit status and the two streams."""

    def __init__(self, returncode: int, stdout: str, stderr: str):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def in_process(capsys, *args) -> Ran:
    """Runs `main(ARGS)` in this process; the result reads as a finished subprocess's does
    (`returncode`, `stdout`, `stderr`), so a test can hold it to the same checks."""
    from jaxppo.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return Ran(code, captured.out, captured.err)


def free_port() -> int:
    """A loopback port nobody listens on now (for a `jax.distributed` job's coordinator)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_job(processes: int = 2) -> list[str]:
    """`jaxppo train` flags of a `processes`-process job on this machine (add
    `--process-id I`)."""
    port = free_port()
    return ["--coordinator", f"127.0.0.1:{port}", "--num-processes", str(processes)]
