"""The stability suite: every stiff case (``harness.suites.stability_cases``) through every method, checked.

Checks on each (case, method), from DESIGN.md "Where it must not break":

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
status ``limitation``: their safety checks still have to pass,
and the note says what was measured.

Entry points: :func:`run_suite` (returns a :class:`SuiteResult`), :func:`write_report`
(``stability.json`` + ``stability.html``, written atomically), :func:`check_reflection`.
"""
from __future__ import annotations

import base64
import dataclasses
import html
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from ssct.frame import Frame, Reflection

from harness.suites.stability_cases import Built, Case

__all__ = ["BRIGHTNESS_RTOL", "CONTINUITY_TOL", "FOUND_MIN", "EXACT_MIN", "reachable_hits", "accuracy_checks", "CaseResult", "SuiteResult", "check_reflection",
           "mirror_directions", "hit_stats", "run_case", "run_suite", "write_report", "thumbnail_png"]

#: Relative tolerance of the brightness bound (float32 rounding of weighted averages).
BRIGHTNESS_RTOL = 1e-5
#: Continuity: |radiance - partner radiance| <= CONTINUITY_TOL * max radiance and
#: |coverage - partner coverage| <= CONTINUITY_TOL at every pixel. At GGX alpha 1e-6 the
#: lobe is ~1e-6 rad wide, far below a pixel, so any larger jump is a discontinuity.
CONTINUITY_TOL = 1e-3

SAFETY_CHECKS = ("runs", "finite", "coverage_range", "non_negative", "brightness", "miss_is_black", "continuity",
                 "deterministic")


# -- helpers ----------------------------------------------------------------------------------------

