"""The stability suite: every stiff case (``harness.suites.stability_cases``) through every method, checked.

Checks on each (case, method):

``runs``          the method returns a Reflection of the right shapes, without raising
``finite``        radiance and coverage are finite everywhere
``coverage_range``  coverage lies in [0, 1]
``non_negative``  no negative radiance (a lobe average of non-negative radiance)
``brightness``    no reflection brighter than the brightest input radiance
                  (``frame.max_radiance()``, relative tolerance ``BRIGHTNESS_RTOL``)
``miss_is_black`` radiance is 0 where coverage is 0 (the Reflection contract)
``continuity``    (cases with a ``continuity_with`` partner) the output stays within
                  ``CONTINUITY_TOL`` of the partner's output, i.e. roughness 1e-6 ~ roughness 0
``deterministic`` two runs give bit-identical radiance and coverage

Accuracy checks on each analytic case (its exact mirror hits are known), over the
reflective pixels whose mirror ray hits the camera-visible side of an on-screen
surface (a ray arriving at the back of a surface sees something the colour buffer
does not hold, so those pixels are left out):

``found``         the fraction of them with a valid hit (``diagnostics['hit_px']``;
                  coverage > 0 for a method that reports no hit points) is at least
                  the case's ``found`` threshold (default FOUND_MIN)
``exact``         of those found, the fraction within 1 px of the exact hit is at
                  least ``exact`` (default EXACT_MIN)

A case that stays finite but finds no hits fails: accuracy counts like safety.

A failing check reports its worst pixel (row, column, value). A method that cannot
handle a case by design (the case's ``limitations``), and one that misses an
accuracy threshold where the case documents a limitation of every method ("*") or
where it is a published preset (``m@paper``: the method as published), get the
status ``limitation``: their safety checks still have to pass (but one the case excuses for
that method, ``StabilityCase.excused``), and the note says what was measured.

Entry points: :func:`run_suite` (returns a :class:`SuiteResult`, the suite's document; its
:meth:`SuiteResult.to_json` is ``stability.json``, non-finite numbers written as ``null`` by
:mod:`harness.io.jsonable`), :func:`check_reflection`. The page is written by
:func:`harness.report.stability.write_stability_report`.
"""

from __future__ import annotations

import dataclasses
import io
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from harness.io.jsonable import jsonable
from harness.scoring.plugins import PluginError
from harness.suites.stability_cases import EXCUSABLE, Built, StabilityCase
from harness.suites.stability_checks import (
    BRIGHTNESS_RTOL,
    CONTINUITY_TOL,
    EXACT_MIN,
    FOUND_MIN,
    SAFETY_CHECKS,
    accuracy_checks,
    check_reflection,
    hit_stats,
    seam_checks,
)
from ssct.frame import Frame, Reflection

__all__ = [
    "StabilityResult",
    "SuiteResult",
    "run_case",
    "run_suite",
    "thumbnail_png",
]

# -- running ----------------------------------------------------------------------------------------


@dataclasses.dataclass
class StabilityResult:
    """The outcome of one method on one :class:`~harness.suites.stability_cases.StabilityCase`:
    its status, every check, the worst pixel of the first failed check and a note."""

    name: str
    method: str
    passed: bool
    status: str  #: "pass", "fail" or "limitation"
    checks: dict[str, dict]
    worst_pixel: dict | None
    note: str
    title: str = ""
    resolution: tuple[int, int] = (0, 0)  #: (W, H)
    hits: dict[str, Any] = dataclasses.field(default_factory=dict)
    run_ms: list[float] = dataclasses.field(default_factory=list)
    thumbnail: bytes | None = None  #: PNG of the method's output (not in the JSON)

    def to_json(self) -> dict[str, Any]:
        return jsonable(
            {
                "name": self.name,
                "method": self.method,
                "passed": self.passed,
                "status": self.status,
                "checks": self.checks,
                "worst_pixel": self.worst_pixel,
                "note": self.note,
                "title": self.title,
                "resolution": list(self.resolution),
                "hits": self.hits,
                "run_ms": [round(t, 3) for t in self.run_ms],
            }
        )


