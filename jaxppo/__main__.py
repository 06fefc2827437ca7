"""The `jaxppo` command's entry point (also `python -m jaxppo`).

Ctrl-C (or SIGTERM) while JAX is still importing, the first second of every command, would
otherwise surface as a traceback from deep inside an import or one of JAX's callbacks. So
the import runs with both signals only noted, and a noted signal ends the command with one
line before anything was written; after the command has ended they are ignored. A
signal the process inherited as ignored stays ignored (`system.signals`).

`python -m jaxppo` puts the working directory first on `sys.path`; it is taken off before
anything else is imported, so that a module lying in the folder a command runs in (a
received run folder, say) is not imported in place of an installed one, and the command
imports what the `jaxppo` script imports (`envs.env_modules`: a module a `gym:` id names is
still found in the working directory, after the installed packages).
"""

from __future__ import annotations

import os
import sys

from jaxppo.system import signals


def _drop_working_directory() -> None:
    """Takes the working directory that `python -m` put first on `sys.path` off it."""
    if sys.path and not sys.flags.safe_path and sys.path[0] in ("", os.getcwd()):
        del sys.path[0]


def main() -> int:
    _drop_working_directory()
    noted, previous = signals.note_signals(signals.inherited_ignored())
    try:
        from jaxppo.cli import main as cli_main
    finally:
        signals.restore(previous)
    if noted:
        print("jaxppo: interrupted while starting; nothing was written", file=sys.stderr)
        return 130
    code = cli_main()
    # The command has ended (its files written, its line printed): a signal from here on,
    # while the interpreter exits, is ignored. Raised, nothing would catch it; and Python's
    # exit puts the default handlers back, which would end the process by the signal,
    # hiding the command's own status.
    signals.ignore_from_now()
    return code


if __name__ == "__main__":
    sys.exit(main())
