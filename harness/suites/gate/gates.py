"""The quality gates: each (scene, method, gated metric) of a run against its merged bound."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from harness.io.jsonable import jsonable
from harness.suites.gate.thresholds import GATED, Thresholds, bounds_for, metric_config_digest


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


def evaluate_gates(th: Thresholds, measured: Mapping[tuple, Mapping[str, Any]]) -> tuple[list, list]:
    """Compare measured metrics with the merged bounds.

    Parameters
    ----------
    th : Thresholds
    measured : {(scene, method): {metric: value}}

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
            gates.append(Gate(scene, method, metric, kind, b.value, value, ok, b.source, note))
    return gates, problems


def work_gate(scene: str, method: str, work: Mapping, baseline_work, tolerance: float | None) -> Gate:
    """The work gate of one (scene, method): its texel fetches (``work["fetches"]``, ``ssct.work``)
    against the count its baseline recorded times ``1 + tolerance`` (``[ci] fetches_tolerance``).
    The counts are exact and the same on every run, so this gate never flakes. A baseline made
    before the counters (no ``work`` in its meta) fails it until ``ssct-harness baseline update``."""
    from harness.suites.gate.thresholds import FETCHES_TOLERANCE

    tol = FETCHES_TOLERANCE if tolerance is None else tolerance
    new = int(work["fetches"])
    old = baseline_work.get("fetches") if isinstance(baseline_work, Mapping) else None
    if not isinstance(old, int) or isinstance(old, bool):
        note = "the baseline has no work count; run `ssct-harness baseline update`"
        return Gate(scene, method, "fetches", "max", None, new, False, "baseline", note)
    allowed = old * (1.0 + tol)
    note = f"baseline {old}" + (f", {new - old:+d}" if new != old else "")
    return Gate(scene, method, "fetches", "max", allowed, new, new <= allowed, f"baseline x (1 + {tol:g})", note)
