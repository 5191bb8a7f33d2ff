"""Interleaved rounds: every timed point of a case measured under the same load.

A *point* is one method at one setting (its default, a preset's default, a sweep setting, a
cone-step setting). For a case, :func:`run_rounds` runs

1. one compile (warm) run of every point, in order, which is never timed;
2. up to ``rounds`` rounds, each running every point still timed once, round-robin: round
   ``r`` starts at :func:`round_start` and wraps, so no point is always first and a slow spell
   of a shared machine falls on all the points alike.

A point stops early, after :data:`MIN_ROUNDS` rounds (:func:`settled`), once

* its [q1, q3] is apart from those of its method's next faster and next slower setting: more
  rounds would not move its place in the order that the sweep, the error-against-time front
  and ``time_tied`` read (each method's settings by time); or
* its [q1, q3] is at most :data:`PRECISION` of its median: its time is known that well, and
  the spread of single rounds, which decides a tie, does not narrow with more rounds, so a
  neighbour it overlaps stays tied with it.

Any other point runs the full ``rounds``. Its ``time_ms["rounds"]`` says how many it ran.

Each point keeps what scoring needs (its last Reflection, not every round's images), a digest of
its warm run's radiance (to warn when the last run differs: not deterministic) and one time per
round: the sum of ``Reflection.timings_ms`` (Dr.Jit's kernel history), or the wall clock around
the call for a method that reports no passes. :meth:`TimedPoint.time_ms` is the point's
``time_ms`` (:func:`harness.scoring.timing.time_stats`); a method with ``reported_time_ms`` (an
external one, ``harness.io.exchange``) keeps that time instead.

A failure (a method that raises, a Reflection of the wrong shape, a non-finite pixel, bad
timings) is a HarnessError naming the point. For the groups (method names) in ``contain`` it drops
that group's points from the remaining runs and is returned, so the others are measured whole.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import time
from collections.abc import Callable, Collection
from typing import Any

import numpy as np

from harness.errors import HarnessError
from harness.scoring.timing import check_reflection, check_timings, ties_in_order, time_stats
from ssct.probe import effective

__all__ = [
    "CONE_STEPS",
    "MIN_ROUNDS",
    "PRECISION",
    "TimedPoint",
    "MethodPlan",
    "plan_points",
    "run_rounds",
    "round_start",
    "round_order",
    "settled",
]

log = logging.getLogger("harness.scoring.compare")

#: Cone steps of the cone-step sweep (methods with a ``cone_steps`` setting, glossy frames only:
#: on a mirror-only frame the cone tracer reads one texel per ray and cone steps change nothing).
CONE_STEPS = (1, 3, 7, 12)
#: Rounds every point runs before it may stop early (:func:`settled`): three give a median and
#: quartiles of their own.
MIN_ROUNDS = 3
#: A point whose [q1, q3] spans at most this fraction of its median stops (:func:`settled`).
PRECISION = 0.05


@dataclasses.dataclass(eq=False)
class TimedPoint:
    """One method at one setting on one case, and what its runs left."""

    group: str  #: the method's name: a contained failure drops every point of its group
    method: Any  #: callable as ``method(frame, settings)``
    settings: Any
    label: str  #: names the point in errors and warnings
    last: Any = None  #: the last run's Reflection
    warm_digest: bytes | None = None  #: digest of the warm run's radiance
    totals: list = dataclasses.field(default_factory=list)  #: summed pass ms, one per round
    walls: list = dataclasses.field(default_factory=list)  #: wall-clock ms, one per round
    passes: list = dataclasses.field(default_factory=list)  #: {pass: ms}, one per round

    def time_ms(self) -> dict:
        """The point's ``time_ms``: statistics of its rounds (the kernel history's times, or the
        wall clock when no round reported a pass), or the external method's reported time."""
        reported = getattr(self.method, "reported_time_ms", None)
        if reported is not None:  # an external method: the time its program reported (NaN: none given)
            return dict(reported, passes=dict(reported["passes"]))
        if any(self.passes):
            return time_stats(self.totals, self.passes)
        return time_stats(self.walls)


