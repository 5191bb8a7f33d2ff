"""harness: Mitsuba renders, scores, reports and the CLI around the ssct kernels.

Run as the program (``ssct-harness``, ``python -m harness``), the package's first act is to hold a
Ctrl-C back: a SIGINT that arrives while the command's modules import is recorded
(:func:`harness.errors.note_interrupt`) instead of raised into whatever import is running, and
:func:`harness.cli.main.main` then ends in exit 130 and one line. Imported as a library it leaves
SIGINT alone. (The built-in ``_signal`` and the already loaded ``sys`` come first: nothing that
reads a file runs before the handler is in place.)
"""

import _signal
import sys as _sys

_early = [False]  #: a SIGINT recorded before harness.errors was imported


def record_sigint(_signum, _frame) -> None:
    """The program's SIGINT handler until the CLI installs its own: record, never raise."""
    note = getattr(_sys.modules.get("harness.errors"), "note_interrupt", None)  # None while it imports
    if note is None:
        _early[0] = True
    else:
        note()


_program = bool(_sys.argv) and _sys.argv[0].rsplit("/", 1)[-1] in ("ssct-harness", "-m")
if _program and _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler:
    try:
        _signal.signal(_signal.SIGINT, record_sigint)
    except ValueError:  # not the main thread
        pass

from harness.errors import note_interrupt as _note_interrupt  # noqa: E402 - after the handler, on purpose

if _early[0]:
    _note_interrupt()