@dataclasses.dataclass
class SuiteResult:
    """The stability suite's document: every :class:`StabilityResult`, the thumbnails the page
    shows (not in the JSON) and the run's metadata; :meth:`to_json` is ``stability.json``."""

    results: list[StabilityResult]
    case_thumbnails: dict[str, bytes]  #: case name -> PNG of its colour buffer
    case_titles: dict[str, str]
    methods: list[str]
    wall_s: float = 0.0
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)  #: e.g. backend, versions (into the JSON)
    expected_thumbnails: dict[str, bytes] = dataclasses.field(default_factory=dict)  #: case -> PNG of the mirror image

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.results)

    def counts(self) -> dict[str, int]:
        out = {"pass": 0, "fail": 0, "limitation": 0}
        for r in self.results:
            out[r.status] += 1
        return out

    def to_json(self) -> dict[str, Any]:
        return jsonable(
            {
                "cases": [r.to_json() for r in self.results],
                "summary": self.counts(),
                "passed": self.passed,
                "methods": self.methods,
                "wall_s": round(self.wall_s, 3),
                "tolerances": {
                    "brightness_rtol": BRIGHTNESS_RTOL,
                    "continuity": CONTINUITY_TOL,
                    "found_min": FOUND_MIN,
                    "exact_min": EXACT_MIN,
                },
                **self.meta,
            }
        )


def _call(method: Callable, frame: Frame):
    t0 = time.perf_counter()
    try:
        out = method(frame)
    except PluginError:  # a plugin that broke its contract (not a Reflection): exit 2, naming it
        raise
    except Exception as e:  # recorded as a failed check: one broken case must not hide the others
        return None, (time.perf_counter() - t0) * 1e3, f"{type(e).__name__}: {e}"
    return out, (time.perf_counter() - t0) * 1e3, None


def _first_failure(checks: dict[str, dict]) -> tuple[str | None, dict | None]:
    for name in SAFETY_CHECKS:
        c = checks.get(name)
        if c is not None and not c["passed"]:
            return name, c.get("worst_pixel")
    return None, None


def _safety(case: StabilityCase, method_name: str, checks: dict) -> tuple[bool, dict]:
    """(every safety check passed, {check: result} of the failed ones the case excuses for the method)."""
    excused = {k: checks[k] for k in case.excused.get(method_name, ()) if k in checks and not checks[k]["passed"]}
    excused = {k: c for k, c in excused.items() if k in EXCUSABLE}
    return all(c["passed"] for k, c in checks.items() if k not in excused), excused


def _limitation_note(note: str, hits: dict[str, Any], excused: dict | None = None) -> str:
    note += "".join(f"; {k}: {c.get('bad_pixels')} bad pixels, as documented" for k, c in (excused or {}).items())
    n, found = hits.get("camera_facing", 0), hits.get("camera_facing_covered", 0)
    if not n:
        return f"limitation: {note}"
    measured = f"measured: coverage > 0 on {found} of {n} camera-facing reflective pixels"
    if "camera_facing_visible" in hits:
        nv, fv = hits["camera_facing_visible"], hits["camera_facing_visible_found"]
        measured += (
            f", {fv} of the {nv} whose mirror hit is on screen"
            if nv
            else " (none of them has its mirror hit on screen)"
        )
    if n and found == n:
        measured += " (the limitation was not observed here)"
    return f"limitation: {note}; {measured}"


