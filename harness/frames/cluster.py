"""The Dask cluster the references render on: ``--workers N`` (a LocalCluster on this machine)
or ``--scheduler ADDRESS`` (an existing cluster), configured once per command and shut down after
it (:func:`configure`, :func:`shutdown`); :mod:`harness.frames.distributed` submits the renders
through its session (:func:`get_session`).

Every wait is bounded: connecting to a scheduler (and waiting for its first worker) takes at most
:func:`connect_timeout` seconds (``$SSCT_DASK_TIMEOUT``, default 10), after which the command
exits 2 naming the address (docs/scale.md).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
from urllib.parse import urlsplit

from harness.errors import HarnessError, sigint_ignored

__all__ = [
    "configure",
    "configured",
    "shutdown",
    "get_session",
    "Session",
    "connect_timeout",
    "MAX_WORKERS",
    "DEFAULT_TIMEOUT_S",
]

log = logging.getLogger("harness.frames.distributed")

#: Upper bound of ``--workers``.
MAX_WORKERS = 256
#: Default seconds to reach a scheduler and its first worker.
DEFAULT_TIMEOUT_S = 10.0

_config: dict | None = None
_session = None


def connect_timeout() -> float:
    """Seconds allowed to reach the scheduler and see a worker ($SSCT_DASK_TIMEOUT, default 10)."""
    try:
        t = float(os.environ.get("SSCT_DASK_TIMEOUT", DEFAULT_TIMEOUT_S))
    except ValueError:
        raise HarnessError(
            f"SSCT_DASK_TIMEOUT must be a number of seconds, got {os.environ['SSCT_DASK_TIMEOUT']!r}"
        ) from None
    if not (math.isfinite(t) and t > 0):
        raise HarnessError(f"SSCT_DASK_TIMEOUT must be > 0 seconds, got {t}")
    return t


def configure(workers: int | None = None, scheduler: str | None = None, backend: str = "cpu") -> None:
    """Render the references of later :func:`harness.frames.cache.get_references` calls on a Dask
    cluster: a LocalCluster of ``workers`` processes, or the one at ``scheduler``. Nothing is
    started until a render is needed."""
    global _config
    if (workers is None) == (scheduler is None):
        raise HarnessError(
            "give either --workers N or --scheduler ADDRESS, not both"
            if workers is not None
            else "give --workers N or --scheduler ADDRESS"
        )
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
            raise HarnessError(f"--workers must be an integer in [1, {MAX_WORKERS}], got {workers!r}")
    else:
        scheduler = str(scheduler).strip()
        if not scheduler:
            raise HarnessError("--scheduler needs an address, e.g. tcp://host:8786")
    if backend not in ("cpu", "cuda", "auto"):
        raise HarnessError(f"unknown backend {backend!r}; use cpu, cuda or auto")
    shutdown()
    _config = {"workers": workers, "scheduler": scheduler, "backend": backend}


def configured() -> bool:
    return _config is not None


def shutdown() -> None:
    """Close the client and the LocalCluster (bounded waits) and forget the configuration."""
    global _config, _session
    s, _session, _config = _session, None, None
    if s is not None:
        s.close()


class Session:
    """A Dask client on the configured cluster (a LocalCluster started here, or a scheduler reached
    within :func:`connect_timeout`), with the workers' Mitsuba backend selected."""

    def __init__(self, config: dict):
        from distributed import Client, LocalCluster  # deferred: distributed is slow to import (about 0.45 s)

        self.config = config
        self.cluster = None
        for name in (
            "distributed",
            "distributed.scheduler",
            "distributed.nanny",
            "distributed.core",
            "distributed.http.proxy",
            "distributed.worker",
        ):
            logging.getLogger(name).setLevel(logging.WARNING)
        timeout = connect_timeout()
        n = config["workers"]
        if n is not None:
            cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
            #: Dr.Jit threads per worker: the cores shared out, so N workers do not oversubscribe them
            self.threads = max(1, cores // n)
            try:
                with sigint_ignored():  # its processes inherit that: no worker traceback on Ctrl-C
                    self.cluster = LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                        scheduler_port=0,
                        host="127.0.0.1",
                        scheduler_kwargs={"dashboard": False},
                    )
                self.client = Client(self.cluster, timeout=timeout)
            except Exception as e:
                self.close()
                raise HarnessError(
                    f"cannot start a Dask LocalCluster of {n} workers: {type(e).__name__}: {e}"
                ) from None
            self.address = self.cluster.scheduler_address
            logging.getLogger(__name__).info("a Dask LocalCluster of %d workers is up at %s", n, self.address)
        else:
            self.threads = None
            address = config["scheduler"]
            self.address = address
            _probe(address, timeout)
            try:
                _identity(address, timeout)  # a Dask scheduler answers, before a Client exists
                self.client = Client(address, timeout=timeout)
            except Exception as e:
                msg = str(e).splitlines()[0] if str(e) else type(e).__name__
                raise HarnessError(
                    f"cannot connect to a Dask scheduler at {address!r} within {timeout:g} s "
                    f"({type(e).__name__}: {msg}); is a Dask scheduler of a compatible version "
                    f"listening there? (docs/scale.md)"
                ) from None
            try:
                self.client.wait_for_workers(1, timeout=timeout)
            except Exception:
                self.close()
                raise HarnessError(
                    f"the Dask scheduler at {address!r} has no workers after {timeout:g} s; "
                    f"start some (dask worker {address})"
                ) from None

    def n_workers(self) -> int:
        try:
            return len(self.client.scheduler_info()["workers"])
        except Exception:
            return 0

    def close(self) -> None:
        logging.getLogger("distributed.nanny").setLevel(logging.ERROR)  # "still alive ..., killing" a busy worker
        for obj in (getattr(self, "client", None), self.cluster):
            if obj is not None:
                with contextlib.suppress(Exception):
                    obj.close(timeout=10)


