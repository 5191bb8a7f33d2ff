"""Timing one setting of a method on one frame, warm: a compiling run, then timed runs whose
medians (per pass, from Dr.Jit's kernel history, or the wall clock) are the setting's time
(``time_ms`` of results.json, docs/report.md "Timing").
"""

from __future__ import annotations

import logging
import math
import statistics
import time

import numpy as np

from harness.errors import HarnessError
from harness.scoring import metrics

__all__ = ["DEFAULT_RUNS", "check_reflection", "check_timings", "run_timed"]

log = logging.getLogger("harness.scoring.compare")

#: Timed runs per setting after the compile run; the median is reported.
DEFAULT_RUNS = 5


def check_reflection(refl, frame, label):
    """HarnessError (naming `label`) unless a Reflection fits its Frame: radiance (H, W, 3) finite
    and >= 0, coverage (H, W) finite and in [0, 1]."""
    H, W = frame.shape
    rad = np.asarray(refl.radiance)
    cov = np.asarray(refl.coverage)
    if rad.shape != (H, W, 3):
        raise HarnessError(f"{label}: radiance has shape {rad.shape}, expected {(H, W, 3)}")
    if cov.shape != (H, W):
        raise HarnessError(f"{label}: coverage has shape {cov.shape}, expected {(H, W)}")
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


def run_timed(method, frame, settings, runs: int = DEFAULT_RUNS, label: str = ""):
    """Run `method` once to compile, then `runs` times; return (last Reflection, time_ms).

    ``time_ms = {"total": median over runs of the summed pass times, "passes": {pass: median ms}}``.
    Pass times come from ``Reflection.timings_ms`` (Dr.Jit's kernel history); a method that
    reports none is timed by the wall clock around the call (its total, no passes). A method with
    ``reported_time_ms`` (an external one, ``harness.io.exchange``) keeps that time instead (``total``
    NaN, null in results.json, when its program reported none).
    """
    label = label or getattr(method, "name", "method")
    try:
        first = method(frame, settings)
        check_reflection(first, frame, label)
        out, walls = [], []
        for _ in range(max(1, runs)):
            t0 = time.perf_counter()
            r = method(frame, settings)
            walls.append((time.perf_counter() - t0) * 1e3)
            out.append(r)
    except HarnessError:
        raise
    except Exception as e:  # a method that raises fails the run, naming what ran
        raise HarnessError(f"{label} failed: {type(e).__name__}: {e}") from e
    last = out[-1]
    check_reflection(last, frame, label)
    for r in [first, *out]:
        check_timings(r, label)
    reported = getattr(method, "reported_time_ms", None)
    if reported is not None:  # an external method: the time its program reported (NaN: none given)
        return last, dict(reported, passes=dict(reported["passes"]))
    if not np.array_equal(np.asarray(first.radiance), np.asarray(last.radiance)):
        log.warning(
            "%s: radiance differs between runs (max |diff| %.3g): not deterministic",
            label,
            float(np.abs(np.asarray(first.radiance, np.float64) - np.asarray(last.radiance)).max()),
        )
    names: list[str] = []
    for r in out:
        names += [k for k in r.timings_ms if k not in names]
    if names:
        passes = {k: statistics.median(float(r.timings_ms.get(k, 0.0)) for r in out) for k in names}
        total = statistics.median(float(sum(r.timings_ms.values())) for r in out)
    else:
        passes, total = {}, statistics.median(walls)
    return last, {"total": total, "passes": passes}
