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
from harness.suites.stability_cases import EXCUSABLE, Built, StabilityCase
from ssct.frame import Frame, Reflection

__all__ = [
    "BRIGHTNESS_RTOL",
    "CONTINUITY_TOL",
    "FOUND_MIN",
    "EXACT_MIN",
    "reachable_hits",
    "accuracy_checks",
    "StabilityResult",
    "SuiteResult",
    "check_reflection",
    "mirror_directions",
    "hit_stats",
    "run_case",
    "run_suite",
    "thumbnail_png",
]

#: Relative tolerance of the brightness bound (float32 rounding of weighted averages).
BRIGHTNESS_RTOL = 1e-5
#: Continuity: |radiance - partner radiance| <= CONTINUITY_TOL * max radiance and
#: |coverage - partner coverage| <= CONTINUITY_TOL at every pixel. At GGX alpha 1e-6 the
#: lobe is ~1e-6 rad wide, far below a pixel, so any larger jump is a discontinuity.
CONTINUITY_TOL = 1e-3

SAFETY_CHECKS = (
    "runs",
    "finite",
    "coverage_range",
    "non_negative",
    "brightness",
    "miss_is_black",
    "continuity",
    "deterministic",
)


# -- helpers ----------------------------------------------------------------------------------------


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
    n_hit = frame.normal[iy, ix].astype(np.float64)  # faces the camera (Frame contract)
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
    out = {"found": {"passed": k >= found_min * n, "measured": k / n, "min": found_min, "reachable": n, "found": k}}
    if hp is not None and k:
        err = np.linalg.norm(hp - built.mirror_hits[0], axis=-1)
        exact = int((found & (err <= 1.0)).sum())
        out["exact"] = {
            "passed": exact >= exact_min * k,
            "measured": exact / k,
            "min": exact_min,
            "within_1px": exact,
            "found": k,
        }
    return out


# -- checks -----------------------------------------------------------------------------------------


def _as_arrays(refl: Reflection):
    return np.asarray(refl.radiance), np.asarray(refl.coverage)


def _check_finite(rad64: np.ndarray, cov64: np.ndarray) -> dict:
    """``finite``: radiance and coverage are finite everywhere."""
    shape = cov64.shape
    bad = ~np.isfinite(rad64).all(axis=-1) | ~np.isfinite(cov64)
    c: dict[str, Any] = {"passed": not bad.any(), "bad_pixels": int(bad.sum())}
    if bad.any():
        ij = _pixel(shape, np.flatnonzero(bad)[0])
        c["worst_pixel"] = {"pixel": ij, "value": {"radiance": _value_at(rad64, ij), "coverage": _value_at(cov64, ij)}}
    return c


def _check_coverage_range(cov64: np.ndarray) -> dict:
    """``coverage_range``: coverage lies in [0, 1]."""
    with np.errstate(invalid="ignore"):
        excess = np.where(np.isfinite(cov64), np.maximum(cov64 - 1.0, -cov64), 0.0)
    bad = excess > 0
    c = {
        "passed": not bad.any(),
        "bad_pixels": int(bad.sum()),
        "min": float(np.nanmin(cov64)) if cov64.size else 0.0,
        "max": float(np.nanmax(cov64)) if cov64.size else 0.0,
    }
    if bad.any():
        ij = _pixel(cov64.shape, np.argmax(excess))
        c["worst_pixel"] = {"pixel": ij, "value": _value_at(cov64, ij)}
    return c


