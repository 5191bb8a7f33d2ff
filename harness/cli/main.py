"""ssct-harness: the command-line entry point.

Each subcommand lives in its own module under ``harness.cli.commands`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``.

Ctrl-C: the SIGINT handler is installed first, before any other import, and records every real
SIGINT (:func:`harness.errors.note_interrupt`). Whatever a run raises after one arrived (a
KeyboardInterrupt, or what an interrupted import or Dr.Jit loop turns it into: a RuntimeError, a
NameError, a SystemError, a HarnessError) ends in exit 130 and one line; the command imports and
the Mitsuba variant selection hold it back until they finish. As a program (``argv`` None) an
interrupted run then leaves at once, without the libraries' exit handlers.
"""

from __future__ import annotations

import signal
import sys

from harness import record_sigint
from harness.errors import HarnessError, clear_interrupt, deferred_interrupts, interrupt_received, note_interrupt


def _on_sigint(_signum, _frame) -> None:
    if note_interrupt():
        raise KeyboardInterrupt


def install_sigint_handler() -> None:
    """Record every SIGINT (and raise KeyboardInterrupt as Python does); an ignored SIGINT stays
    ignored. A KeyboardInterrupt that Python cannot raise (it arrived in a finalizer or a
    callback: "Exception ignored in ...") is dropped silently: the SIGINT is recorded, and the
    run ends in exit 130 all the same."""
    try:
        if signal.getsignal(signal.SIGINT) in (signal.default_int_handler, _on_sigint, record_sigint):
            signal.signal(signal.SIGINT, _on_sigint)
    except ValueError:  # not the main thread: Python's own handler stays
        pass
    if sys.unraisablehook is not _unraisable:
        _unraisable.previous = sys.unraisablehook
        sys.unraisablehook = _unraisable


def _unraisable(info) -> None:
    if isinstance(info.exc_value, KeyboardInterrupt) and interrupt_received():
        return
    _unraisable.previous(info)


_unraisable.previous = sys.unraisablehook

install_sigint_handler()

with deferred_interrupts(raise_at_end=False):  # a Ctrl-C during these imports: main() exits 130
    import argparse
    import importlib
    import logging
    import os
    import traceback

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

#: Path flags that an empty string cannot stand for (``--out ''`` is refused, not the current folder).
PATH_FLAGS = ("out", "baselines", "thresholds", "json", "cache_dir")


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
            raise HarnessError(
                f"command {name!r} is listed in harness.cli.main.COMMANDS, but its module "
                f"harness/cli/commands/{name}.py is missing"
            ) from None
        mod.register(sub)
    return parser


#: Exit status of an interrupted run (Ctrl-C, SIGINT): 128 + 2, as shells report it.
EXIT_INTERRUPTED = 130


def _check_paths(args) -> None:
    for name in PATH_FLAGS:
        if getattr(args, name, None) == "":
            flag = "--" + name.replace("_", "-")
            raise HarnessError(f"{flag} is empty: name a path ({flag} . for the current folder)")
    for name in ("out", "baselines"):
        if getattr(args, name, None):
            from harness.frames.cache import cache_root  # deferred: the frames stage, after the imports' guard
            from harness.frames.cache_guard import check_outside_cache  # deferred: as cache_root above

            check_outside_cache(getattr(args, name), "--" + name, cache_root(getattr(args, "cache_dir", None)))


def _run(args) -> int:
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    _check_paths(args)
    from harness.scoring.plugins import set_plugin_timeout  # deferred: harness.cli.main stays light

    set_plugin_timeout(getattr(args, "plugin_timeout", None))
    return int(args.func(args) or 0)


def exit_status(e: BaseException, prefix: str) -> int:
    """Print the one line of a run that raised ``e`` and return its exit status (130 or 2)."""
    if interrupt_received() or isinstance(e, KeyboardInterrupt):
        print(
            f"\n{prefix}: interrupted; partial files were removed, earlier reports and cache entries are as they were",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if isinstance(e, HarnessError):
        print(f"{prefix}: error: {e}", file=sys.stderr)
    elif isinstance(e, OSError):
        from harness.io.atomic import describe_oserror  # deferred: harness.cli.main stays light

        print(f"{prefix}: error: {describe_oserror(e)}", file=sys.stderr)
    elif isinstance(e, MemoryError):
        print(f"{prefix}: error: out of memory", file=sys.stderr)
    elif isinstance(e, SystemExit):
        print(f"{prefix}: error: the run called sys.exit({e.code!r}) (a plugin or a library?)", file=sys.stderr)
    else:  # a bug: keep the traceback, but never exit 1
        traceback.print_exception(e)
        print(f"{prefix}: internal error: {type(e).__name__}: {e}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Run one command. Exit status: what the command returns (0; 1 only for a finding such as a
    `check` regression), 2 for bad input, a failed run, any I/O failure (one line naming the path
    and the cause) or an internal error, 130 when interrupted. Never 1 for anything but a finding."""
    program = argv is None
    if not program:  # in-process (tests): a run of its own; the program keeps a Ctrl-C of its imports
        clear_interrupt()
    prefix = "ssct-harness"
    try:
        with deferred_interrupts():
            parser = build_parser()
        args = parser.parse_args(argv)
    except SystemExit:  # usage errors and --help: argparse's own exit status
        if not interrupt_received():
            raise
        return _leave(program, exit_status(KeyboardInterrupt(), prefix))
    except BaseException as e:
        return _leave(program, exit_status(e, prefix))
    prefix = f"ssct-harness {args.command}"
    try:
        rc = _run(args)
        if interrupt_received():  # a Ctrl-C that something swallowed
            raise KeyboardInterrupt
    except BaseException as e:
        rc = exit_status(e, prefix)
    return _leave(program, rc)


def _leave(program: bool, rc: int) -> int:
    if "harness.scoring.plugin_host" in sys.modules:  # the run's plugin processes, and what they forked
        sys.modules["harness.scoring.plugin_host"].close_hosts()
    if program and rc == EXIT_INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_INTERRUPTED)  # no library teardown on a half-finished state (Dr.Jit, Dask)
    return rc


if __name__ == "__main__":
    sys.exit(main())