def _jsonable(x: Any) -> Any:
    """Python/numpy values -> strict JSON values (non-finite floats become strings)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    return x


def _pixel(frame_shape, flat_index: int) -> list[int]:
    i, j = np.unravel_index(int(flat_index), frame_shape)
    return [int(i), int(j)]


def _value_at(a: np.ndarray, ij) -> Any:
    v = a[ij[0], ij[1]]
    return v.tolist() if isinstance(v, np.ndarray) else float(v)


def mirror_directions(frame: Frame) -> np.ndarray:
    """(H, W, 3) view-space mirror direction of every pixel (zeros on sky)."""
    p = frame.view_positions()
    geo = np.isfinite(frame.depth)
    p = np.where(geo[..., None], p, 0.0)
    v = p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-300)
    n = frame.normal.astype(np.float64)
    r = v - 2.0 * (v * n).sum(-1, keepdims=True) * n
    return np.where(geo[..., None], r, 0.0)


#: Accuracy: fraction of the reachable on-screen mirror hits a method must find ...
FOUND_MIN = 0.9
#: ... and fraction of those found that must lie within 1 px of the exact hit.
EXACT_MIN = 0.9
ACCURACY_CHECKS = ("found", "exact")


def reachable_hits(built: Built) -> np.ndarray | None:
    """(H, W) bool: reflective pixels whose mirror ray hits, on screen and unoccluded,
    the side of a surface the camera sees (None without an analytic scene)."""
    if built.scene is None:
        return None
    frame = built.frame
    hit_px, visible, _ = built.mirror_hits
    vis = visible & frame.reflective
    if not vis.any():
        return vis
    H, W = frame.shape
    ij = np.nan_to_num(hit_px, nan=0.0)
    ix = np.clip(np.floor(ij[..., 0]).astype(int), 0, W - 1)
    iy = np.clip(np.floor(ij[..., 1]).astype(int), 0, H - 1)
    n_hit = frame.normal[iy, ix].astype(np.float64)              # faces the camera (Frame contract)
    front = (n_hit * mirror_directions(frame)).sum(-1) < 0.0
    return vis & front


def accuracy_checks(built: Built, refl: Reflection, found_min: float, exact_min: float) -> dict[str, dict]:
    """The ``found`` and ``exact`` checks (empty without reachable hits)."""
    reach = reachable_hits(built)
    if reach is None or not reach.any():
        return {}
    hp = refl.diagnostics.get("hit_px") if isinstance(refl.diagnostics, dict) else None
    if hp is not None and np.shape(hp) == built.frame.shape + (2,):
        hp = np.asarray(hp, dtype=np.float64)
        found = reach & np.isfinite(hp[..., 0])
    else:
        hp = None
        found = reach & (np.nan_to_num(np.asarray(refl.coverage, dtype=np.float64)) > 0)
    n, k = int(reach.sum()), int(found.sum())
    out = {"found": {"passed": k >= found_min * n, "measured": k / n, "min": found_min,
                     "reachable": n, "found": k}}
    if hp is not None and k:
        err = np.linalg.norm(hp - built.mirror_hits[0], axis=-1)
        exact = int((found & (err <= 1.0)).sum())
        out["exact"] = {"passed": exact >= exact_min * k, "measured": exact / k, "min": exact_min,
                        "within_1px": exact, "found": k}
    return out


# -- checks -----------------------------------------------------------------------------------------

def _as_arrays(refl: Reflection):
    return np.asarray(refl.radiance), np.asarray(refl.coverage)


def check_reflection(frame: Frame, first: Reflection, second: Reflection | None = None,
                     partner: Reflection | None = None, partner_frame: Frame | None = None) -> dict[str, dict]:
    """All safety checks of one method's output on one frame.

    ``second`` is the output of a repeated run (determinism); ``partner`` the output on
    the continuity partner's frame (``partner_frame``). Returns ``{check: {"passed": bool, ...}}``;
    a failing check carries ``worst_pixel`` ``{"pixel": [row, col], "value": ...}``.
    """
    H, W = frame.shape
    checks: dict[str, dict] = {}
    rad, cov = _as_arrays(first)
    if rad.shape != (H, W, 3) or cov.shape != (H, W):
        checks["runs"] = {"passed": False, "error": f"radiance has shape {rad.shape}, coverage {cov.shape}; "
                                                     f"expected {(H, W, 3)} and {(H, W)}"}
        return checks
    checks["runs"] = {"passed": True, "dtype": [str(rad.dtype), str(cov.dtype)]}
    with np.errstate(invalid="ignore", over="ignore"):
        rad64, cov64 = rad.astype(np.float64), cov.astype(np.float64)

    # finite
    bad = ~np.isfinite(rad64).all(axis=-1) | ~np.isfinite(cov64)
    c: dict[str, Any] = {"passed": not bad.any(), "bad_pixels": int(bad.sum())}
    if bad.any():
        ij = _pixel((H, W), np.flatnonzero(bad)[0])
        c["worst_pixel"] = {"pixel": ij, "value": {"radiance": _value_at(rad64, ij), "coverage": _value_at(cov64, ij)}}
    checks["finite"] = c

    # coverage in [0, 1]
    with np.errstate(invalid="ignore"):
        excess = np.where(np.isfinite(cov64), np.maximum(cov64 - 1.0, -cov64), 0.0)
    bad = excess > 0
    c = {"passed": not bad.any(), "bad_pixels": int(bad.sum()),
         "min": float(np.nanmin(cov64)) if cov64.size else 0.0, "max": float(np.nanmax(cov64)) if cov64.size else 0.0}
    if bad.any():
        ij = _pixel((H, W), np.argmax(excess))
        c["worst_pixel"] = {"pixel": ij, "value": _value_at(cov64, ij)}
    checks["coverage_range"] = c

    # brightness and sign
    limit = frame.max_radiance()
    finite_rad = np.where(np.isfinite(rad64), rad64, 0.0)
    peak = finite_rad.max(axis=-1)
    tol = BRIGHTNESS_RTOL * limit
    bad = peak > limit + tol
    c = {"passed": not bad.any(), "bad_pixels": int(bad.sum()), "max_output": float(peak.max()),
         "max_input": limit, "rtol": BRIGHTNESS_RTOL}
    if bad.any():
        ij = _pixel((H, W), np.argmax(peak))
        c["worst_pixel"] = {"pixel": ij, "value": _value_at(rad64, ij), "limit": limit}
    checks["brightness"] = c

    low = finite_rad.min(axis=-1)
    bad = low < -tol
    c = {"passed": not bad.any(), "bad_pixels": int(bad.sum()), "min_output": float(low.min())}
    if bad.any():
        ij = _pixel((H, W), np.argmin(low))
        c["worst_pixel"] = {"pixel": ij, "value": _value_at(rad64, ij)}
    checks["non_negative"] = c

    # the Reflection contract: radiance is 0 where nothing was found (coverage 0)
    miss = (cov64 == 0) & (np.abs(finite_rad).max(axis=-1) > 0)
    c = {"passed": not miss.any(), "bad_pixels": int(miss.sum())}
    if miss.any():
        ij = _pixel((H, W), np.argmax(np.where(miss, np.abs(finite_rad).max(axis=-1), -1.0)))
        c["worst_pixel"] = {"pixel": ij, "value": {"radiance": _value_at(rad64, ij), "coverage": 0.0}}
    checks["miss_is_black"] = c

    # continuity as roughness -> 0
    if partner is not None:
        prad, pcov = _as_arrays(partner)
        if prad.shape != rad.shape or pcov.shape != cov.shape:
            checks["continuity"] = {"passed": False, "error": "partner output has another shape"}
        else:
            scale = max(limit, partner_frame.max_radiance() if partner_frame is not None else limit, 1e-30)
            with np.errstate(invalid="ignore"):
                drad = np.abs(rad64 - prad.astype(np.float64)).max(axis=-1) / scale
                dcov = np.abs(cov64 - pcov.astype(np.float64))
            d = np.fmax(np.nan_to_num(drad, nan=np.inf), np.nan_to_num(dcov, nan=np.inf))
            bad = d > CONTINUITY_TOL
            c = {"passed": not bad.any(), "bad_pixels": int(bad.sum()), "tolerance": CONTINUITY_TOL,
                 "max_radiance_diff_rel": float(np.max(drad)) if drad.size else 0.0,
                 "max_coverage_diff": float(np.max(dcov)) if dcov.size else 0.0}
            if bad.any():
                ij = _pixel((H, W), np.argmax(d))
                c["worst_pixel"] = {"pixel": ij, "value": {
                    "radiance": _value_at(rad64, ij), "partner_radiance": _value_at(prad.astype(np.float64), ij),
                    "coverage": _value_at(cov64, ij), "partner_coverage": _value_at(pcov.astype(np.float64), ij)}}
            checks["continuity"] = c

    # bit-identical repeated runs
    if second is not None:
        rad2, cov2 = _as_arrays(second)
        same_shape = rad2.shape == rad.shape and cov2.shape == cov.shape and rad2.dtype == rad.dtype \
            and cov2.dtype == cov.dtype
        identical = same_shape and np.ascontiguousarray(rad).tobytes() == np.ascontiguousarray(rad2).tobytes() \
            and np.ascontiguousarray(cov).tobytes() == np.ascontiguousarray(cov2).tobytes()
        c = {"passed": bool(identical)}
        if not same_shape:
            c["error"] = f"second run: radiance {rad2.shape} {rad2.dtype}, coverage {cov2.shape} {cov2.dtype}"
        elif not identical:
            # compare bit patterns, so NaN == NaN of the same payload counts as equal
            diff = (rad.view(np.uint8).reshape(H, W, -1) != rad2.view(np.uint8).reshape(H, W, -1)).any(-1) | \
                   (cov.view(np.uint8).reshape(H, W, -1) != cov2.view(np.uint8).reshape(H, W, -1)).any(-1)
            ij = _pixel((H, W), np.flatnonzero(diff)[0])
            c["bad_pixels"] = int(diff.sum())
            c["worst_pixel"] = {"pixel": ij, "value": {
                "run1": {"radiance": _value_at(rad64, ij), "coverage": _value_at(cov64, ij)},
                "run2": {"radiance": _value_at(rad2.astype(np.float64), ij),
                         "coverage": _value_at(cov2.astype(np.float64), ij)}}}
        checks["deterministic"] = c
    return checks


def hit_stats(built: Built, refl: Reflection) -> dict[str, Any]:
    """What the method found, for the notes (not a pass/fail check): on-screen mirror
    hits found (coverage > 0), camera-facing rays (view-space r_z <= 0) and their hits."""
    frame = built.frame
    refl_px = frame.reflective
    cov = np.nan_to_num(np.asarray(refl.coverage, dtype=np.float64), nan=0.0)
    if cov.shape != frame.shape:
        return {}
    out: dict[str, Any] = {"reflective": int(refl_px.sum()),
                           "covered": int((refl_px & (cov > 0)).sum())}
    rz = mirror_directions(frame)[..., 2]
    facing = refl_px & (rz <= 0)
    out["camera_facing"] = int(facing.sum())
    out["camera_facing_covered"] = int((facing & (cov > 0)).sum())
    if built.scene is not None and refl_px.any():
        _, visible, _ = built.mirror_hits
        vis = refl_px & visible
        out["visible_hits"] = int(vis.sum())
        out["visible_hits_found"] = int((vis & (cov > 0)).sum())
        out["camera_facing_visible"] = int((vis & facing).sum())
        out["camera_facing_visible_found"] = int((vis & facing & (cov > 0)).sum())
    return out


# -- running ----------------------------------------------------------------------------------------

@dataclasses.dataclass
class CaseResult:
    name: str
    method: str
    passed: bool
    status: str                          #: "pass", "fail" or "limitation"
    checks: dict[str, dict]
    worst_pixel: dict | None
    note: str
    title: str = ""
    resolution: tuple[int, int] = (0, 0)  #: (W, H)
    hits: dict[str, Any] = dataclasses.field(default_factory=dict)
    run_ms: list[float] = dataclasses.field(default_factory=list)
    thumbnail: bytes | None = None        #: PNG of the method's output (not in the JSON)

    def to_json(self) -> dict[str, Any]:
        return _jsonable({"name": self.name, "method": self.method, "passed": self.passed, "status": self.status,
                          "checks": self.checks, "worst_pixel": self.worst_pixel, "note": self.note,
                          "title": self.title, "resolution": list(self.resolution), "hits": self.hits,
                          "run_ms": [round(t, 3) for t in self.run_ms]})


@dataclasses.dataclass
class SuiteResult:
    results: list[CaseResult]
    case_thumbnails: dict[str, bytes]     #: case name -> PNG of its colour buffer
    case_titles: dict[str, str]
    methods: list[str]
    wall_s: float = 0.0
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)   #: e.g. backend, versions (into the JSON)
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
        return _jsonable({"cases": [r.to_json() for r in self.results], "summary": self.counts(),
                          "passed": self.passed, "methods": self.methods, "wall_s": round(self.wall_s, 3),
                          "tolerances": {"brightness_rtol": BRIGHTNESS_RTOL, "continuity": CONTINUITY_TOL,
                                         "found_min": FOUND_MIN, "exact_min": EXACT_MIN}, **self.meta})


def _call(method: Callable, frame: Frame):
    t0 = time.perf_counter()
    from harness.scoring.plugins import PluginError
    try:
        out = method(frame)
    except PluginError:             # a plugin that broke its contract (not a Reflection): exit 2, naming it
        raise
    except Exception as e:          # recorded as a failed check: one broken case must not hide the others
        return None, (time.perf_counter() - t0) * 1e3, f"{type(e).__name__}: {e}"
    return out, (time.perf_counter() - t0) * 1e3, None


def _first_failure(checks: dict[str, dict]) -> tuple[str | None, dict | None]:
    for name in SAFETY_CHECKS:
        c = checks.get(name)
        if c is not None and not c["passed"]:
            return name, c.get("worst_pixel")
    return None, None


def _limitation_note(note: str, hits: dict[str, Any]) -> str:
    n, found = hits.get("camera_facing", 0), hits.get("camera_facing_covered", 0)
    if not n:
        return f"limitation: {note}"
    measured = f"measured: coverage > 0 on {found} of {n} camera-facing reflective pixels"
    if "camera_facing_visible" in hits:
        nv, fv = hits["camera_facing_visible"], hits["camera_facing_visible_found"]
        measured += (f", {fv} of the {nv} whose mirror hit is on screen" if nv
                     else " (none of them has its mirror hit on screen)")
    if n and found == n:
        measured += " (the limitation was not observed here)"
    return f"limitation: {note}; {measured}"


def _accuracy_note(checks: dict[str, dict]) -> str:
    parts = []
    if "found" in checks:
        c = checks["found"]
        parts.append(f"found {c['found']} of {c['reachable']} reachable on-screen mirror hits "
                     f"({c['measured']:.0%}, min {c['min']:.0%})")
    if "exact" in checks:
        c = checks["exact"]
        parts.append(f"{c['within_1px']} of them within 1 px ({c['measured']:.0%}, min {c['min']:.0%})")
    return "; ".join(parts)


def run_case(case: Case, built: Built, method_name: str, method: Callable, *,
             partner: tuple[Built, Reflection] | None = None,
             thumbnails: bool = True) -> tuple[CaseResult, Reflection | None]:
    """Run one method on one built case twice and check it."""
    frame = built.frame
    H, W = frame.shape
    first, t1, err = _call(method, frame)
    run_ms = [t1]
    if err is None and not isinstance(first, Reflection):
        err = f"returned {type(first).__name__}, not a Reflection"
    if err is not None:
        checks = {"runs": {"passed": False, "error": err}}
        return CaseResult(case.name, method_name, False, "fail", checks, None, f"runs: {err}", case.title,
                          (W, H), run_ms=run_ms), None
    second, t2, err2 = _call(method, frame)
    run_ms.append(t2)
    if err2 is not None or not isinstance(second, Reflection):
        checks = check_reflection(frame, first)
        checks["deterministic"] = {"passed": False, "error": f"second run: {err2 or type(second).__name__}"}
    else:
        checks = check_reflection(frame, first, second,
                                  partner=partner[1] if partner else None,
                                  partner_frame=partner[0].frame if partner else None)
    if partner is None and case.continuity_with is not None:
        checks["continuity"] = {"passed": False, "error": f"no output of the partner case {case.continuity_with!r} "
                                                          f"(it must run first, with the same method)"}
    safe = all(c["passed"] for c in checks.values())
    hits = hit_stats(built, first) if checks["runs"]["passed"] else {}
    accuracy = accuracy_checks(built, first, case.accuracy.get("found", FOUND_MIN),
                               case.accuracy.get("exact", EXACT_MIN)) if checks["runs"]["passed"] else {}
    checks.update(accuracy)
    accurate = all(c["passed"] for c in accuracy.values())
    limitation = case.limitations.get(method_name)
    if limitation is None and not accurate:
        # a limitation of every method ("*"), or of the method as published
        limitation = case.limitations.get("*") or (
            "the method as published (its preset's settings, docs/methods.md)" if "@paper" in method_name else None)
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
        note = _limitation_note(limitation, hits) + (f"; {_accuracy_note(accuracy)}" if accuracy else "")
    else:
        status, note = "pass", _accuracy_note(accuracy)
    thumb = thumbnail_png(np.asarray(first.radiance)) if thumbnails and checks["runs"]["passed"] else None
    return CaseResult(case.name, method_name, passed, status, checks, worst, note, case.title, (W, H), hits,
                      run_ms, thumb), first


def run_suite(case_list: Iterable[Case], methods: Mapping[str, Callable], *, thumbnails: bool = True,
              progress: Callable[[str], None] | None = None) -> SuiteResult:
    """Every case through every method. ``methods`` maps a name to ``f(frame) -> Reflection``
    (e.g. ``ssct.METHODS``). Cases run in order; a continuity case needs its partner earlier
    in the list (its outputs are kept until then)."""
    t0 = time.perf_counter()
    case_list = list(case_list)
    needed = {c.continuity_with for c in case_list if c.continuity_with}
    kept: dict[tuple[str, str], tuple[Built, Reflection]] = {}
    results: list[CaseResult] = []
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
    return SuiteResult(results, case_thumbs, {c.name: c.title for c in case_list}, list(methods),
                       time.perf_counter() - t0, expected_thumbnails=expected_thumbs)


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


# -- report -----------------------------------------------------------------------------------------

def thumbnail_png(img: np.ndarray, box: tuple[int, int] = (96, 64)) -> bytes:
    """A small tone-mapped PNG of an (H, W, 3) HDR image (non-finite pixels shown magenta)."""
    from PIL import Image

    a = np.asarray(img, dtype=np.float64)
    bad = ~np.isfinite(a).all(axis=-1)
    a = np.where(np.isfinite(a), np.maximum(a, 0.0), 0.0)
    a = 2.0 * a / (1.0 + 2.0 * a)                       # Reinhard, exposure 2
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


def _img(png: bytes | None, alt: str) -> str:
    if not png:
        return '<span class="noimg">no output</span>'
    from PIL import Image
    w = Image.open(io.BytesIO(png)).width
    return (f'<img class="thumb" style="width: {w}px" alt="{html.escape(alt)}" '
            f'src="data:image/png;base64,{base64.b64encode(png).decode()}">')


_CSS = """
td.cell { min-width: 13em; max-width: 20em; text-align: left; } td.case { max-width: 14em; text-align: left; }
.thumbs { display: flex; gap: 4px; align-items: flex-start; } .thumbs figure figcaption { font-size: 10px; color: #555; }
table.checks { font-size: 11px; margin: 2px 0; } table.checks td { padding: 1px 4px; text-align: left; }
.legend span { margin-right: 12px; }
"""

#: The outcome of one case and method, as the page shows it: (css class, badge). A limitation
#: is drawn in a warning style, an inaccurate result as a failure: neither is a green cell.
_STYLE = {"pass": ("pass", "PASS"), "fail": ("fail", "FAIL"), "limitation": ("limit", "LIMITATION")}


def _checks_table(r: CaseResult) -> str:
    rows = []
    for name, c in r.checks.items():
        detail = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                           for k, v in c.items() if k != "passed" and not isinstance(v, (dict, list)))
        rows.append(f'<tr class="{"pass" if c.get("passed") else "fail"}"><td>{html.escape(name)}</td>'
                    f'<td>{"ok" if c.get("passed") else "FAILED"}</td><td>{html.escape(detail)}</td></tr>')
    if r.hits:
        rows.append('<tr><td>hits</td><td></td><td>' + html.escape(", ".join(f"{k} {v}" for k, v in r.hits.items()))
                    + "</td></tr>")
    rows.append(f'<tr><td>run ms</td><td></td><td>{", ".join(f"{t:.1f}" for t in r.run_ms)}</td></tr>')
    return f'<table class="checks">{"".join(rows)}</table>'


def render_html(suite: SuiteResult, out_dir=None) -> str:
    from harness.report.common import asset, nav_html
    counts = suite.counts()
    by_case: dict[str, dict[str, CaseResult]] = {}
    order: list[str] = []
    for r in suite.results:
        if r.name not in by_case:
            by_case[r.name] = {}
            order.append(r.name)
        by_case[r.name][r.method] = r
    head = "".join(f"<th>{html.escape(m)}</th>" for m in suite.methods)
    rows = []
    for name in order:
        cells = []
        any_r = next(iter(by_case[name].values()))
        W, H = any_r.resolution
        for m in suite.methods:
            r = by_case[name].get(m)
            if r is None:
                cells.append("<td></td>")
                continue
            cls, badge = _STYLE[r.status]
            note = f"<small>{html.escape(r.note)}</small>" if r.note else ""
            cells.append(f'<td class="cell {cls}"><span class="badge {cls}">{badge}</span>'
                         f'{_img(r.thumbnail, f"{m} on {name}")}{note}'
                         f"<details><summary>checks</summary>{_checks_table(r)}</details></td>")
        exp = suite.expected_thumbnails.get(name)
        rows.append(f'<tr id="{html.escape(name)}"><td class="case"><b>{html.escape(name)}</b><br><small>{W}x{H}: '
                    f"{html.escape(suite.case_titles.get(name, ''))}</small></td>"
                    f'<td class="l"><div class="thumbs"><figure>{_img(suite.case_thumbnails.get(name), f"colour buffer of {name}")}'
                    f"<figcaption>colour</figcaption></figure>"
                    + (f'<figure>{_img(exp, f"expected mirror image of {name}")}<figcaption>expected mirror</figcaption></figure>'
                       if exp else "") + "</div></td>"
                    + "".join(cells) + "</tr>")
    verdict = "all safety checks pass" if suite.passed else "SOME CHECKS FAIL"
    nav = nav_html("stability", out_dir or ".")
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; "
            "style-src 'unsafe-inline'; script-src 'unsafe-inline'\"><title>ssct stability suite</title>"
            f"<style>{asset('report.css')}{_CSS}</style></head><body>{nav}"
            f"<h1>Stability suite: {html.escape(verdict)}</h1>"
            f'<p class="legend small"><span class="badge pass">PASS</span>{counts["pass"]} '
            f'<span class="badge limit">LIMITATION</span>{counts["limitation"]} '
            f'<span class="badge fail">FAIL</span>{counts["fail"]} · {len(order)} cases × {len(suite.methods)} methods, '
            f"{suite.wall_s:.1f} s</p>"
            f'<p class="small">Checks per case and '
            f"method: finite output, coverage in [0, 1], no negative radiance, black where coverage is 0, no "
            f"reflection brighter than the brightest input radiance (relative tolerance {BRIGHTNESS_RTOL:g}), "
            f"continuity as roughness goes to 0 (tolerance {CONTINUITY_TOL:g}), bit-identical repeated runs; and accuracy: of the "
            f"reflective pixels whose exact mirror hit is on screen (on the side the camera sees), at least "
            f"{100 * FOUND_MIN:g} % found and at least {100 * EXACT_MIN:g} % of those within 1 px. A method that stays finite "
            f"but misses is a <b>FAIL</b> (inaccurate). <b>LIMITATION</b>: a case the method cannot handle by design, "
            f"documented, or an accuracy miss of a published preset (m@paper); its safety checks still pass. Thumbnails (click to enlarge): colour buffer, the expected mirror image (the colour at "
            f"each pixel's exact mirror hit when it is on screen), then each method's reflected radiance (tone mapped; "
            f"magenta = non-finite).</p>"
            f'<div class="wide"><table><tr><th class="l">case</th><th class="l">input · expected</th>{head}</tr>{"".join(rows)}</table></div>'
            f"<script>{asset('thumbs.js')}</script></body></html>")


def write_report(suite: SuiteResult, out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``stability.json`` and ``stability.html`` into ``out_dir`` (created if needed) as one
    set (:func:`harness.io.atomic.write_set`)."""
    from harness.io.atomic import write_set
    out = Path(out_dir)
    js = json.dumps(suite.to_json(), indent=1, allow_nan=False).encode()
    page = render_html(suite, out).encode()
    write_set(out, {"stability.json": js, "stability.html": page})
    from harness.report.hub import refresh_hub
    refresh_hub(out)
    return out / "stability.json", out / "stability.html"