def _check_brightness_and_sign(rad64: np.ndarray, finite_rad: np.ndarray, limit: float) -> tuple[dict, dict]:
    """``brightness`` (no pixel above the brightest input radiance, relative tolerance
    BRIGHTNESS_RTOL) and ``non_negative`` (none below minus that tolerance)."""
    shape = rad64.shape[:2]
    peak = finite_rad.max(axis=-1)
    tol = BRIGHTNESS_RTOL * limit
    bad = peak > limit + tol
    bright = {
        "passed": not bad.any(),
        "bad_pixels": int(bad.sum()),
        "max_output": float(peak.max()),
        "max_input": limit,
        "rtol": BRIGHTNESS_RTOL,
    }
    if bad.any():
        ij = _pixel(shape, np.argmax(peak))
        bright["worst_pixel"] = {"pixel": ij, "value": _value_at(rad64, ij), "limit": limit}
    low = finite_rad.min(axis=-1)
    bad = low < -tol
    sign = {"passed": not bad.any(), "bad_pixels": int(bad.sum()), "min_output": float(low.min())}
    if bad.any():
        ij = _pixel(shape, np.argmin(low))
        sign["worst_pixel"] = {"pixel": ij, "value": _value_at(rad64, ij)}
    return bright, sign


def _check_miss_is_black(rad64: np.ndarray, cov64: np.ndarray, finite_rad: np.ndarray) -> dict:
    """``miss_is_black``, the Reflection contract: radiance is 0 where nothing was found (coverage 0)."""
    miss = (cov64 == 0) & (np.abs(finite_rad).max(axis=-1) > 0)
    c = {"passed": not miss.any(), "bad_pixels": int(miss.sum())}
    if miss.any():
        ij = _pixel(cov64.shape, np.argmax(np.where(miss, np.abs(finite_rad).max(axis=-1), -1.0)))
        c["worst_pixel"] = {"pixel": ij, "value": {"radiance": _value_at(rad64, ij), "coverage": 0.0}}
    return c


def _check_continuity(rad64, cov64, partner: Reflection, scale: float) -> dict:
    """``continuity`` as roughness -> 0: within CONTINUITY_TOL of the partner's output at every
    pixel (radiance relative to `scale`, the larger of the two frames' brightest input)."""
    prad, pcov = _as_arrays(partner)
    if prad.shape != rad64.shape or pcov.shape != cov64.shape:
        return {"passed": False, "error": "partner output has another shape"}
    with np.errstate(invalid="ignore"):
        drad = np.abs(rad64 - prad.astype(np.float64)).max(axis=-1) / scale
        dcov = np.abs(cov64 - pcov.astype(np.float64))
    d = np.fmax(np.nan_to_num(drad, nan=np.inf), np.nan_to_num(dcov, nan=np.inf))
    bad = d > CONTINUITY_TOL
    c = {
        "passed": not bad.any(),
        "bad_pixels": int(bad.sum()),
        "tolerance": CONTINUITY_TOL,
        "max_radiance_diff_rel": float(np.max(drad)) if drad.size else 0.0,
        "max_coverage_diff": float(np.max(dcov)) if dcov.size else 0.0,
    }
    if bad.any():
        ij = _pixel(cov64.shape, np.argmax(d))
        c["worst_pixel"] = {
            "pixel": ij,
            "value": {
                "radiance": _value_at(rad64, ij),
                "partner_radiance": _value_at(prad.astype(np.float64), ij),
                "coverage": _value_at(cov64, ij),
                "partner_coverage": _value_at(pcov.astype(np.float64), ij),
            },
        }
    return c