def _accuracy_note(checks: dict[str, dict]) -> str:
    parts = []
    if "found" in checks:
        c = checks["found"]
        parts.append(
            f"found {c['found']} of {c['reachable']} reachable on-screen mirror hits "
            f"({c['measured']:.0%}, min {c['min']:.0%})"
        )
    if "exact" in checks:
        c = checks["exact"]
        parts.append(f"{c['within_1px']} of them within 1 px ({c['measured']:.0%}, min {c['min']:.0%})")
    if "seam" in checks:
        c = checks["seam"]
        parts.append(
            f"roughness seam read {c['reach_px']:g} px across (max {c['max_reach_px']:g}), "
            f"own/other lobe {c['own_over_other']:.2f} (max {c['max_own_over_other']:g})"
        )
    return "; ".join(parts)


def _accuracy(case: StabilityCase, built: Built, first: Reflection, method: Callable) -> dict[str, dict]:
    """The accuracy checks of a method's output: ``found``, ``exact`` and (a roughness seam) ``seam``."""
    found_min, exact_min = case.accuracy.get("found", FOUND_MIN), case.accuracy.get("exact", EXACT_MIN)
    return {**accuracy_checks(built, first, found_min, exact_min), **seam_checks(built, first, method)}


def run_case(
    case: StabilityCase,
    built: Built,
    method_name: str,
    method: Callable,
    *,
    partner: tuple[Built, Reflection] | None = None,
    thumbnails: bool = True,
) -> tuple[StabilityResult, Reflection | None]:
    """Run one method on one built case twice and check it."""
    frame = built.frame
    H, W = frame.shape
    first, t1, err = _call(method, frame)
    run_ms = [t1]
    if err is None and not isinstance(first, Reflection):
        err = f"returned {type(first).__name__}, not a Reflection"
    if err is not None:
        checks = {"runs": {"passed": False, "error": err}}
        return StabilityResult(
            case.name, method_name, False, "fail", checks, None, f"runs: {err}", case.title, (W, H), run_ms=run_ms
        ), None
    second, t2, err2 = _call(method, frame)
    run_ms.append(t2)
    if err2 is not None or not isinstance(second, Reflection):
        checks = check_reflection(frame, first)
        checks["deterministic"] = {"passed": False, "error": f"second run: {err2 or type(second).__name__}"}
    else:
        checks = check_reflection(
            frame,
            first,
            second,
            partner=partner[1] if partner else None,
            partner_frame=partner[0].frame if partner else None,
        )
    if partner is None and case.continuity_with is not None:
        checks["continuity"] = {
            "passed": False,
            "error": f"no output of the partner case {case.continuity_with!r} "
            f"(it must run first, with the same method)",
        }
    safe, excused = _safety(case, method_name, checks)
    hits = hit_stats(built, first) if checks["runs"]["passed"] else {}
    accuracy = _accuracy(case, built, first, method) if checks["runs"]["passed"] else {}
    checks.update(accuracy)
    accurate = all(c["passed"] for c in accuracy.values())
    limitation = case.limitations.get(method_name)
    if limitation is None and not accurate:
        # a limitation of every method ("*"), or of the method as published
        limitation = case.limitations.get("*") or (
            "the method as published (its preset's settings, docs/methods.md)" if "@paper" in method_name else None
        )
    passed = safe and (accurate or limitation is not None)
    failed, worst = _first_failure(checks)
    if not passed and safe:
        status, note = "fail", "inaccurate: " + _accuracy_note(accuracy)
        worst = None
    elif not passed:
        bad = [k for k in SAFETY_CHECKS if k in checks and not checks[k]["passed"]]
        parts = []
        for k in bad:
            c = checks[k]
            detail = c.get("error") or (f"{c['bad_pixels']} bad pixels" if "bad_pixels" in c else "")
            if "worst_pixel" in c:
                detail += f", worst at (row, col) {tuple(c['worst_pixel']['pixel'])}"
            parts.append(f"{k}: {detail}")
        status, note = "fail", "; ".join(parts)
        worst = {"check": failed, **worst} if worst else None
    elif limitation is not None:
        status = "limitation"
        note = _limitation_note(limitation, hits, excused) + (f"; {_accuracy_note(accuracy)}" if accuracy else "")
    else:
        status, note = "pass", _accuracy_note(accuracy)
    thumb = thumbnail_png(np.asarray(first.radiance)) if thumbnails and checks["runs"]["passed"] else None
    return StabilityResult(
        case.name, method_name, passed, status, checks, worst, note, case.title, (W, H), hits, run_ms, thumb
    ), first


