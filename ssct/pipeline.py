"""The methods as compositions of passes, each timed.

A method computes only what the frame needs:

* no reflective pixel: nothing runs;
* no glossy pixel (roughness 0 everywhere): no pre-convolution, no
  pre-integration, and the cone tracer reads each hit pixel once;
* no camera-facing ray: SSCT's fallback never launches.

Pass names (keys of ``Reflection.timings_ms``): ``hiz``, ``pre_integration``,
``pre_convolution``, ``ray_setup``, ``hiz_trace``, ``fallback_march``,
``cone_trace`` (HZCT, SSCT); ``ray_setup``, ``linear_march``,
``trace_buffer_blur``, ``composite`` (SSLR).
"""
from __future__ import annotations

import dataclasses
import math

import drjit as dr
import numpy as np

from . import backend, cone, preconvolve, pyramid, raysetup, sslr, trace_hiz, trace_linear, validate
from .buffers import GBuffer
from .frame import Frame, Reflection
from .timing import PassTimer

#: Path codes in ``diagnostics['path']``.
PATH_NONE, PATH_HIZ, PATH_FALLBACK, PATH_LINEAR, PATH_FACING_DROPPED, PATH_DEGENERATE = 0, 1, 2, 3, 4, 5


def _lanes(frame: Frame):
    T = backend.types()
    idx = np.flatnonzero(frame.reflective.ravel()).astype(np.uint32)
    return idx, T.UInt32(idx)


def _empty(frame: Frame, timer: PassTimer, name: str) -> Reflection:
    H, W = frame.shape
    return Reflection(np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.float32), {},
                      {"passes": [], "path": np.zeros((H, W), np.int8),
                       "iterations": np.zeros((H, W), np.uint32), "method": name, "rays": 0})


def _scatter(frame: Frame, idx_np, values, channels=1, dtype=np.float32):
    H, W = frame.shape
    out = np.zeros((H * W, channels), dtype)
    if channels == 1:
        out[idx_np, 0] = np.asarray(values.numpy(), dtype=dtype)
        return out.reshape(H, W)
    for k, v in enumerate(values):
        out[idx_np, k] = np.asarray(v.numpy(), dtype=dtype)
    return out.reshape(H, W, channels)


def _finish(frame, timer, idx_np, radiance, coverage, diag) -> Reflection:
    diag["passes"] = list(timer.ran)
    diag["compile_ms"] = dict(timer.compile_ms)
    diag["wall_ms"] = dict(timer.wall_ms)
    diag["kernels"] = dict(timer.kernels)
    return Reflection(_scatter(frame, idx_np, radiance, 3), _scatter(frame, idx_np, coverage),
                      dict(timer.exec_ms), diag)


def _eval_rays(rays):
    dr.eval(*[getattr(rays, f.name) for f in dataclasses.fields(rays)])


def fallback_march(gb, rays, lanes, settings, found, t, iterations=None, path=None) -> None:
    """March the rays of `lanes` (UInt32 lane indices) with the fallback schedule of
    `settings` (``fallback_first_step`` in ``fallback_step_unit``, ``fallback_growth``,
    ``fallback_steps``, ``fallback_refine_steps``, ``thickness``; 3 border tries) and
    scatter the results into `found`, `t`, and `iterations` and `path` (PATH_FALLBACK)
    where given. SSCT's fallback and SSSR's march share it."""
    T = backend.types()
    sub = raysetup.take(rays, lanes)
    unit = getattr(settings, "fallback_step_unit", "px")
    first = settings.fallback_first_step
    if unit == "uv":
        # Hermanns: the first step in uv units, converted to pixels along each ray
        uv_per_px = sub.uv_per_px(gb.width, gb.height)
        first = dr.select(uv_per_px > 0, first / uv_per_px, 1.0)
    first_px = settings.fallback_first_step * (1.0 if unit == "px" else min(gb.width, gb.height))
    steps = march_steps(settings.fallback_steps, first_px, settings.fallback_growth, gb.width, gb.height)
    f_found, f_t, f_steps = trace_linear.march(
        gb, sub, first_step=first, growth=settings.fallback_growth, max_steps=steps, edge_tries=3,
        refine_steps=settings.fallback_refine_steps, thickness=settings.thickness)
    dr.scatter(found, f_found, lanes)
    dr.scatter(t, f_t, lanes)
    if iterations is not None:
        dr.scatter(iterations, f_steps, lanes)
    if path is not None:
        dr.scatter(path, T.UInt32(PATH_FALLBACK), lanes)