def _check_deterministic(rad, cov, rad64, cov64, second: Reflection) -> dict:
    """``deterministic``: the repeated run gives bit-identical radiance and coverage."""
    H, W = cov.shape
    rad2, cov2 = _as_arrays(second)
    same_shape = (
        rad2.shape == rad.shape and cov2.shape == cov.shape and rad2.dtype == rad.dtype and cov2.dtype == cov.dtype
    )
    identical = (
        same_shape
        and np.ascontiguousarray(rad).tobytes() == np.ascontiguousarray(rad2).tobytes()
        and np.ascontiguousarray(cov).tobytes() == np.ascontiguousarray(cov2).tobytes()
    )
    c = {"passed": bool(identical)}
    if not same_shape:
        c["error"] = f"second run: radiance {rad2.shape} {rad2.dtype}, coverage {cov2.shape} {cov2.dtype}"
    elif not identical:
        # compare bit patterns, so NaN == NaN of the same payload counts as equal
        diff = (rad.view(np.uint8).reshape(H, W, -1) != rad2.view(np.uint8).reshape(H, W, -1)).any(-1) | (
            cov.view(np.uint8).reshape(H, W, -1) != cov2.view(np.uint8).reshape(H, W, -1)
        ).any(-1)
        ij = _pixel((H, W), np.flatnonzero(diff)[0])
        c["bad_pixels"] = int(diff.sum())
        c["worst_pixel"] = {
            "pixel": ij,
            "value": {
                "run1": {"radiance": _value_at(rad64, ij), "coverage": _value_at(cov64, ij)},
                "run2": {
                    "radiance": _value_at(rad2.astype(np.float64), ij),
                    "coverage": _value_at(cov2.astype(np.float64), ij),
                },
            },
        }
    return c


def check_reflection(
    frame: Frame,
    first: Reflection,
    second: Reflection | None = None,
    partner: Reflection | None = None,
    partner_frame: Frame | None = None,
) -> dict[str, dict]:
    """All safety checks of one method's output on one frame.

    ``second`` is the output of a repeated run (determinism); ``partner`` the output on
    the continuity partner's frame (``partner_frame``). Returns ``{check: {"passed": bool, ...}}``;
    a failing check carries ``worst_pixel`` ``{"pixel": [row, col], "value": ...}``.
    """
    H, W = frame.shape
    checks: dict[str, dict] = {}
    rad, cov = _as_arrays(first)
    if rad.shape != (H, W, 3) or cov.shape != (H, W):
        checks["runs"] = {
            "passed": False,
            "error": f"radiance has shape {rad.shape}, coverage {cov.shape}; expected {(H, W, 3)} and {(H, W)}",
        }
        return checks
    checks["runs"] = {"passed": True, "dtype": [str(rad.dtype), str(cov.dtype)]}
    with np.errstate(invalid="ignore", over="ignore"):
        rad64, cov64 = rad.astype(np.float64), cov.astype(np.float64)
    checks["finite"] = _check_finite(rad64, cov64)
    checks["coverage_range"] = _check_coverage_range(cov64)
    limit = frame.max_radiance()
    finite_rad = np.where(np.isfinite(rad64), rad64, 0.0)
    checks["brightness"], checks["non_negative"] = _check_brightness_and_sign(rad64, finite_rad, limit)
    checks["miss_is_black"] = _check_miss_is_black(rad64, cov64, finite_rad)
    if partner is not None:
        scale = max(limit, partner_frame.max_radiance() if partner_frame is not None else limit, 1e-30)
        checks["continuity"] = _check_continuity(rad64, cov64, partner, scale)
    if second is not None:
        checks["deterministic"] = _check_deterministic(rad, cov, rad64, cov64, second)
    return checks


def hit_stats(built: Built, refl: Reflection) -> dict[str, Any]:
    """What the method found, for the notes (not a pass/fail check): on-screen mirror
    hits found (coverage > 0), camera-facing rays (view-space r_z <= 0) and their hits."""
    frame = built.frame
    refl_px = frame.reflective
    cov = np.nan_to_num(np.asarray(refl.coverage, dtype=np.float64), nan=0.0)
    if cov.shape != frame.shape:
        return {}
    out: dict[str, Any] = {"reflective": int(refl_px.sum()), "covered": int((refl_px & (cov > 0)).sum())}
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
    from harness.scoring.plugins import PluginError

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
    return "; ".join(parts)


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
    accuracy = (
        accuracy_checks(built, first, case.accuracy.get("found", FOUND_MIN), case.accuracy.get("exact", EXACT_MIN))
        if checks["runs"]["passed"]
        else {}
    )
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
    from PIL import Image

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
