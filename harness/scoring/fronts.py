"""Pareto fronts of (cost, error) points, lower is better in both: the plain front
(:func:`pareto_front`) and the front that lets a timing's spread decide (:func:`spread_front`).

:mod:`harness.scoring.compare` (each method's sweep) and :mod:`harness.scoring.budget` (one front
across every method and setting) both draw their fronts from here."""

from __future__ import annotations

import math
from collections.abc import Sequence


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the (time, error) points that no other point beats in both, by increasing time.

    A point is on the front if every faster (or equally fast) point has a larger error.
    """
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        err = points[i][1]
        if err is not None and math.isfinite(err) and err < best:
            front.append(i)
            best = err
    return front


def _finite(v) -> bool:
    return v is not None and math.isfinite(v)


def spread_front(points: Sequence[tuple[float, float, float, float]]) -> list[int]:
    """Indices of the front of (time, q1, q3, error) points, by increasing time, where two points
    whose interquartile ranges [q1, q3] overlap are not ranked apart by time.

    Point j beats point i when j is faster beyond overlap (``q3_j < q1_i``) and no worse
    (``e_j <= e_i``), or when their ranges overlap (equally fast, as far as the timing can tell)
    and j has the lower error (or the same error and the lower median time, then the lower index).
    The front is the points nothing beats. With q1 = q3 = time for every point this is
    :func:`pareto_front`, which it then returns; a wide spread keeps a slower point with a lower
    error from being "beaten" by a faster one only as long as the times really differ.
    A point whose time or error is not finite is never on the front.
    """
    if all(p[1] == p[0] == p[2] for p in points):
        return pareto_front([(p[0], p[3]) for p in points])
    ok = [i for i, p in enumerate(points) if all(_finite(v) for v in p)]

    def beats(j, i) -> bool:
        tj, lj, hj, ej = points[j]
        ti, li, hi, ei = points[i]
        if hj < li:  # j is faster beyond overlap
            return ej <= ei
        if hi < lj:  # i is faster beyond overlap
            return False
        return ej < ei or (ej == ei and (tj, j) < (ti, i))

    front = [i for i in ok if not any(beats(j, i) for j in ok if j != i)]
    return sorted(front, key=lambda i: (points[i][0], points[i][3], i))
