"""One error type for everything a user can get wrong; the CLI prints it and exits 2.

Also the one record of a real Ctrl-C (SIGINT), which every stage may ask: the CLI's SIGINT
handler (``harness/cli/main.py``) calls :func:`note_interrupt`; :func:`interrupt_received` then
tells a ``KeyboardInterrupt`` the user caused from one that code raised (a plugin's, contained as
its failure), and lets the CLI map whatever an interrupted import or Dr.Jit loop raised to exit 130.
:func:`deferred_interrupts` holds a Ctrl-C back during steps that must not be cut in half
(imports, the Mitsuba variant) and raises it when they end; :func:`sigint_ignored` starts child
processes that ignore it.
"""

import contextlib
import signal


class HarnessError(Exception):
    """Bad input (scene, resolution, method, file) or a failed run, with a message that names the problem."""


class _Interrupts:
    received = False  #: a real SIGINT arrived in this process
    depth = 0  #: > 0 inside deferred_interrupts()


def note_interrupt() -> bool:
    """Record a real SIGINT; True when it must be raised now (False: inside deferred_interrupts)."""
    _Interrupts.received = True
    return _Interrupts.depth == 0


def interrupt_received() -> bool:
    """Whether a real SIGINT (Ctrl-C) has arrived in this process."""
    return _Interrupts.received


def clear_interrupt() -> None:
    """Forget a recorded SIGINT (the CLI does, before each in-process run)."""
    _Interrupts.received = False


@contextlib.contextmanager
def deferred_interrupts(*, raise_at_end: bool = True):
    """Hold a Ctrl-C back until the block ends, then raise it as KeyboardInterrupt (only recorded,
    with ``raise_at_end`` False: the CLI's module imports, which :func:`harness.cli.main.main` follows)."""
    _Interrupts.depth += 1
    try:
        yield
    finally:
        _Interrupts.depth -= 1
    if raise_at_end and _Interrupts.received and _Interrupts.depth == 0:
        raise KeyboardInterrupt


@contextlib.contextmanager
def sigint_ignored():
    """SIGINT ignored for the block (main thread only), so that processes started in it inherit
    that and keep it (asyncio replaces only Python's default handler): a Ctrl-C to the process
    group then stops this process alone (the Dask LocalCluster's workers). One pressed during the
    block is not seen."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
