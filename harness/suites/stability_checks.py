"""The checks of the stability suite (:mod:`harness.suites.stability`, docs/stability.md): what a
method's Reflection must satisfy on a stiff case (finite, coverage in [0, 1], no brighter than the
brightest input, black where it misses, continuous as roughness goes to 0, the same on every run)
and how many of the reachable on-screen mirror hits it finds, and how exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.suites.stability_cases import Built
from ssct.frame import Frame, Reflection

__all__ = [
    "BRIGHTNESS_RTOL",
    "CONTINUITY_TOL",
    "SAFETY_CHECKS",
    "FOUND_MIN",
    "EXACT_MIN",
    "mirror_directions",
    "reachable_hits",
    "accuracy_checks",
    "SEAM_REACH_MAX",
    "SEAM_OWN_RATIO",
    "seam_checks",
    "check_reflection",
    "hit_stats",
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


#: The seam check: how far from a roughness seam (pixels) a method's output may differ from the
#: uniform frame of the pixel's own roughness: the widest footprint of the corrected methods, SSSR's
#: resolve radius (4 px; its neighbour offsets rounded to whole pixels). The cone methods and the
#: corrected SSLR read nothing of their neighbours' roughness (0 px).
SEAM_REACH_MAX = 4.0
#: ... and, within that reach, the mean distance to the own roughness's output over the mean distance
#: to the other half's must stay below this: each pixel keeps its own lobe.
SEAM_OWN_RATIO = 0.5


def seam_checks(built: Built, refl: Reflection, method) -> dict[str, dict]:
    """The ``seam`` check of a frame of two roughness halves (``built.seam``; empty otherwise): the
    method's output equals (1e-6 of the brightest output, float32 rounding) that of the uniform frame
    of each pixel's own roughness farther than SEAM_REACH_MAX px from the seam, and nearer it stays
    closer to its own roughness's output than to the other's (SEAM_OWN_RATIO)."""
    if built.seam is None:
        return {}
    left, right, col = built.seam
    u0, u1 = (np.asarray(method(f).radiance, np.float64) for f in (left, right))
    split = np.asarray(refl.radiance, np.float64)
    mask = built.frame.reflective
    cols = np.arange(mask.shape[1])[None, :]
    is_left = (cols < col)[..., None]
    own, other = np.where(is_left, u0, u1), np.where(is_left, u1, u0)
    scale = max(float(np.abs(own).max()), 1e-30)
    with np.errstate(invalid="ignore"):
        diff = np.nan_to_num(np.abs(split - own).max(-1) / scale, nan=np.inf)
    dist = np.broadcast_to(np.abs(cols + 0.5 - col), mask.shape)
    differs = mask & (diff > 1e-6)
    reach = float(dist[differs].max() + 0.5) if differs.any() else 0.0
    near = mask & (dist <= max(reach, 0.5))
    d_own, d_other = (float(np.abs(split - x)[near].mean()) for x in (own, other))
    ratio = d_own / d_other if d_other > 0 else 0.0
    return {
        "seam": {
            "passed": reach <= SEAM_REACH_MAX and ratio <= SEAM_OWN_RATIO,
            "reach_px": reach,
            "max_reach_px": SEAM_REACH_MAX,
            "own_over_other": ratio,
            "max_own_over_other": SEAM_OWN_RATIO,
            "pixels_differing": int(differs.sum()),
        }
    }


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
