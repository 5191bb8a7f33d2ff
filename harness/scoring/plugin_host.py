"""Plugin methods run in a process of their own, so that nothing a plugin does can end the run;
and the containment of a plugin call in the process that makes it (:func:`call_contained`).

A plugin is code the harness did not write: it may call ``os._exit``, fork, crash in native code
(a segfault), or hang where no signal reaches it. :class:`PluginHost` runs one plugin's calls in a
child process: a fresh Python (``python -m harness.scoring.plugin_host``, spawned, never forked
from this one), in a session and process group of its own, that imports the plugin by its
``module:NAME`` and answers one call at a time over two pipes (length-prefixed pickles).

* The parent sends the Frame once per frame (later calls on it send only the settings) and
  receives the plugin's return value, or the exception it raised (re-raised here as it was, or as
  a :class:`PluginError` where it cannot be pickled).
* A child that dies or exits during a call (``os._exit``, a signal such as SIGSEGV) is a
  :class:`PluginError` naming the plugin and how it ended; so is one
  with no answer after the plugin timeout (:func:`plugin_timeout`) plus
  :data:`KILL_GRACE_S`. Either way its whole process group is killed, so whatever the plugin
  forked goes with it; :func:`close_hosts` (the CLI calls it when a command ends) does the same
  for every host still running.
* A forked copy of the child that returns from the plugin call leaves at once without answering
  (only the process that read the request writes the reply).
* Timing: in the child, around the call. A plugin that reports its own passes (``timings_ms``)
  keeps them; one that reports none gets one pass, ``call``, its wall clock in the child. So a
  plugin's time never includes the transfer of the frame and the result between the processes.

The child selects the ssct backend the parent has and the LLVM target it holds pinned
(:func:`harness.frames.backend.pinned_llvm_target`), and sees the parent's ``sys.path`` and
current folder, so a plugin is found and computes there as it would in-process.
"""

from __future__ import annotations

import atexit
import contextlib
import importlib
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable

from harness.errors import HarnessError, interrupt_received

__all__ = [
    "PluginError",
    "PluginHost",
    "host_for",
    "close_hosts",
    "call_contained",
    "set_plugin_timeout",
    "plugin_timeout",
    "DEFAULT_PLUGIN_TIMEOUT",
    "KILL_GRACE_S",
    "CALL_PASS",
]

#: After the plugin timeout, how long the parent waits for the child's own "hung" answer before it
#: kills the child's process group.
KILL_GRACE_S = 5.0
#: The pass that holds a plugin call's wall clock (in the child) when the plugin reports no passes.
CALL_PASS = "call"
_HEADER = struct.Struct("<Q")
_POLL_S = 0.1


class PluginError(HarnessError):
    """A plugin method that cannot be loaded or that broke its contract (names the plugin)."""


def _plugin_error(message: str) -> Exception:
    return PluginError(message)


# -- containment in the process that calls the plugin --------------------------------------------------------------------------------------

#: Seconds one plugin call may take before it is reported as hung (--plugin-timeout, $SSCT_PLUGIN_TIMEOUT).
DEFAULT_PLUGIN_TIMEOUT = 600.0
#: After the limit, how long a call stuck where no signal reaches it (native code) gets before the
#: process leaves with exit 2 anyway.
HUNG_GRACE_S = 10.0
_timeout: list = [None]


def set_plugin_timeout(seconds: float | None) -> None:
    """The per-call limit of plugin methods (None: $SSCT_PLUGIN_TIMEOUT, else the default)."""
    if seconds is not None and not (isinstance(seconds, (int, float)) and 0 < seconds < float("inf")):
        raise HarnessError(f"--plugin-timeout must be a finite number of seconds > 0, got {seconds!r}")
    _timeout[0] = seconds


def plugin_timeout() -> float:
    """The per-call limit now in force, in seconds."""
    if _timeout[0] is not None:
        return float(_timeout[0])
    text = os.environ.get("SSCT_PLUGIN_TIMEOUT", "").strip()
    if not text:
        return DEFAULT_PLUGIN_TIMEOUT
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0 < v < float("inf"):
        raise HarnessError(f"$SSCT_PLUGIN_TIMEOUT must be a finite number of seconds > 0, got {text!r}")
    return v


class _Hung(BaseException):
    """Raised into a plugin call by the alarm when it ran past its limit."""


def call_contained(fn: Callable, args: tuple, label: str):
    """``fn(*args)``, with whatever it raises or does to the process made a :class:`PluginError`
    naming ``label``: ``SystemExit`` (sys.exit), a ``KeyboardInterrupt`` it raised itself (a real
    Ctrl-C passes through), any other BaseException, and a call that runs past :func:`plugin_timeout`
    (hung). An ordinary exception passes through unchanged, for the caller to report."""
    limit = plugin_timeout()
    try:
        with _time_limit(limit, label):
            return fn(*args)
    except _Hung:
        raise PluginError(
            f"plugin method {label} is hung: no result after {limit:g} s (--plugin-timeout, $SSCT_PLUGIN_TIMEOUT)"
        ) from None
    except Exception:  # the caller's to report (compare names the case; stability records a failed check)
        raise
    except KeyboardInterrupt:
        if interrupt_received():
            raise
        raise PluginError(f"plugin method {label} raised KeyboardInterrupt (no Ctrl-C was pressed)") from None
    except SystemExit as e:
        raise PluginError(
            f"plugin method {label} called sys.exit({e.code!r}); a method must return an ssct.Reflection"
        ) from None
    except BaseException as e:
        raise PluginError(f"plugin method {label} failed: {type(e).__name__}: {e}") from None


