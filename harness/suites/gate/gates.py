"""The quality gates: each (scene, method, gated metric) of a run against its merged bound."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from harness.io.jsonable import jsonable
from harness.suites.gate.thresholds import (
    FETCHES_TOLERANCE,
    GATED,
    Thresholds,
    bounds_for,
    format_value,
    metric_config_digest,
)


@dataclasses.dataclass
class Gate:
    scene: str
    method: str
    metric: str
    kind: str
    allowed: float | None
    measured: float | None
    passed: bool
    source: str = ""
    note: str = ""

    def to_json(self) -> dict:
        return jsonable(dataclasses.asdict(self))


def _noise_note(allowed: float, iv) -> str:
    """Whether a failed bound lies inside the measured value's 95 % interval (the breach could be
    the references' noise: the same tie rule as the ranks) or beyond it; "" without an interval."""
    if not iv:
        return ""
    inside = iv[0] <= allowed <= iv[1]
    where = "inside" if inside else "beyond"
    return f"{where} the 95 % interval [{format_value(iv[0])}, {format_value(iv[1])}]" + (
        ": the breach is within the noise" if inside else ": the breach is beyond the noise"
    )


def evaluate_gates(th: Thresholds, measured: Mapping[tuple, Mapping[str, Any]], intervals=None) -> tuple[list, list]:
    """Compare measured metrics with the merged bounds.

    Parameters
    ----------
    th : Thresholds
    measured : {(scene, method): {metric: value}}
    intervals : {(scene, method): {metric: [lo, hi]}}, optional
        The values' 95 % intervals: a failed gate's note says whether its bound lies inside
        (the breach is within the noise) or beyond.

    Returns
    -------
    gates, problems : list of Gate, list of str
        One Gate per (scene, method, gated metric); problems are the thresholds file's own plus
        every (scene, method) without a ``[scene.method]`` table and every gated metric left
        without a bound after merging.
    """
    gates, problems = [], list(th.problems)
    if th.ci is not None and th.ci.metric_config and th.ci.metric_config != metric_config_digest():
        problems.append(
            f"[ci] metric_config = {th.ci.metric_config!r}, but harness.scoring.metrics now has "
            f"{metric_config_digest()!r}: the metric definitions, display transform or FLIP settings "
            f"changed since the thresholds were measured; re-measure them "
            f"(`ssct-harness baseline thresholds`) in a reviewed commit"
        )
    for (scene, method), values in measured.items():
        if (scene, method) not in th.entries:
            problems.append(f"[{scene}.{method}]: missing entry in the thresholds file ({th.path or 'thresholds'})")
        bounds = bounds_for(th, scene, method)
        for metric, kind in GATED.items():
            b = bounds.get(metric)
            value = values.get(metric)
            if b is None:
                problems.append(
                    f"[{scene}.{method}] {metric}: no bound (not in [{scene}.{method}], [{scene}] nor [defaults])"
                )
                gates.append(Gate(scene, method, metric, kind, None, value, False, "", "no bound"))
                continue
            ok = b.accepts(value)
            note = "" if value is not None else "not measured"
            if not ok and value is not None:
                note = _noise_note(b.value, ((intervals or {}).get((scene, method)) or {}).get(metric))
            gates.append(Gate(scene, method, metric, kind, b.value, value, ok, b.source, note))
    return gates, problems


def work_gate(scene: str, method: str, work: Mapping, baseline_work, tolerance: float | None) -> Gate:
    """The work gate of one (scene, method): its texel fetches (``work["fetches"]``, ``ssct.work``)
    against the count its baseline recorded times ``1 + tolerance`` (``[ci] fetches_tolerance``).
    The counts are exact and the same on every run, so this gate never flakes. A baseline made
    before the counters (no ``work`` in its meta) fails it until ``ssct-harness baseline update``."""
    tol = FETCHES_TOLERANCE if tolerance is None else tolerance
    new = int(work["fetches"])
    old = baseline_work.get("fetches") if isinstance(baseline_work, Mapping) else None
    if not isinstance(old, int) or isinstance(old, bool):
        note = "the baseline has no work count; run `ssct-harness baseline update`"
        return Gate(scene, method, "fetches", "max", None, new, False, "baseline", note)
    allowed = old * (1.0 + tol)
    note = f"baseline {old}" + (f", {new - old:+d}" if new != old else "")
    return Gate(scene, method, "fetches", "max", allowed, new, new <= allowed, f"baseline x (1 + {tol:g})", note)
