"""ssct-harness: the command-line entry point.

Each subcommand lives in its own module under ``harness.cli.commands`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from harness.errors import HarnessError

COMMANDS = [
    "references",
    "compare",
    "report",
    "export",
    "bench",
    "stability",
    "temporal",
    "check",
    "baseline",
    "ablation",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ssct-harness",
        description="Score screen-space glossy reflection methods (SSLR, HZCT, SSCT, SSSR) against Mitsuba 3 references.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"harness.cli.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"harness.cli.commands.{name}":
                raise
            continue  # command not built yet
        mod.register(sub)
    return parser


#: Exit status of an interrupted run (Ctrl-C, SIGINT): 128 + 2, as shells report it.
EXIT_INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    """Run one command. Exit status: what the command returns (0; 1 only for a finding such as a
    `check` regression), 2 for bad input, a failed run, any I/O failure (one line naming the path
    and the cause) or an internal error, 130 when interrupted. Never 1 for anything but a finding."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    prefix = f"ssct-harness {args.command}"
    try:
        return int(args.func(args) or 0)
    except HarnessError as e:
        print(f"{prefix}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        from harness.io.atomic import describe_oserror

        print(f"{prefix}: error: {describe_oserror(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"\n{prefix}: interrupted; partial files were removed, earlier reports and cache entries are as they were",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except MemoryError:
        print(f"{prefix}: error: out of memory", file=sys.stderr)
        return 2
    except Exception as e:  # a bug: keep the traceback, but never exit 1
        import traceback

        traceback.print_exc()
        print(f"{prefix}: internal error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