@contextlib.contextmanager
def _time_limit(limit: float, label: str):
    """SIGALRM raises :class:`_Hung` into the call after ``limit`` s (main thread only); a watchdog
    thread ends the process with exit 2 when even that does not return within HUNG_GRACE_S."""
    main = threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer")
    done = threading.Event()

    def watchdog():
        if not done.wait(limit + (HUNG_GRACE_S if main else 0.0)):
            sys.stderr.write(
                f"ssct-harness: error: plugin method {label} is hung: no result after {limit:g} s "
                f"(--plugin-timeout, $SSCT_PLUGIN_TIMEOUT); it does not return, so the run stops here\n"
            )
            sys.stderr.flush()
            os._exit(2)

    def alarm(_signum, _frame):
        raise _Hung

    threading.Thread(target=watchdog, name="plugin-watchdog", daemon=True).start()
    old = signal.signal(signal.SIGALRM, alarm) if main else None
    if main:
        signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        yield
    finally:
        if main:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
        done.set()


# -- the wire: length-prefixed pickles over a pipe --------------------------------------------------


def _send(fd: int, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view) :]


def _read_exact(fd: int, n: int, ready) -> bytes | None:
    """``n`` bytes from ``fd``; None at end of file. ``ready()`` is called before each read and
    may raise (the parent's death and timeout checks)."""
    chunks, got = [], 0
    while got < n:
        ready()
        chunk = os.read(fd, min(n - got, 1 << 22))
        if not chunk:
            return None
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def _receive(fd: int, ready=lambda: None):
    head = _read_exact(fd, _HEADER.size, ready)
    if head is None:
        return None
    body = _read_exact(fd, _HEADER.unpack(head)[0], ready)
    return None if body is None else pickle.loads(body)


# -- the parent's side --------------------------------------------------------------------------------


def _how_it_ended(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}"


class PluginHost:
    """One plugin's child process. ``call(frame, settings)`` returns what the plugin returned."""

    def __init__(self, source: str, label: str):
        self.source = source  #: module:NAME, imported in the child
        self.label = label  #: names the plugin in every error
        self._proc: subprocess.Popen | None = None
        self._to_child = self._from_child = -1
        self._frame = None  #: the frame the child holds (sent once, kept here so its id stays unique)

    # -- life cycle --
    def _start(self) -> None:
        from harness.frames.backend import pinned_target_name  # deferred: the child takes the parent's sys.path first
        from ssct import backend as ssct_backend  # deferred: the child takes the parent's sys.path first

        req_r, req_w = os.pipe()
        rep_r, rep_w = os.pipe()
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "harness.scoring.plugin_host", str(req_r), str(rep_w)],
                pass_fds=(req_r, rep_w),
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # its own process group: killed whole, never sent the terminal's Ctrl-C
                cwd=os.getcwd(),
            )
        except OSError as e:
            for fd in (req_r, req_w, rep_r, rep_w):
                os.close(fd)
            raise _plugin_error(f"plugin method {self.label}: cannot start its process: {e}") from None
        os.close(req_r)
        os.close(rep_w)
        self._to_child, self._from_child = req_w, rep_r
        self._frame = None
        hello = {
            "source": self.source,
            "label": self.label,
            "sys_path": list(sys.path),
            "backend": ssct_backend.active(),
            "llvm_target": pinned_target_name(),
        }
        self._exchange(("start", hello), deadline=None)

    def close(self) -> None:
        """Kill the child's whole process group (what the plugin forked too) and reap the child."""
        proc, self._proc = self._proc, None
        for fd in (self._to_child, self._from_child):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._to_child = self._from_child = -1
        self._frame = None
        if proc is None:
            return
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL is not refused
            pass
        _wait_group_gone(proc.pid)

    # -- one call --
    def call(self, frame, settings):
        """The plugin's return value for ``(frame, settings)``; what it raised is raised here."""
        limit = plugin_timeout()
        try:
            if self._proc is None:
                self._start()
            if self._frame is not frame:
                self._frame = None
                self._exchange(("frame", frame), deadline=None)
                self._frame = frame
            status, value = self._exchange(("call", settings), deadline=time.monotonic() + limit + KILL_GRACE_S)
        except BaseException:
            self.close()
            raise
        if status == "error":
            raise value
        return value

    def _exchange(self, message, deadline):
        """Send ``message`` and return the child's reply (status, value)."""
        try:
            _send(self._to_child, message)
        except BrokenPipeError:
            pass  # the child is gone: the read below reports how it ended
        reply = _receive(self._from_child, lambda: self._wait_readable(deadline))
        if reply is None:
            self._ended()
        if reply[0] == "fatal":  # the child could not import the plugin or set itself up
            raise _plugin_error(reply[1])
        return reply

    def _wait_readable(self, deadline) -> None:
        while True:
            r, _, _ = select.select([self._from_child], [], [], _POLL_S)
            if r:
                return
            if self._proc.poll() is not None:
                self._ended()
            if deadline is not None and time.monotonic() > deadline:
                raise _plugin_error(
                    f"plugin method {self.label} is hung: no result after {plugin_timeout():g} s "
                    f"(--plugin-timeout, $SSCT_PLUGIN_TIMEOUT); its process was killed"
                )

    def _ended(self):
        code = self._proc.wait()
        raise _plugin_error(
            f"plugin method {self.label} ended its process during a call: it {_how_it_ended(code)} "
            "(a method must return an ssct.Reflection)"
        )


