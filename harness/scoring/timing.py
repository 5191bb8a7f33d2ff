"""Timing on this machine: the checks every timed run passes, the statistics of a point's rounds
(``time_ms`` of results.json), the rule that orders points by time, and what the times were
measured on (``config.machine``). docs/report.md "Timing".

The rounds themselves (every point of a case, interleaved) are :mod:`harness.scoring.rounds`.
"""

from __future__ import annotations

import logging
import math
import os
import platform
import shutil
import subprocess

import drjit as dr
import numpy as np

from harness.errors import HarnessError
from harness.scoring import metrics
from ssct import backend as ssct_backend

__all__ = [
    "DEFAULT_RUNS",
    "QUANTILE_METHOD",
    "check_reflection",
    "check_timings",
    "time_stats",
    "faster",
    "ties_in_order",
    "load_average",
    "cpu_model",
    "machine_info",
]

log = logging.getLogger("harness.scoring.compare")

#: Timed rounds per case after the compile run of every point (``--runs``); each round runs every
#: point once. Seven give a median and quartiles that a single slow run cannot move.
DEFAULT_RUNS = 7
#: How q1 and q3 are taken from a point's rounds: ``numpy.quantile(..., method=QUANTILE_METHOD)``
#: (linear interpolation between order statistics, numpy's default).
QUANTILE_METHOD = "linear"


def check_reflection(refl, frame, label):
    """HarnessError (naming `label`) unless a Reflection fits its Frame: radiance (H, W, 3) finite
    and >= 0, coverage (H, W) finite and in [0, 1], both arrays of real numbers (not object,
    string, complex or boolean)."""
    H, W = frame.shape
    rad = np.asarray(refl.radiance)
    cov = np.asarray(refl.coverage)
    if rad.shape != (H, W, 3):
        raise HarnessError(f"{label}: radiance has shape {rad.shape}, expected {(H, W, 3)}")
    if cov.shape != (H, W):
        raise HarnessError(f"{label}: coverage has shape {cov.shape}, expected {(H, W)}")
    for name, a in (("radiance", rad), ("coverage", cov)):
        if a.dtype.kind not in "fiu" or a.dtype.kind == "b":
            raise HarnessError(f"{label}: {name} has dtype {a.dtype}, expected real numbers (float32)")
    bad = metrics.count_nonfinite(rad)
    if bad:
        raise HarnessError(f"{label}: {bad} of {H * W} radiance pixels are NaN, Inf or negative; not scored")
    badc = int(np.count_nonzero(~np.isfinite(cov) | (cov < 0) | (cov > 1)))
    if badc:
        raise HarnessError(f"{label}: {badc} of {H * W} coverage pixels are non-finite or outside [0, 1]")


def check_timings(refl, label) -> None:
    """HarnessError naming the method unless its ``timings_ms`` is a dict of pass name -> finite ms >= 0."""
    t = getattr(refl, "timings_ms", None)
    if not isinstance(t, dict):
        raise HarnessError(f"{label}: timings_ms is a {type(t).__name__}, not a dict of pass -> milliseconds")
    for k, v in t.items():
        ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
        if not (isinstance(k, str) and ok and math.isfinite(float(v)) and float(v) >= 0):
            raise HarnessError(f"{label}: timings_ms[{k!r}] = {v!r} is not a finite number of milliseconds >= 0")


def time_stats(totals, passes=()) -> dict:
    """``time_ms`` of one point from its rounds: ``total`` (= ``median``), ``min``, ``q1``, ``q3``
    (:data:`QUANTILE_METHOD`), ``rounds`` (how many) and ``passes`` ({pass: median ms}).

    `totals`: one time per round (ms); `passes`: one {pass: ms} dict per round (a pass missing
    from a round counts 0 there)."""
    t = np.asarray(totals, dtype=np.float64)
    if t.size == 0:
        raise ValueError("time_stats needs at least one round")
    q1, med, q3 = (float(v) for v in np.quantile(t, [0.25, 0.5, 0.75], method=QUANTILE_METHOD))
    names = list(dict.fromkeys(k for p in passes for k in p))
    per_pass = {k: float(np.median([float(p.get(k, 0.0)) for p in passes])) for k in names}
    return {
        "total": med,
        "min": float(t.min()),
        "median": med,
        "q1": q1,
        "q3": q3,
        "rounds": int(t.size),
        "passes": per_pass,
    }


def _spread(t: dict) -> tuple[float, float] | None:
    """A time_ms's (q1, q3); a time without quartiles (an external method's reported time) is the
    one value (total, total); None when there is no time."""
    if "q1" in t and "q3" in t and t["q1"] is not None and t["q3"] is not None:
        return float(t["q1"]), float(t["q3"])
    total = t.get("total")
    if total is None or not math.isfinite(float(total)):
        return None
    return float(total), float(total)


def faster(a: dict, b: dict) -> bool | None:
    """Whether time `a` is faster than time `b` (two ``time_ms`` dicts), by the rule that two points
    whose interquartile ranges [q1, q3] overlap are not ranked apart by time: True when a's q3 is
    below b's q1, False when b's q3 is below a's q1, None when the ranges overlap (or a time is
    missing)."""
    sa, sb = _spread(a), _spread(b)
    if sa is None or sb is None:
        return None
    if sa[1] < sb[0]:
        return True
    if sb[1] < sa[0]:
        return False
    return None


def ties_in_order(times: list[dict]) -> list[bool]:
    """For time_ms dicts in an order by time (by median), True for each that :func:`faster` cannot
    tell apart from the one before or the one after it: its place in the order is within the
    noise. Used for the sweep order (``time_tied``) and suited to a Pareto front's points."""
    tied = [False] * len(times)
    for i in range(1, len(times)):
        if faster(times[i - 1], times[i]) is None:
            tied[i - 1] = tied[i] = True
    return tied


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, rounded to 0.01 (None where the system has none):
    timings from a busy machine are inflated and noisy. Recorded by compare and bench."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``'s 'model name'; else ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _gpu_name() -> str:
    """The first NVIDIA GPU's name (``nvidia-smi``), or 'a CUDA device' where it cannot be asked."""
    exe = shutil.which("nvidia-smi")
    if exe:
        try:
            out = subprocess.run(
                [exe, "--query-gpu=name", "--format=csv,noheader"], capture_output=True, text=True, timeout=10
            )
            name = out.stdout.strip().splitlines()[0].strip() if out.returncode == 0 and out.stdout.strip() else ""
            if name:
                return name
        except (OSError, subprocess.SubprocessError):
            pass
    return "a CUDA device"


def machine_info() -> dict:
    """``config.machine`` of results.json: the Dr.Jit ``backend`` the kernels ran on ('llvm' or
    'cuda'), the ``cpu`` model, ``threads`` (Dr.Jit's thread pool; else the CPU count), ``cpus``,
    ``load_before`` and a ``note`` on what the times are. ``load_after`` is added at the end."""
    backend = ssct_backend.active()
    try:
        threads = int(dr.thread_count())
    except Exception:  # no Dr.Jit thread pool to ask
        threads = os.cpu_count()
    if backend == "cuda":
        note = f"GPU kernel times on {_gpu_name()}"
    else:
        note = "CPU times (Dr.Jit on LLVM) are not GPU times"
    return {
        "backend": backend,
        "cpu": cpu_model(),
        "threads": threads,
        "cpus": os.cpu_count(),
        "load_before": load_average(),
        "note": note,
    }
