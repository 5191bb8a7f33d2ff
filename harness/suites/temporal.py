"""Temporal stability: a short camera path, every frame with its own reference.

Screen-space reflections flicker: as the camera moves, hits appear and disappear at the screen
border and behind occluders, and a method's answer can jump between frames where the true
reflection changes smoothly. Because the reference is rendered for every frame, no optical flow
is needed: for frames t-1 and t, on the canonical display
transform ``D`` (:func:`harness.scoring.display.display`) and the pixels reflective in both frames,

    dI = D(I_t) - D(I_{t-1}),   dR = D(R_t) - D(R_{t-1}),   temporal error = mean |dI - dR|

with ``I = specular_albedo * radiance`` (the scored image) and ``R`` the reference reflection.
0 means the method changes exactly as the reference does; a static camera gives 0 for any
deterministic method. Also recorded: the mean |dI| and |dR| (how much each changes), the
per-frame relMSE, LDR-FLIP and coverage (and their mean and standard deviation over time), the
same temporal error for the oracle (the masked screen-space limit, docs/report.md), and the reference's own
temporal noise floor (the second-seed reference scored as if it were a method).

Camera paths: :func:`orbit_matrices` turns a Mitsuba camera-to-world matrix about the vertical
axis through a pivot (the point the centre pixel sees). :func:`mitsuba_path` renders a built-in
scene along it (a wrapper Scene whose sensor ``to_world`` is replaced; every pose is its own
cache entry). :func:`synthetic_path` is the Mitsuba-free fallback: the analytic floor-and-wall
scene of :mod:`harness.frames.synthetic` with the camera sliding sideways, and an exact mirror reference.

Temporal accumulation (``evaluate(..., accumulate=AccumulateSettings(...))``, the CLI's
``--accumulate``): every method's output is also run through :mod:`harness.suites.accumulate`
(reprojection into the previous camera, disocclusion rejection, neighbourhood-clamped history, blend),
and the same temporal and per-frame errors are measured on the accumulated sequence. A method whose
settings have an integer ``seed`` (SSSR) is run a second time with ``seed = base + frame index``
(mod 2^32): with one seed every frame its noise is frozen on screen and accumulation has nothing to
average. Its "without" series is that per-frame-seed run before accumulation, so with and without
differ only by the accumulation; the method's own series (fixed seed) stays as before. For a
deterministic method "without" is its own series.

Outputs: :func:`evaluate` -> the temporal document (strict JSON values);
:func:`harness.report.temporal.write_temporal_report` writes it as ``temporal.json`` with
``temporal.svg`` and a self-contained ``temporal.html``.
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

import scenes
from harness.errors import HarnessError
from harness.frames import cache as R
from harness.frames.poses import posed_scene
from harness.io.jsonable import jsonable
from harness.scoring import metrics
from harness.scoring.compare import settings_dict
from harness.scoring.display import display
from harness.suites import accumulate as acc_mod

log = logging.getLogger(__name__)

__all__ = [
    "PathFrame",
    "orbit_matrices",
    "mitsuba_path",
    "synthetic_path",
    "temporal_error",
    "evaluate",
    "series_rows",
    "SEEDED_SUFFIX",
    "ACCUMULATED_SUFFIX",
    "DEFAULT_FRAMES",
    "DEFAULT_STEP_DEG",
]

DEFAULT_FRAMES = 8
#: Degrees of orbit per frame (about the vertical axis through the pivot).
DEFAULT_STEP_DEG = 1.5


@dataclasses.dataclass
class PathFrame:
    """One frame of a camera path: the Frame, its reference reflection (and optional second-seed
    reference and oracle), and where the camera was."""

    index: int
    frame: Any
    reference: np.ndarray
    reference_seed2: np.ndarray | None = None
    oracle: np.ndarray | None = None
    pose: dict = dataclasses.field(default_factory=dict)


# -- camera paths ---------------------------------------------------------------------------------


def _rot_y(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def orbit_matrices(camera_to_world, pivot, n: int, step_deg: float) -> list[np.ndarray]:
    """``n`` camera-to-world matrices: the first is ``camera_to_world``, frame k is turned by
    ``k * step_deg`` degrees about the world's vertical (+y) axis through ``pivot``."""
    M0 = np.asarray(camera_to_world, dtype=np.float64).reshape(4, 4)
    p = np.asarray(pivot, dtype=np.float64).reshape(3)
    to, back = np.eye(4), np.eye(4)
    to[:3, 3], back[:3, 3] = p, -p
    return [M0.copy() if k == 0 else to @ _rot_y(k * step_deg) @ back @ M0 for k in range(n)]