def _group_members(pgid: int) -> list[int]:
    """The live (not zombie) processes of process group ``pgid`` (Linux ``/proc``; [] elsewhere)."""
    out = []
    for d in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            out.append(int(d))
    return out


def _wait_group_gone(pgid: int, timeout: float = 5.0) -> None:
    """Until SIGKILL has ended every process of the group (it is delivered, not yet acted on, when
    killpg returns), at most ``timeout`` s."""
    end = time.monotonic() + timeout
    while _group_members(pgid) and time.monotonic() < end:
        time.sleep(0.01)


_HOSTS: dict[str, PluginHost] = {}


def host_for(source: str, label: str) -> PluginHost:
    """The host of plugin ``source`` (one per plugin and process, started at its first call)."""
    host = _HOSTS.get(source)
    if host is None:
        host = _HOSTS[source] = PluginHost(source, label)
    return host


def close_hosts() -> None:
    """Kill every plugin process still running, with whatever it forked."""
    for host in list(_HOSTS.values()):
        host.close()


atexit.register(close_hosts)


# -- the child's side ---------------------------------------------------------------------------------


def _import_plugin(source: str):
    module_name, attr = source.split(":", 1)
    obj = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    from ssct import Method  # deferred: the child takes the parent's sys.path first

    return obj.run_fn if isinstance(obj, Method) else obj


def _portable_error(e: BaseException, label: str) -> BaseException:
    """``e`` where it survives pickling, else a PluginError with its text."""
    try:
        pickle.loads(pickle.dumps(e))
        return e
    except Exception:
        return _plugin_error(f"plugin method {label} failed: {type(e).__name__}: {e}")


def _serve(req_fd: int, rep_fd: int) -> None:
    """The child's loop: set up, then answer calls until the parent closes the pipe."""
    me = os.getpid()
    first = _receive(req_fd)
    if first is None:
        return
    hello = first[1]
    label = hello["label"]
    try:
        sys.path[:] = hello["sys_path"]
        from harness.frames.backend import pinned_llvm_target  # deferred: the child takes the parent's sys.path first
        from ssct import Reflection  # deferred: the child takes the parent's sys.path first
        from ssct import backend as ssct_backend  # deferred: the child takes the parent's sys.path first

        ssct_backend.set_backend(hello["backend"])
        if hello["llvm_target"]:
            pinned_llvm_target(hello["llvm_target"]).__enter__()  # held for the child's life
        run = _import_plugin(hello["source"])
    except BaseException as e:
        _send(rep_fd, ("fatal", f"plugin method {label}: its process could not load it: {type(e).__name__}: {e}"))
        return
    _send(rep_fd, ("ok", None))
    frame = None
    while True:
        msg = _receive(req_fd)
        if msg is None or msg[0] == "quit":
            return
        if msg[0] == "frame":
            frame = msg[1]
            _send(rep_fd, ("ok", None))
            continue
        try:
            t0 = time.perf_counter()
            out = call_contained(run, (frame, msg[1]), label)
            wall = (time.perf_counter() - t0) * 1e3
            if os.getpid() != me:  # a fork the plugin made, returning from the call: only the child answers
                os._exit(0)
            if isinstance(out, Reflection) and not out.timings_ms:
                out.timings_ms = {CALL_PASS: wall}
            reply = ("ok", out)
        except BaseException as e:
            if os.getpid() != me:
                os._exit(0)
            reply = ("error", _portable_error(e, label))
        try:
            _send(rep_fd, reply)
        except (pickle.PicklingError, TypeError, AttributeError) as e:
            msg = f"plugin method {label} returned a value that cannot be sent back: {type(e).__name__}: {e}"
            _send(rep_fd, ("error", _plugin_error(msg)))


def child_main(argv) -> None:
    """The child process: serve the parent's calls on the two pipe descriptors in ``argv``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and kills this group
    try:
        _serve(int(argv[1]), int(argv[2]))
    except BrokenPipeError:  # the parent is gone
        pass
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    # run as the module itself, not as __main__: what it sends back (PluginError) must unpickle by its real name
    from harness.scoring import plugin_host

    plugin_host.child_main(sys.argv)
