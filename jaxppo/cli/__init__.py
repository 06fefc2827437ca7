"""The `jaxppo` command line: train, sweep, eval, plot, bench, check.

Errors a user can make (bad flags, bad values, missing or corrupt files) end the process with
exit status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import sys

from jaxppo.cli import commands
from jaxppo.cli.parser import build_parser
from jaxppo.errors import report_errors
from jaxppo.system import signals

__all__ = ["build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    """Runs one command; every expected failure is one line on stderr, never a traceback.

    Exit status: 0 success, 1 a failed run (diverged, a failed check, an OS error such as a
    full disk), 2 bad input (flags, values, files), 130 interrupted.
    """
    # SIGTERM (a cluster's or a user's `kill`) takes the Ctrl-C path: the run stops, keeps
    # its checkpoint and says how to resume; a second signal waits for that (system.signals).
    signals.stop_on_first_signal(signals.inherited_ignored())
    return report_errors(lambda: _dispatch(argv))


def _dispatch(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)  # argv: `train --preset NAME --help` shows NAME's values
    args = parser.parse_args(argv)
    args.argv = list(argv)  # a process of a jax.distributed job runs it again, watched
    if args.command is None:
        parser.print_help()
        return 0
    if getattr(args, "trust_env_module", False):
        from jaxppo.envs import env_modules

        env_modules.trust(env_modules.EVERY_MODULE)
    return {
        "train": commands.run_train,
        "sweep": commands.run_sweep,
        "eval": commands.run_eval,
        "bench": commands.run_bench,
        "check": commands.run_check,
        "plot": commands.run_plot,
    }[args.command](args)