def round_start(r: int, n: int, rounds: int) -> int:
    """Where round `r` (0-based) of `rounds` starts among `n` points: spread evenly over the list
    (``r * n // rounds``) when there are at least as many points as rounds, else ``r mod n``."""
    if n <= 0:
        return 0
    return (r * n // rounds) % n if n >= rounds else r % n


def round_order(items: list, r: int, rounds: int) -> list:
    """`items` in round `r`'s order: from :func:`round_start`, wrapping around."""
    k = round_start(r, len(items), rounds)
    return items[k:] + items[:k]


def settled(points: list[TimedPoint]) -> set[int]:
    """The ids of the `points` whose time is settled (module docstring): sorted by median within
    their group, :func:`harness.scoring.timing.ties_in_order` ties them with neither neighbour
    (a group of one point is settled), or their [q1, q3] is at most :data:`PRECISION` of their
    median. Points without rounds, and external ones (which report their own time), are left out."""
    groups: dict[str, list] = {}
    for p in points:
        if p.totals and getattr(p.method, "reported_time_ms", None) is None:
            groups.setdefault(p.group, []).append(p)
    out = set()
    for ps in groups.values():
        times = sorted(((p.time_ms(), p) for p in ps), key=lambda tp: tp[0]["median"])
        for (t, p), tied in zip(times, ties_in_order([t for t, _ in times])):
            if not tied or t["q3"] - t["q1"] <= PRECISION * t["median"]:
                out.add(id(p))
    return out


def _digest(radiance) -> bytes:
    a = np.ascontiguousarray(np.asarray(radiance))
    return hashlib.blake2b(a.tobytes(), digest_size=16).digest() + str(a.shape).encode()


def _run_once(p: TimedPoint, frame, timed: bool) -> None:
    """One run of a point: checked, and (timed) its round's times appended."""
    try:
        t0 = time.perf_counter()
        r = p.method(frame, p.settings)
        wall = (time.perf_counter() - t0) * 1e3
    except HarnessError:
        raise
    except Exception as e:  # a method that raises fails the run, naming what ran
        raise HarnessError(f"{p.label} failed: {type(e).__name__}: {e}") from e
    check_timings(r, p.label)
    if timed:
        p.totals.append(float(sum(float(v) for v in r.timings_ms.values())))
        p.walls.append(wall)
        p.passes.append({k: float(v) for k, v in r.timings_ms.items()})
    else:
        check_reflection(r, frame, p.label)
        p.warm_digest = _digest(r.radiance)
    p.last = r


def _finish(p: TimedPoint, frame) -> None:
    """After the rounds: the last Reflection is checked and compared with the warm run's."""
    check_reflection(p.last, frame, p.label)
    if getattr(p.method, "reported_time_ms", None) is None and _digest(p.last.radiance) != p.warm_digest:
        log.warning("%s: radiance differs between the compile run and the last timed run: not deterministic", p.label)


def run_rounds(
    frame,
    points: list[TimedPoint],
    rounds: int,
    *,
    contain: Collection[str] = (),
    say: Callable[[str], None] | None = None,
    work: Callable[[int, int], None] | None = None,
    min_rounds: int = MIN_ROUNDS,
) -> dict[str, str]:
    """Warm every point, then up to `rounds` interleaved rounds over them, each point stopping
    once :func:`settled` after `min_rounds` (module docstring).

    `work(done, dropped)` is told of every call (``done`` 1) and of the planned calls that
    will not run (``dropped``: a stopped point's remaining rounds, a failed group's calls), so
    that a progress bar's total is the calls that are left (``len(points) * (1 + rounds)`` at
    the start).

    Returns {group: error} for the contained groups that failed (their points are left unfinished);
    a failure of a group not in `contain` is raised."""
    rounds = max(1, int(rounds))
    work = work or (lambda done, dropped: None)
    failed: dict[str, str] = {}

    def attempt(p, step):
        if p.group in failed:
            return
        try:
            step(p)
        except HarnessError as e:
            if p.group not in contain:
                raise
            log.debug("%s", e)
            failed[p.group] = str(e)

    stopped: set[int] = set()  # ids of the points that will run no more rounds

    def stop(ps, left: int) -> None:  # the points `ps` skip their `left` remaining rounds
        new = [p for p in ps if id(p) not in stopped]
        stopped.update(id(p) for p in new)
        work(0, left * len(new))

    for p in points:
        attempt(p, lambda q: _run_once(q, frame, timed=False))
        work(1, 0)
    for r in range(rounds):
        stop([p for p in points if p.group in failed], rounds - r)
        active = [p for p in points if id(p) not in stopped]
        if not active:
            break
        if say:
            say(f"round {r + 1}/{rounds}, {len(active)} of {len(points)} points")
        for p in round_order(active, r, rounds):
            attempt(p, lambda q: _run_once(q, frame, timed=True))
            work(1, 0)
        if r + 1 >= min_rounds:
            done = settled(points)
            stop([p for p in points if id(p) in done], rounds - r - 1)
    for p in points:
        attempt(p, lambda q: _finish(q, frame))
    return failed


@dataclasses.dataclass
class MethodPlan:
    """One method's timed points on one case: its default, its sweep and its cone-step settings
    (each setting once), all measured in the case's interleaved rounds."""

    name: str
    default: Any
    points: list  #: TimedPoint, the default's among them
    swept: list  #: the sweep's settings (empty without a sweep)
    cone: list  #: the cone-step sweep's settings besides the default (glossy cases only)


def plan_points(name, method, spec, where, sweep, glossy, frame=None) -> MethodPlan:
    """A method's points on one case (:class:`MethodPlan`): the sweep's settings, then the default
    when the sweep lacks it, then the cone-step settings (:data:`CONE_STEPS`) not already there.
    A sweep point whose ``fallback`` does on `frame` what the default's does (``'none'`` where the
    frame has no environment) or cannot run there (a probe the frame lacks) is left out."""
    if hasattr(method, "for_case"):  # results another program wrote for each case (--external)
        method = method.for_case(spec.scene, spec.roughness)
    default = method.default_settings()
    swept = [s for s in method.sweep() if frame is None or _fallback_differs(frame, s, default)] if sweep else []
    todo = swept + ([] if default in swept else [default])
    points = [TimedPoint(name, method, s, f"{name} on {where}") for s in todo]
    cone = []
    if sweep and glossy and any(f.name == "cone_steps" for f in dataclasses.fields(default)):
        cone = [dataclasses.replace(default, cone_steps=c) for c in CONE_STEPS if c != default.cone_steps]
        for s in cone:
            if s not in todo:
                todo.append(s)
                points.append(TimedPoint(name, method, s, f"{name} (cone_steps {s.cone_steps}) on {where}"))
    return MethodPlan(name, default, points, swept, cone)


def _fallback_differs(frame, settings, default) -> bool:
    """False for a point that differs from `default` in its ``fallback`` alone and whose fallback
    does on `frame` what the default's does, or cannot run there; True otherwise."""
    names = {f.name for f in dataclasses.fields(settings)} if dataclasses.is_dataclass(settings) else set()
    if "fallback" not in names or type(settings) is not type(default) or settings.fallback == default.fallback:
        return True
    if dataclasses.replace(settings, fallback=default.fallback) != default:
        return True
    try:
        return effective(frame, settings.fallback) != effective(frame, default.fallback)
    except ValueError:  # FrameError: the map it names is not there
        return False
