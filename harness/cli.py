"""ssct-harness: the command-line entry point.

Each subcommand lives in its own module under ``harness.commands`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from .errors import HarnessError

COMMANDS = ["references", "compare", "report", "bench", "stability", "temporal", "check", "baseline"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ssct-harness",
        description="Score screen-space glossy reflection methods (SSLR, HZCT, SSCT) against Mitsuba 3 references.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"harness.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"harness.commands.{name}":
                raise
            continue          # command not built yet
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except HarnessError as e:
        print(f"ssct-harness {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
