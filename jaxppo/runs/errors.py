"""Failures as one line: what every `jaxppo` process (the command, or one of a run's worker
processes) prints instead of a traceback, and the exit status that goes with it."""

from __future__ import annotations

import sys
from collections.abc import Callable

from jaxppo.config import ConfigError

EXIT_FAILED = 1  # a run that failed: diverged, an OS error (a full disk), a failed check
EXIT_USAGE = 2  # bad input: flags, values, files
EXIT_INTERRUPTED = 130


def report_errors(work: Callable[[], int]) -> int:
    """Runs `work()`, turning every expected failure into one stderr line and an exit status."""
    from jaxppo.runs.trainer import TrainingDiverged

    try:
        return work()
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
    except TrainingDiverged as e:
        print(f"jaxppo: error: {e}", file=sys.stderr)
        return EXIT_FAILED
