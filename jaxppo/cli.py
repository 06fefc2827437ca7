"""The `jaxppo` command line."""

from __future__ import annotations

import argparse
import sys

from jaxppo._version import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxppo", description="PPO for continuous control in pure JAX, fast on a CPU."
    )
    parser.add_argument("--version", action="version", version=f"jaxppo {__version__}")
    parser.add_subparsers(dest="command", metavar="COMMAND")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