def run_suite(
    case_list: Iterable[StabilityCase],
    methods: Mapping[str, Callable],
    *,
    thumbnails: bool = True,
    progress: Callable[[str], None] | None = None,
) -> SuiteResult:
    """Every case through every method. ``methods`` maps a name to ``f(frame) -> Reflection``
    (e.g. ``ssct.METHODS``). Cases run in order; a continuity case needs its partner earlier
    in the list (its outputs are kept until then)."""
    t0 = time.perf_counter()
    case_list = list(case_list)
    needed = {c.continuity_with for c in case_list if c.continuity_with}
    kept: dict[tuple[str, str], tuple[Built, Reflection]] = {}
    results: list[StabilityResult] = []
    case_thumbs: dict[str, bytes] = {}
    expected_thumbs: dict[str, bytes] = {}
    for case in case_list:
        built = case.build()
        if thumbnails:
            case_thumbs[case.name] = thumbnail_png(built.frame.color)
            mirror = expected_mirror(built)
            if mirror is not None:
                expected_thumbs[case.name] = thumbnail_png(mirror)
        for mname, method in methods.items():
            if progress:
                progress(f"{case.name} / {mname}")
            partner = kept.get((case.continuity_with, mname)) if case.continuity_with else None
            res, out = run_case(case, built, mname, method, partner=partner, thumbnails=thumbnails)
            if case.name in needed and out is not None:
                kept[(case.name, mname)] = (built, out)
            results.append(res)
    return SuiteResult(
        results,
        case_thumbs,
        {c.name: c.title for c in case_list},
        list(methods),
        time.perf_counter() - t0,
        expected_thumbnails=expected_thumbs,
    )


def expected_mirror(built: Built) -> np.ndarray | None:
    """The exact mirror image of an analytic case: the colour buffer at each reflective pixel's
    mirror hit where that hit is on screen, else 0 (what a perfect screen-space tracer returns
    at roughness 0). None for a case without an analytic scene."""
    if built.scene is None:
        return None
    frame = built.frame
    px, vis, _ = built.mirror_hits
    H, W = frame.shape
    out = np.zeros((H, W, 3), np.float32)
    ok = vis & frame.reflective
    ij = np.floor(np.nan_to_num(np.asarray(px)[ok])).astype(int)
    out[ok] = frame.color[np.clip(ij[:, 1], 0, H - 1), np.clip(ij[:, 0], 0, W - 1)]
    return out


# -- thumbnails -----------------------------------------------------------------------------------------


def thumbnail_png(img: np.ndarray, box: tuple[int, int] = (96, 64)) -> bytes:
    """A small tone-mapped PNG of an (H, W, 3) HDR image (non-finite pixels shown magenta)."""
    from PIL import Image  # deferred: PIL loads only when an image is encoded

    a = np.asarray(img, dtype=np.float64)
    bad = ~np.isfinite(a).all(axis=-1)
    a = np.where(np.isfinite(a), np.maximum(a, 0.0), 0.0)
    a = 2.0 * a / (1.0 + 2.0 * a)  # Reinhard, exposure 2
    rgb = (np.clip(a, 0, 1) ** (1 / 2.2) * 255 + 0.5).astype(np.uint8)
    rgb[bad] = (255, 0, 255)
    H, W = rgb.shape[:2]
    s = min(box[0] / W, box[1] / H)
    size = (max(4, round(W * s)), max(4, round(H * s)))
    im = Image.fromarray(rgb, "RGB")
    im = im.resize(size, Image.NEAREST if s >= 1 else Image.BOX)
    buf = io.BytesIO()
    im.save(buf, format="PNG", optimize=True)
    return buf.getvalue()
