"""Every failure jaxppo expects, and how a process reports one: a single stderr line and an
exit status, never a traceback.

The types nest by what the user must do: a `ConfigError` is bad input (a flag, a value, a
file) and exits 2; its `RunFolderError` names an unusable run folder and its
`CheckpointError` an unusable checkpoint. A run that fails once started (`TrainingDiverged`,
an env that raised, `EnvFailed`, an OS error such as a full disk) exits 1; an interrupted
one (`TrainingInterrupted`, Ctrl-C, SIGTERM) exits 130.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator

EXIT_FAILED = 1  # a run that failed: diverged, an OS error (a full disk), a failed check
EXIT_USAGE = 2  # bad input: flags, values, files
EXIT_INTERRUPTED = 130


class ConfigError(ValueError):
    """Bad input: an invalid config field, flag value or file; the message names it."""


class RunFolderError(ConfigError):
    """A run folder that cannot be used as asked: missing, corrupt, busy or unwritable."""


class CheckpointError(RunFolderError):
    """A missing, corrupt or mismatched checkpoint."""


class UsageError(Exception):
    """A bad command line; its message is the whole line printed (exit status 2)."""


class ClusterError(RuntimeError):
    """A `jax.distributed` job that could not form (a process missing, a port in use)."""


class ProcessError(RuntimeError):
    """A process of a run over processes failed: killed, or stopped by its own error."""


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite (the last good checkpoint is kept)."""


def first_line(error: BaseException, default: str = "") -> str:
    """The first line of `error`'s message (surrounding blank space dropped), or `default`
    for an empty one: what a one-line report quotes of someone else's error."""
    text = str(error).strip()
    return text.splitlines()[0] if text else default


class EnvFailed(RuntimeError):
    """Someone else's env (a `gym:` env, gymnasium's twin) raised, or returned what jaxppo
    cannot use; the message names the env, the call and the env's own error."""


@contextlib.contextmanager
def env_call(env_id: str, call: str) -> Iterator[None]:
    """Inside, an exception the env raises becomes one `EnvFailed` line naming `env_id`,
    the `call` (reset, step, render) and the env's error (an interrupt passes through)."""
    try:
        yield
    except (EnvFailed, ConfigError):
        raise
    except Exception as e:
        said = first_line(e)
        said = f": {said}" if said else ""
        if isinstance(e, EOFError | BrokenPipeError | ConnectionResetError):
            said += " (a worker process of its vector env ended)"
        raise EnvFailed(f"{env_id}: its {call} raised {type(e).__name__}{said}") from None


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during training; the message says what was kept and how to go on."""


def report_errors(work: Callable[[], int]) -> int:
    """Runs `work()`, turning every expected failure into one stderr line and an exit status."""
    try:
        return work()
    except UsageError as e:
        print(e, file=sys.stderr)
        return EXIT_USAGE
    except ConfigError as e:  # includes RunFolderError and CheckpointError
        print(f"jaxppo: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as e:
        message = str(e) or "interrupted before training started; nothing was written"
        print(f"jaxppo: {message}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as e:
        where = f": {e.filename}" if e.filename else ""
        print(f"jaxppo: error: {e.strerror or e}{where}", file=sys.stderr)
        return EXIT_FAILED
    except (TrainingDiverged, ClusterError, ProcessError, EnvFailed) as e:
        print(f"jaxppo: error: {e}", file=sys.stderr)
        return EXIT_FAILED