def retry_lanes(gb, rays, facing, found, t, iterations, settings, f, mode: str):
    """Rays away from the camera whose traversal result the fallback march may
    improve on (``SSCTSettings.fallback_retry``), as a Bool mask:

    * 'rejected': the traversal's hit is one validation rejects (a ray leaving its
      surface at a low elevation descends onto that surface's own pixels);
    * 'unfinished': those, and the rays that ran out of ``settings.max_iterations``;
    * 'missed': those, and every traversal miss;
    * 'none': no ray."""
    T = backend.types()
    away = ~facing & ~rays.degenerate
    if mode == "none":
        return T.Bool(False) & away
    retry = away & found & ~validate.validate(gb, rays, found, t, settings, f).valid
    if mode == "unfinished":
        retry |= away & ~found & (iterations >= settings.max_iterations)
    elif mode == "missed":
        retry |= away & ~found
    return retry


def run_cone_method(frame: Frame, settings, fallback: bool) -> Reflection:
    """HZCT (fallback=False) or SSCT (fallback=True) on one frame.

    Parameters
    ----------
    frame : Frame
    settings : HZCTSettings or SSCTSettings
    fallback : bool
        Trace camera-facing rays with the linear fallback (SSCT) instead of
        fading them out (HZCT).
    """
    T = backend.types()
    name = "ssct" if fallback else "hzct"
    timer = PassTimer()
    idx_np, idx = _lanes(frame)
    if idx_np.size == 0:
        return _empty(frame, timer, name)
    alpha_np = frame.roughness.ravel()[idx_np]
    glossy = bool((alpha_np > 0).any())
    gb = GBuffer.from_frame(frame)
    cam = gb.camera_constants(frame)
    alpha = T.Float(alpha_np.astype(np.float32))

    # ---- hierarchies: only what this frame needs ------------------------------
    with timer.section("hiz"):
        pyr = pyramid.build_hiz(gb.depth, gb.width, gb.height, gb.q_lo if settings.thick_traversal else None)
    if glossy and settings.visibility:
        with timer.section("pre_integration"):
            pyramid.build_visibility(pyr, settings.visibility_model, gb, frame.camera.far)
    if glossy:
        with timer.section("pre_convolution"):
            chain = preconvolve.build({"r": gb.color[0] * gb.geometry, "g": gb.color[1] * gb.geometry,
                                       "b": gb.color[2] * gb.geometry, "m": gb.geometry},
                                      gb.width, gb.height)
    else:
        chain = preconvolve.single_level({"r": gb.color[0], "g": gb.color[1], "b": gb.color[2],
                                          "m": gb.geometry}, gb.width, gb.height)

    # ---- rays ------------------------------------------------------------------
    with timer.section("ray_setup"):
        rays = raysetup.setup(gb, idx, cam)
        _eval_rays(rays)
    if fallback:
        # screen-space depth step below epsilon (relative inverse-depth change per pixel)
        facing = ~rays.degenerate & (rays.dq >= -settings.fallback_epsilon * rays.q0)
    else:
        facing = ~rays.degenerate & (rays.dq >= 0)
    with timer.section("hiz_trace"):
        traced = raysetup.Rays(**{f.name: getattr(rays, f.name) for f in dataclasses.fields(rays)})
        traced.dq = dr.select(facing, 0.0, rays.dq)          # facing lanes are not traversed
        found, t, iterations = trace_hiz.trace(pyr, traced, settings.max_iterations,
                                               settings.thickness if settings.thick_traversal else None)
        if settings.end_hit:
            found, t = trace_linear.end_of_ray_hit(gb, traced, found, t)
        # SSCT: the rays whose traversal result the fallback marches again
        retry = retry_lanes(gb, rays, facing, found, t, iterations, settings, cam["f"],
                            settings.fallback_retry) if fallback else None
        dr.eval(found, t, iterations, *([retry] if fallback else []))

    n_facing = int(dr.count(facing)[0]) if dr.width(facing) else 0
    n_retry = int(dr.count(retry)[0]) if fallback and dr.width(retry) else 0
    path = dr.select(rays.degenerate, PATH_DEGENERATE, dr.select(facing, PATH_FACING_DROPPED, PATH_HIZ))
    path = T.UInt32(path)
    if fallback and n_facing + n_retry > 0:
        with timer.section("fallback_march"):
            fallback_march(gb, rays, dr.compress(facing | retry), settings, found, t, iterations, path)
            dr.eval(found, t, iterations, path)

    # ---- hit validation + cone tracing ------------------------------------------
    with timer.section("cone_trace"):
        hit = validate.validate(gb, rays, found, t, settings, cam["f"])
        radiance, coverage, circles = cone.trace(chain, pyr, rays, hit, alpha, settings, gb, cam["f"])
        weight = hit.weight
        if not fallback:
            # the book's fade of rays towards the camera: saturate(k * r_z)
            weight = weight * dr.clip(settings.facing_fade * rays.r_z, 0.0, 1.0)
        radiance = [c * weight for c in radiance]
        coverage = coverage * weight
        dr.eval(*radiance, coverage, circles)

    diag = {"method": name, "rays": int(idx_np.size), "camera_facing_rays": n_facing,
            "fallback_rays": n_facing + n_retry if fallback else 0, "retried_rays": n_retry,
            "hits": int(dr.count(hit.valid)[0]),
            "path": _scatter(frame, idx_np, path, dtype=np.int8),
            "iterations": _scatter(frame, idx_np, iterations, dtype=np.uint32),
            "circles": _scatter(frame, idx_np, circles, dtype=np.uint32),
            "hit_px": _scatter(frame, idx_np, [dr.select(hit.valid, hit.x, np.nan),
                                               dr.select(hit.valid, hit.y, np.nan)], 2)}
    return _finish(frame, timer, idx_np, radiance, coverage, diag)