def _probe(address: str, timeout: float) -> None:
    """For tcp:// (or bare host:port) addresses, one TCP connect bounded by ``timeout``: an
    unreachable scheduler fails here, with a clear message and nothing of Dask's left behind."""
    if "://" in address and not address.startswith(("tcp://", "tls://")):
        return  # inproc://, ucx://...: left to Dask
    try:
        u = urlsplit(address if "://" in address else "tcp://" + address)
        host, port = u.hostname, u.port
    except ValueError as e:
        raise HarnessError(f"--scheduler {address!r} is not an address ({e}); e.g. tcp://host:8786") from None
    if not host or port is None:
        raise HarnessError(f"--scheduler {address!r} has no host:port; e.g. tcp://host:8786")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as e:
        why = "timed out" if isinstance(e, TimeoutError) else (e.strerror or type(e).__name__)
        raise HarnessError(
            f"cannot reach the Dask scheduler at {address!r} within {timeout:g} s ({why}); "
            f"start one (dask scheduler) or check the address (docs/scale.md)"
        ) from None


def _identity(address: str, timeout: float) -> dict:
    """The scheduler's identity (one RPC, the whole exchange bounded by ``timeout``); raises when
    nothing Dask-like answers there."""
    import asyncio  # deferred: start-up time of the CLI (asyncio)

    from distributed.comm import connect  # deferred: distributed is slow to import (about 0.45 s)

    async def ask():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded():
        return await asyncio.wait_for(ask(), timeout)

    reply = asyncio.run(bounded())
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise ConnectionError(
            f"it answered as {reply.get('type') if isinstance(reply, dict) else type(reply)!r}, not as a Scheduler"
        )
    return reply


def get_session() -> Session:
    """The configured cluster's client session, started on first use."""
    global _session
    if _config is None:
        raise HarnessError("no Dask cluster is configured")
    if _session is None:
        _session = Session(_config)
    return _session