def _camera_to_world(scene, width, height, roughness) -> np.ndarray:
    d = scene.mitsuba_dict(width, height, roughness)
    try:
        return np.asarray(d["sensor"]["to_world"].matrix, dtype=np.float64).reshape(4, 4)
    except (KeyError, AttributeError) as e:
        raise HarnessError(f"scene {scene.name!r}: cannot read the sensor's to_world ({e})") from None


def mitsuba_path(
    scene_name: str,
    width: int,
    height: int,
    roughness: float,
    *,
    frames: int = DEFAULT_FRAMES,
    step_deg: float = DEFAULT_STEP_DEG,
    spp: int | None = None,
    cache_dir=None,
    force: bool = False,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[PathFrame], dict]:
    """Render (or reuse) the references of a built-in scene along an orbit.

    Frame 0 is the scene's own camera (so it shares the cache with `compare` and `check` at the
    same resolution and spp); the pivot is the point the centre pixel of frame 0 sees. Returns
    (frames, path description).
    """
    base = scenes.get_scene(scene_name)
    kw = {"force": force, "cache_dir": cache_dir, "progress": False}
    if spp is not None:
        kw["spp"] = int(spp)
    M0 = _camera_to_world(base, width, height, roughness)
    if progress:
        progress(f"{scene_name} frame 0")
    f0, r0 = R.get_references(base, width, height, roughness, **kw)
    z = float(f0.depth[height // 2, width // 2])
    if not math.isfinite(z):
        finite = f0.depth[np.isfinite(f0.depth)]
        z = float(np.median(finite)) if finite.size else 5.0
    pivot = M0[:3, 3] + M0[:3, 2] * z
    mats = orbit_matrices(M0, pivot, frames, step_deg)
    out = [PathFrame(0, f0, r0.reflection, r0.reflection_seed2, r0.oracle, _pose(mats[0], r0))]
    for k in range(1, frames):
        if progress:
            progress(f"{scene_name} frame {k}")
        sc = posed_scene(base, mats[k], f"orbit{step_deg:g}deg-{k}")
        f, r = R.get_references(sc, width, height, roughness, **kw)
        out.append(PathFrame(k, f, r.reflection, r.reflection_seed2, r.oracle, _pose(mats[k], r)))
    desc = {
        "kind": "orbit",
        "scene": scene_name,
        "step_deg": step_deg,
        "pivot": pivot.tolist(),
        "pivot_distance": z,
        "axis": [0.0, 1.0, 0.0],
        "source": "mitsuba",
    }
    return out, desc


def _pose(M, refs=None) -> dict:
    M = np.asarray(M)
    d = {"camera_to_world": M.tolist(), "origin": M[:3, 3].tolist(), "forward": M[:3, 2].tolist()}
    meta = getattr(refs, "meta", None) or {}
    if meta:
        d.update({"cache_path": meta.get("cache_path"), "cache_hit": meta.get("cache_hit"), "spp": meta.get("spp")})
    return d


def mirror_reference(scene, frame) -> np.ndarray:
    """Exact mirror reflection of an analytic scene (roughness 0): albedo x the radiance of the
    first surface each pixel's mirror ray hits, on screen or not (0 where it hits nothing)."""
    H, W = frame.shape
    Mv2w = scene.view_to_world
    p = frame.view_positions().reshape(-1, 3)
    n = frame.normal.reshape(-1, 3).astype(np.float64)
    geo = frame.reflective.reshape(-1)
    p = np.where(geo[:, None], p, 0.0)
    v = p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-30)
    r = v - 2.0 * (v * n).sum(1, keepdims=True) * n
    o_w = p @ Mv2w[:3, :3].T + Mv2w[:3, 3]
    d_w = r @ Mv2w[:3, :3].T
    t, idx = scene.cast(o_w, d_w)
    rad = np.zeros((H * W, 3))
    for k, rect in enumerate(scene.rects):
        m = geo & (idx == k)
        if m.any():
            rad[m] = rect.radiance(o_w[m] + d_w[m] * t[m, None])
    return (frame.specular_albedo.reshape(-1, 3) * rad).reshape(H, W, 3).astype(np.float32)


def synthetic_path(
    width: int = 160, height: int = 90, *, frames: int = DEFAULT_FRAMES, step: float = 0.1, roughness: float = 0.0
) -> tuple[list[PathFrame], dict]:
    """Mitsuba-free path: the analytic mirror floor before a patterned wall
    (:func:`harness.frames.synthetic.floor_and_wall`), the camera sliding sideways by ``step`` units per
    frame (0: a static camera). The reference is the exact mirror reflection (on screen or not),
    so a screen-space method's error includes what it cannot see."""
    from harness.frames import synthetic  # deferred: start-up time of the CLI

    out = []
    for k in range(frames):
        x = k * step
        sc = synthetic.floor_and_wall(width, height, roughness=roughness, eye=(x, 1.0, 0.0), target=(x, 0.6, 4.0))
        f = sc.frame()
        out.append(
            PathFrame(
                k,
                f,
                mirror_reference(sc, f),
                None,
                None,
                {"eye": [x, 1.0, 0.0], "world_to_view": f.camera.world_to_view.tolist()},
            )
        )
    return out, {"kind": "truck", "scene": "synthetic floor_and_wall", "step": step, "source": "synthetic"}


# -- metrics ----------------------------------------------------------------------------------------


def temporal_error(test_prev, test_cur, ref_prev, ref_cur, mask) -> tuple[float, float, float]:
    """(mean |dI - dR|, mean |dI|, mean |dR|) on the display transform over ``mask`` (pixels and
    channels). ``mask`` is normally the pixels reflective in both frames."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return float("nan"), float("nan"), float("nan")
    D = display
    dI = D(test_cur).astype(np.float64) - D(test_prev)
    dR = D(ref_cur).astype(np.float64) - D(ref_prev)
    return (float(np.abs(dI - dR)[mask].mean()), float(np.abs(dI)[mask].mean()), float(np.abs(dR)[mask].mean()))


def _check_frames(frames: Sequence[PathFrame]) -> None:
    if len(frames) < 2:
        raise HarnessError(f"a temporal run needs at least 2 frames, got {len(frames)}")
    shape = frames[0].frame.shape
    for pf in frames:
        if pf.frame.shape != shape:
            raise HarnessError(f"frame {pf.index} is {pf.frame.shape}, frame 0 is {shape}: a path has one resolution")
        if metrics.count_nonfinite(pf.reference):
            raise HarnessError(f"frame {pf.index}: the reference has non-finite or negative pixels")
        if not pf.frame.reflective.any():
            raise HarnessError(f"frame {pf.index} has no reflective pixel; nothing to score")


def _series(images: Sequence[np.ndarray], frames: Sequence[PathFrame], *, label: str) -> dict:
    """Per-frame errors and per-transition temporal errors of a sequence of test images."""
    relmse, flip, flip_hdr, temporal, d_test, d_ref = [], [], [], [], [], []
    for k, (img, pf) in enumerate(zip(images, frames)):
        mask = pf.frame.reflective
        relmse.append(metrics.relmse(img, pf.reference, mask))
        flip.append(metrics.flip_ldr(img, pf.reference, mask))
        flip_hdr.append(metrics.flip_hdr(img, pf.reference, mask))
        if k:
            both = mask & frames[k - 1].frame.reflective
            e, a, b = temporal_error(images[k - 1], img, frames[k - 1].reference, pf.reference, both)
            temporal.append(e)
            d_test.append(a)
            d_ref.append(b)
    return {
        "per_frame": {"relmse": relmse, "flip_ldr": flip, "flip_hdr": flip_hdr},
        "temporal": {"error": temporal, "test_change": d_test, "reference_change": d_ref},
    }


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if not v.size:
        return {"mean": None, "std": None, "max": None}
    return {"mean": float(v.mean()), "std": float(v.std()), "max": float(v.max())}


def _summary(s: dict) -> dict:
    t = s["temporal"]
    out = {
        "temporal_error": _stats(t["error"]),
        "relmse": _stats(s["per_frame"]["relmse"]),
        "flip_ldr": _stats(s["per_frame"]["flip_ldr"]),
        "flip_hdr": _stats(s["per_frame"]["flip_hdr"]),
    }
    if "coverage" in s["per_frame"]:
        out["coverage"] = _stats(s["per_frame"]["coverage"])
    ref = np.nanmean(np.asarray(t["reference_change"], dtype=np.float64)) if t["reference_change"] else float("nan")
    test = np.nanmean(np.asarray(t["test_change"], dtype=np.float64)) if t["test_change"] else float("nan")
    out["change_ratio"] = float(test / ref) if ref > 0 else None
    return out


def temporal_error_map(
    tests: Sequence[np.ndarray], refs: Sequence[np.ndarray], masks: Sequence[np.ndarray]
) -> np.ndarray:
    """Per pixel, the mean over the transitions of |dI - dR| (channel mean, display transform) over
    the transitions where the pixel is reflective in both frames: where :func:`temporal_error`'s
    mean comes from. NaN where a pixel never is."""
    D = display
    acc = np.zeros(np.asarray(masks[0]).shape, np.float64)
    n = np.zeros_like(acc)
    for k in range(1, len(tests)):
        both = np.asarray(masks[k], bool) & np.asarray(masks[k - 1], bool)
        dI = D(tests[k]).astype(np.float64) - D(tests[k - 1])
        dR = D(refs[k]).astype(np.float64) - D(refs[k - 1])
        e = np.abs(dI - dR).mean(axis=-1)
        acc[both] += e[both]
        n[both] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, acc / np.maximum(n, 1), np.nan)


def _config(frames: Sequence[PathFrame], methods: Mapping, path: Mapping | None, accumulate) -> dict:
    """The document's ``config``: the path, what the temporal error and relMSE are, and the
    accumulation settings (None without accumulation)."""
    H, W = frames[0].frame.shape
    return {
        "frames": len(frames),
        "resolution": [W, H],
        "path": dict(path or {}),
        "display": metrics.metric_config()["display"],
        "methods": list(methods),
        "temporal_error": "mean over pixels reflective in frames t-1 and t, and channels, of "
        "|(D(I_t) - D(I_t-1)) - (D(R_t) - D(R_t-1))|, D = the display transform, "
        "I = specular_albedo * radiance, R = the reference reflection",
        "relmse": metrics.RELMSE_FORMULA,
        "accumulation": None
        if accumulate is None
        else {
            **accumulate.to_dict(),
            "method": "harness.suites.accumulate: each pixel's surface point (motion 'surface') or its mirror hit's "
            "mirror image (motion 'reflection', from diagnostics['hit_px']; the surface where "
            "a pixel has none) reprojected into frame t-1's camera, "
            "the accumulated history read bilinearly over the taps on the same surface (plane "
            "distance <= depth_tolerance * depth, normals within normal_cos), clamped to the "
            "current frame's 3x3 neighbourhood, out = history + blend * (current - history); "
            "out = current where no history is accepted",
            "seeds": "methods with an integer seed knob run with seed = base + frame index",
        },
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def evaluate(
    frames: Sequence[PathFrame],
    methods: Mapping[str, Any],
    *,
    path: Mapping | None = None,
    progress: Callable[[str], None] | None = None,
    extra_config: Mapping | None = None,
    images: dict | None = None,
    accumulate: acc_mod.AccumulateSettings | None = None,
) -> dict:
    """Run every method on every frame of a path and score it per frame and per transition.

    Parameters
    ----------
    frames : sequence of PathFrame
        At least 2, all at one resolution.
    methods : {name: method}
        Callable as ``method(frame, settings)`` with ``default_settings()``
        (``ssct.methods.METHODS`` values, or :class:`harness.suites.gate.PinnedMethod`).
    path : dict, optional
        Description of the camera path, stored in the config.
    accumulate : harness.suites.accumulate.AccumulateSettings, optional
        Also score every method with temporal accumulation (module docstring): each method gets
        ``"accumulation": {"seeds", "without", "with", "history_used"}``, ``without`` and ``with``
        scored like the method itself (``per_frame``, ``temporal``, ``summary``), ``seeds`` the
        per-frame seeds (None for a method without a seed knob), ``history_used`` per frame the
        fraction of reflective pixels whose history was accepted.

    Returns
    -------
    doc : dict
        ``{"config", "frames", "methods": {name: {"per_frame", "temporal", "summary",
        "settings"[, "accumulation"]}}, "oracle", "reference_floor"}``; JSON-able via
        :func:`harness.io.jsonable.jsonable`.
    """
    if accumulate is not None and not isinstance(accumulate, acc_mod.AccumulateSettings):
        raise TypeError(f"accumulate must be an AccumulateSettings, got {type(accumulate).__name__}")
    _check_frames(frames)
    t0 = time.perf_counter()
    doc: dict[str, Any] = {
        "config": _config(frames, methods, path, accumulate),
        "frames": [
            {"index": pf.index, "reflective_pixels": int(pf.frame.reflective.sum()), "pose": pf.pose} for pf in frames
        ],
        "methods": {},
        "oracle": None,
        "reference_floor": None,
    }
    if extra_config:
        doc["config"].update(extra_config)
    keep = images
    if keep is not None:  # the images, for the page's flip-book (not in the JSON)
        keep["reference"] = [pf.reference for pf in frames]
        keep["mask"] = [pf.frame.reflective for pf in frames]
        if all(pf.oracle is not None for pf in frames):
            keep["oracle"] = [pf.oracle for pf in frames]
    for name, method in methods.items():
        doc["methods"][name] = _method_series(name, method, frames, progress, keep, accumulate)
    if all(pf.oracle is not None for pf in frames):
        s = _series([pf.oracle for pf in frames], frames, label="oracle")
        s["summary"] = _summary(s)
        doc["oracle"] = s
    if all(pf.reference_seed2 is not None for pf in frames):
        s = _series([pf.reference_seed2 for pf in frames], frames, label="second-seed reference")
        s["summary"] = _summary(s)
        doc["reference_floor"] = s
    doc["config"]["wall_s"] = time.perf_counter() - t0
    return jsonable(doc)


def _method_series(name, method, frames, progress, keep, accumulate) -> dict:
    """One method along the path at its default settings: its per-frame and temporal scores, its
    summary and settings, and with ``accumulate`` the same with temporal accumulation."""
    settings = method.default_settings()
    hits = [] if accumulate is not None and accumulate.motion == "reflection" else None
    rads, coverage = _run_path(name, method, frames, [settings] * len(frames), progress, hits=hits)
    images = [pf.frame.specular_albedo * r for r, pf in zip(rads, frames)]
    s = _series(images, frames, label=name)
    if keep is not None:
        keep[name] = images
    s["per_frame"]["coverage"] = coverage
    s["settings"] = settings_dict(settings)
    s["summary"] = _summary(s)
    if accumulate is not None:
        s["accumulation"] = _accumulation(
            name, method, settings, frames, rads, images, accumulate, progress, keep, hits
        )
    return s


def _seed_knob(settings) -> bool:
    """Whether `settings` (a dataclass) has an integer ``seed``: a stochastic method."""
    v = getattr(settings, "seed", None)
    return dataclasses.is_dataclass(settings) and isinstance(v, int) and not isinstance(v, bool)


def _run_path(name, method, frames, settings_list, progress, tag="", hits=None) -> tuple[list[np.ndarray], list[float]]:
    """The method's radiance and mean coverage on every frame, one settings object per frame;
    `hits` (a list) collects each frame's ``diagnostics['hit_px']`` (all NaN where it has none)."""
    rads, coverage = [], []
    for pf, settings in zip(frames, settings_list):
        if progress:
            progress(f"{name}{tag} frame {pf.index}")
        try:
            refl = method(pf.frame, settings)
        except HarnessError:
            raise
        except Exception as e:
            raise HarnessError(f"{name} failed on frame {pf.index}: {type(e).__name__}: {e}") from e
        rad = np.asarray(refl.radiance, dtype=np.float32)
        bad = metrics.count_nonfinite(rad)
        if bad:
            raise HarnessError(f"{name} on frame {pf.index}: {bad} radiance pixels are NaN, Inf or negative")
        rads.append(rad)
        if hits is not None:
            hp = (refl.diagnostics or {}).get("hit_px")
            H, W = pf.frame.shape
            ok = hp is not None and np.shape(hp) == (H, W, 2)
            hits.append(np.asarray(hp, np.float64) if ok else np.full((H, W, 2), np.nan))
        coverage.append(float(np.asarray(refl.coverage, np.float64)[pf.frame.reflective].mean()))
    return rads, coverage


def _accumulation(name, method, settings, frames, rads, images, st, progress, keep, hits=None) -> dict:
    """The method's series without and with temporal accumulation (module docstring)."""
    seeds, coverage = None, None
    if _seed_knob(settings):
        seeds = [(settings.seed + k) % 2**32 for k in range(len(frames))]
        hits = None if hits is None else []
        rads, coverage = _run_path(
            name,
            method,
            frames,
            [dataclasses.replace(settings, seed=v) for v in seeds],
            progress,
            tag=" (seed per frame)",
            hits=hits,
        )
        images = [pf.frame.specular_albedo * r for r, pf in zip(rads, frames)]
    acc, used = acc_mod.accumulate(
        rads, [pf.frame for pf in frames], st, masks=[pf.frame.reflective for pf in frames], hits=hits
    )
    acc_images = [pf.frame.specular_albedo * a for a, pf in zip(acc, frames)]
    out = {"seeds": seeds, "history_used": used}
    for key, imgs in (("without", images), ("with", acc_images)):
        s = _series(imgs, frames, label=f"{name} {key} accumulation")
        if key == "without" and coverage is not None:
            s["per_frame"]["coverage"] = coverage
        s["summary"] = _summary(s)
        s["summary"]["history_used"] = _stats(used[1:]) if key == "with" else None
        out[key] = s
    if keep is not None:
        if seeds is not None:
            keep[f"{name}:seeded"] = images
        keep[f"{name}:accumulated"] = acc_images
    return out


# -- the document's series --------------------------------------------------------------------------

#: The name suffixes of a method's per-frame-seed and accumulated series (:func:`series_rows`).
SEEDED_SUFFIX = ", seed per frame"
ACCUMULATED_SUFFIX = " + accumulation"


def series_rows(doc: dict) -> list[tuple[str, dict, str]]:
    """(name, series, line style) of every row of the tables and plots of a temporal document
    (:func:`evaluate`): the methods, each followed by its per-frame-seed and accumulated series
    when the run accumulated, the oracle and the reference noise."""
    rows = []
    for n, s in doc["methods"].items():
        rows.append((n, s, "-"))
        a = s.get("accumulation")
        if a:
            if a.get("seeds") is not None:
                rows.append((n + SEEDED_SUFFIX, a["without"], "-."))
            rows.append((n + ACCUMULATED_SUFFIX, a["with"], "--"))
    if doc.get("oracle"):
        rows.append(("oracle", doc["oracle"], "--"))
    if doc.get("reference_floor"):
        rows.append(("reference noise", doc["reference_floor"], ":"))
    return rows
