"""The `jaxppo` command's entry point (also `python -m jaxppo`).

Ctrl-C (or SIGTERM) while JAX is still importing, the first second of every command, would
otherwise surface as a traceback from deep inside an import or one of JAX's callbacks. So
the import runs with both signals only noted, and a noted signal ends the command with one
line before anything was written. A signal the process inherited as ignored stays ignored
(`system.signals`).
"""

from __future__ import annotations

import sys

from jaxppo.system import signals


def main() -> int:
    noted, previous = signals.note_signals(signals.inherited_ignored())
    try:
        from jaxppo.cli import main as cli_main
    finally:
        signals.restore(previous)
    if noted:
        print("jaxppo: interrupted while starting; nothing was written", file=sys.stderr)
        return 130
    return cli_main()


if __name__ == "__main__":
    sys.exit(main())