def march_steps(max_steps: int, first_step_px: float, growth: float, width: int, height: int) -> int:
    """A linear march's step budget: ``max_steps``, or (0) as many steps as reach
    across the screen's diagonal D from a first step s growing by g per step:
    ``ceil(D / s)`` for g = 1, ``ceil(log(1 + D (g - 1) / s) / log g)`` otherwise,
    so that the reach scales with the resolution."""
    if max_steps > 0:
        return max_steps
    diag = math.hypot(width, height)
    if growth == 1.0:
        return max(1, math.ceil(diag / first_step_px))
    return max(1, math.ceil(math.log1p(diag * (growth - 1.0) / first_step_px) / math.log(growth)))


def run_sslr(frame: Frame, settings) -> Reflection:
    """SSLR on one frame: linear march + binary refinement, then the blurred
    trace buffer for glossy pixels (see ``ssct.sslr``)."""
    T = backend.types()
    timer = PassTimer()
    idx_np, idx = _lanes(frame)
    if idx_np.size == 0:
        return _empty(frame, timer, "sslr")
    alpha_np = frame.roughness.ravel()[idx_np]
    glossy = bool((alpha_np > 0).any())
    gb = GBuffer.from_frame(frame)
    cam = gb.camera_constants(frame)

    with timer.section("ray_setup"):
        rays = raysetup.setup(gb, idx, cam)
        _eval_rays(rays)
    alpha = T.Float(alpha_np.astype(np.float32))
    uv_per_px = rays.uv_per_px(gb.width, gb.height)
    if settings.stride_mode == "uv_roughness":
        # Hermanns: stride lerp(0.001, 0.1, alpha) in uv units, converted to pixels along the ray
        stride = dr.select(uv_per_px > 0, (0.001 + 0.099 * alpha) / uv_per_px, 1.0)
    else:
        stride = settings.stride_px
    with timer.section("linear_march"):
        found, t, steps = trace_linear.march(
            gb, rays, first_step=stride, growth=1.0, max_steps=march_steps(
                settings.max_steps, settings.stride_px if settings.stride_mode == "px" else 0.001 * min(gb.width, gb.height),
                1.0, gb.width, gb.height), edge_tries=0,
            refine_steps=settings.refine_steps, thickness=settings.thickness)
        if settings.end_hit:
            found, t = trace_linear.end_of_ray_hit(gb, rays, found, t)
        hit = validate.validate(gb, rays, found, t, settings, cam["f"])
        # the trace buffer: colour at the hit pixel and the hit mask
        col = [dr.gather(T.Float, c, hit.pixel, hit.valid) for c in gb.color]
        dr.eval(hit.weight, hit.distance, hit.valid, *col, steps)

    if glossy:
        with timer.section("trace_buffer_blur"):
            npx = gb.width * gb.height
            m = dr.zeros(T.Float, npx)
            dr.scatter(m, hit.weight, idx)
            planes = {"m": m, "t": dr.zeros(T.Float, npx), "dm": dr.zeros(T.Float, npx)}
            dr.scatter(planes["t"], T.Float(1.0), idx)
            dr.scatter(planes["dm"], hit.distance * hit.weight, idx)
            for k, c in zip(("rm", "gm", "bm"), col):
                planes[k] = dr.zeros(T.Float, npx)
                dr.scatter(planes[k], c * hit.weight, idx)
            chain = preconvolve.build(planes, gb.width, gb.height)
        with timer.section("composite"):
            radiance, coverage = sslr.composite(chain, idx, alpha, hit.distance, hit.valid, settings,
                                                hit.distance * uv_per_px)
            dr.eval(*radiance, coverage)
    else:
        radiance = [c * hit.weight for c in col]
        coverage = hit.weight
    path = T.UInt32(dr.select(rays.degenerate, PATH_DEGENERATE, PATH_LINEAR))
    diag = {"method": "sslr", "rays": int(idx_np.size),
            "camera_facing_rays": int(dr.count(~rays.degenerate & (rays.dq >= 0))[0]),
            "hits": int(dr.count(hit.valid)[0]),
            "path": _scatter(frame, idx_np, path, dtype=np.int8),
            "iterations": _scatter(frame, idx_np, steps, dtype=np.uint32),
            "hit_px": _scatter(frame, idx_np, [dr.select(hit.valid, hit.x, np.nan),
                                               dr.select(hit.valid, hit.y, np.nan)], 2)}
    return _finish(frame, timer, idx_np, radiance, coverage, diag)
