"""The corrections, one knob at a time: each method's default against its published preset.

For every method ``m`` (``sslr``, ``hzct``, ``ssct``) the corrected default ``m`` and the
published preset ``m@paper`` differ in a handful of settings (``ssct.methods.PAPER``). For
each such knob this suite runs the default with that one knob set back to its published
value and scores it with HDR-FLIP against the reference and against the oracle, on the same
Frames and cached Mitsuba references as ``compare``. The change it reports is

    delta = HDR-FLIP(default with the knob at its paper value) - HDR-FLIP(default)

so a positive delta is what the correction gains (the error the published value adds).
A second table calibrates the cone footprint against the oracle: ``sigma_per_radius``
swept on the glossy cases (the oracle is Mitsuba's lobe integral over the screen).

docs/methods.md quotes the tables this writes (``ssct-harness ablation``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from harness.scoring import metrics

__all__ = ["CALIBRATION_SIGMAS", "knob_changes", "ablate", "markdown"]

#: sigma_per_radius values of the footprint calibration.
CALIBRATION_SIGMAS = (0.5, 0.7, 0.85, 1.0, 1.25, 1.5)


def knob_changes(default, paper) -> list[tuple[str, object, object]]:
    """(field, paper value, default value) for every setting the two presets disagree on."""
    out = []
    for f in dataclasses.fields(default):
        d, p = getattr(default, f.name), getattr(paper, f.name)
        if d != p:
            out.append((f.name, p, d))
    return out


def _scores(method, frame, refs, settings) -> dict:
    refl = method(frame, settings)
    test = np.asarray(frame.specular_albedo, np.float32) * np.asarray(refl.radiance, np.float32)
    mask = frame.reflective
    return {
        "ref": metrics.flip_hdr(test, np.asarray(refs.reflection, np.float32), mask),
        "oracle": metrics.flip_hdr(test, np.asarray(refs.oracle, np.float32), mask),
        "coverage": float(np.asarray(refl.coverage)[mask].mean()),
    }


def ablate(cases: Sequence[tuple[str, float, object, object]], methods: dict, papers: dict, progress=None) -> dict:
    """Score each method's default, its published preset and the default with each knob
    set back to its published value, on every case.

    Parameters
    ----------
    cases : sequence of (scene name, roughness, Frame, References)
    methods : name -> ssct.Method (the corrected defaults)
    papers : name -> the published settings of that method (ssct.methods.PAPER)
    progress : callable(str) or None

    Returns a JSON-able dict: ``cases`` (labels), and per method its ``default`` and
    ``paper`` scores per case and ``knobs``: [{knob, paper, default, scores: {case: ...}}].
    """
    labels = [f"{s} r{r:g}" for s, r, _, _ in cases]
    doc = {"cases": labels, "methods": {}, "calibration": {}}
    for name, method in methods.items():
        default, paper = method.default_settings(), papers[name]
        entry = {
            "default": {},
            "paper": {},
            "knobs": [{"knob": k, "paper": p, "default": d, "scores": {}} for k, p, d in knob_changes(default, paper)],
        }
        for label, (_, _r, frame, refs) in zip(labels, cases):
            if progress:
                progress(f"{name} on {label}")
            entry["default"][label] = _scores(method, frame, refs, default)
            entry["paper"][label] = _scores(method, frame, refs, paper)
            for k in entry["knobs"]:
                k["scores"][label] = _scores(
                    method, frame, refs, dataclasses.replace(default, **{k["knob"]: k["paper"]})
                )
        doc["methods"][name] = entry
        if any(f.name == "sigma_per_radius" for f in dataclasses.fields(default)):
            cal = {}
            for label, (_, r, frame, refs) in zip(labels, cases):
                if r > 0:
                    cal[label] = {
                        str(s): _scores(method, frame, refs, dataclasses.replace(default, sigma_per_radius=s))
                        for s in CALIBRATION_SIGMAS
                    }
            doc["calibration"][name] = cal
    return doc


def _fmt(v) -> str:
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return repr(v) if isinstance(v, str) else f"{v}"


def markdown(doc: dict) -> str:
    """The knob-by-knob tables of docs/methods.md."""
    labels = doc["cases"]
    lines = []
    for name, entry in doc["methods"].items():
        lines += [
            f"### {name}",
            "",
            "HDR-FLIP against the reference / against the oracle; a knob row gives the change when that "
            "knob alone is set back to its published value (positive: the correction helps).",
            "",
            "| knob | paper | default | " + " | ".join(labels) + " |",
            "|---|---|---|" + "---|" * len(labels),
        ]
        row = lambda s: " | ".join(f"{s[l]['ref']:.4f} / {s[l]['oracle']:.4f}" for l in labels)
        lines.append(f"| **{name}** (default) | | | {row(entry['default'])} |")
        lines.append(f"| **{name}@paper** | | | {row(entry['paper'])} |")
        for k in entry["knobs"]:
            d = " | ".join(
                f"{k['scores'][l]['ref'] - entry['default'][l]['ref']:+.4f} / "
                f"{k['scores'][l]['oracle'] - entry['default'][l]['oracle']:+.4f}"
                for l in labels
            )
            lines.append(f"| `{k['knob']}` | {_fmt(k['paper'])} | {_fmt(k['default'])} | {d} |")
        lines.append("")
    for name, cal in doc.get("calibration", {}).items():
        if not cal:
            continue
        cl = list(cal)
        lines += [
            f"### {name}: footprint calibration (`sigma_per_radius`), HDR-FLIP against the oracle",
            "",
            "| sigma / r | " + " | ".join(cl) + " | mean |",
            "|---|" + "---|" * (len(cl) + 1),
        ]
        for s in CALIBRATION_SIGMAS:
            vals = [cal[l][str(s)]["oracle"] for l in cl]
            lines.append(f"| {s} | " + " | ".join(f"{v:.4f}" for v in vals) + f" | {np.mean(vals):.4f} |")
        lines.append("")
    return "\n".join(lines)
