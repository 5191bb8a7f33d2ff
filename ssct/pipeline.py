"""The methods as compositions of passes, each timed.

A method computes only what the frame needs:

* no reflective pixel: nothing runs;
* no glossy pixel (roughness 0 everywhere): no pre-convolution, no
  pre-integration, and the cone tracer reads each hit pixel once (``cone.mirror``);
* no camera-facing ray: SSCT's fallback never launches;
* SSCT's hits are validated once, by the trace (``trace.TraceResult.hit``), not again by
  the cone pass.

Pass names (keys of ``Reflection.timings_ms``): ``hiz``, ``pre_integration``,
``pre_convolution``, ``ray_setup``, ``hiz_trace``, ``fallback_march``,
``cone_trace`` (HZCT, SSCT); ``ray_setup``, ``linear_march``,
``trace_buffer_blur``, ``composite`` (SSLR).
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from . import backend, cone, preconvolve, pyramid, raysetup, sslr, trace, trace_linear, validate
from .buffers import color_fetch
from .frame import Frame, Reflection
from .framecache import gbuffer, lane_alpha, lanes
from .output import empty, finish
from .timing import PassTimer
from .trace import (  # noqa: F401  (the path codes, read by harness.report and harness.bench)
    PATH_DEGENERATE,
    PATH_FACING_DROPPED,
    PATH_FALLBACK,
    PATH_HIZ,
    PATH_LINEAR,
    PATH_NONE,
)
from .work import Work, add_counts, lane_arrays, lane_count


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
    name = "ssct" if fallback else "hzct"
    timer = PassTimer()
    idx_np, idx = lanes(frame)
    if idx_np.size == 0:
        return empty(frame, timer, name)
    alpha_np, alpha = lane_alpha(frame)
    glossy = bool((alpha_np > 0).any())
    gb = gbuffer(frame)
    cam = gb.camera_constants(frame)

    # ---- hierarchies: only what this frame needs ------------------------------
    work = Work()
    with timer.section("hiz"):
        pyr = trace.build_pyramid(gb, settings, fallback=fallback, work=work)
    if glossy and settings.visibility:
        with timer.section("pre_integration"):
            pyr.data["visibility"] = pyramid.visibility(pyr, settings.visibility_model, gb, frame.camera.far)
        for key, n in pyramid.visibility_fetches(gb.width, gb.height, settings.visibility_model).items():
            work.add("pre_integration", key, n)
    if glossy:
        work.add("pre_convolution", "fetches_color", preconvolve.build_fetches(gb.width, gb.height, 4))
        with timer.section("pre_convolution"):
            chain = preconvolve.build(
                {
                    "r": gb.color[0] * gb.geometry,
                    "g": gb.color[1] * gb.geometry,
                    "b": gb.color[2] * gb.geometry,
                    "m": gb.geometry,
                },
                gb.width,
                gb.height,
            )
    else:
        chain = preconvolve.packed_level(gb.color_target, ("r", "g", "b", "m"), gb.width, gb.height)

    # ---- rays ------------------------------------------------------------------
    with timer.section("ray_setup"):
        rays = raysetup.setup(gb, idx, cam)
        raysetup.eval_rays(rays)
    work.add_all("ray_setup", setup_counts(int(idx_np.size)))
    tr = trace.hybrid_trace(
        gb,
        pyr,
        rays,
        settings,
        cam["f"],
        epsilon=settings.fallback_epsilon if fallback else None,
        fallback=fallback,
        timer=timer,
        work=work,
    )
    iterations, path = tr.iterations, tr.path
    n_facing, n_retry = tr.n_facing, tr.n_retry

    # ---- hit validation + cone tracing ------------------------------------------
    with timer.section("cone_trace"):
        radiance, coverage, circles, counts, hit = cone_pass(
            tr, gb, rays, settings, cam["f"], chain, pyr, alpha, glossy, fallback
        )
    work.add_all("cone_trace", counts)

    diag = {
        "method": name,
        "rays": int(idx_np.size),
        "camera_facing_rays": n_facing,
        "fallback_rays": n_facing + n_retry if fallback else 0,
        "retried_rays": n_retry,
        "unfinished": tr.unfinished if fallback else {"hiz_trace": tr.unfinished["hiz_trace"]},
        "hits": int(dr.count(hit.valid)[0]),
        **work.diagnostics(),
    }
    maps = {
        "path": (path, np.int8),
        "iterations": (iterations, np.uint32),
        "circles": (circles, np.uint32),
        "hit_px": (hit_pixels(hit), np.float32),
    }
    return finish(frame, timer, idx, radiance, coverage, diag, maps)


@backend.frozen
def cone_pass(tr, gb, rays, settings, f, chain, pyr, alpha, glossy: bool, fallback: bool):
    """The ``cone_trace`` pass: the hits validated (once) and cone-traced, weighted by their
    fades. Frozen (``ssct.backend.frozen``): a call with the same settings, frame size and lane
    count replays its kernels without tracing them again.

    Returns (radiance: 3 Floats, coverage, circles, counts {counter: [parts]}, hit)."""
    counts = {}
    hit = tr.validated(gb, rays, settings, f, counts)
    if glossy:
        radiance, coverage, circles = cone.trace(chain, pyr, rays, hit, alpha, settings, gb, f, counts)
    else:
        radiance, coverage, circles = cone.mirror(chain, hit, settings, counts)
    weight = hit.weight
    if not fallback:
        # the book's fade of rays towards the camera: saturate(k * r_z)
        weight = weight * dr.clip(settings.facing_fade * rays.r_z, 0.0, 1.0)
    radiance = [c * weight for c in radiance]
    coverage = coverage * weight
    dr.eval(*radiance, coverage, circles, *lane_arrays(counts))
    return radiance, coverage, circles, counts, hit


@backend.frozen
def sslr_march(gb, rays, settings, stride, growth, max_steps: int, f):
    """SSLR's ``linear_march`` pass: the march, its end-of-ray hit, the hit validated and its
    colour fetched into the trace buffer (frozen: ``ssct.backend.frozen``).

    Returns (hit, colour: 3 Floats, steps, counts {counter: [parts]})."""
    found, t, steps, halvings = trace_linear.march(
        gb,
        rays,
        first_step=stride,
        growth=growth,
        max_steps=max_steps,
        edge_tries=0,
        refine_steps=settings.refine_steps,
        thickness=settings.thickness,
    )
    counts = trace_linear.march_counts(steps, halvings)
    if settings.end_hit:
        found, t = trace_linear.end_of_ray_hit(gb, rays, found, t, counts)
    hit = validate.validate(gb, rays, found, t, settings, f, counts)
    # the trace buffer: colour at the hit pixel and the hit mask
    texel = color_fetch(gb, hit.pixel, hit.valid)  # the colour target, one fetch
    col = [texel.x, texel.y, texel.z]
    add_counts(counts, "fetches_color", lane_count(hit.valid))
    dr.eval(hit.weight, hit.distance, hit.valid, *col, steps, *lane_arrays(counts))
    return hit, col, steps, counts


@backend.frozen
def sslr_composite(chain, idx, alpha, hit, settings, uv_per_px):
    """SSLR's ``composite`` pass: the blurred trace buffer read over each glossy pixel's
    footprint (``ssct.sslr.composite``; frozen: ``ssct.backend.frozen``).

    Returns (radiance: 3 Floats, coverage, counts {counter: [parts]})."""
    counts = {}
    radiance, coverage = sslr.composite(
        chain, idx, alpha, hit.distance, hit.valid, settings, hit.distance * uv_per_px, counts
    )
    dr.eval(*radiance, coverage, *lane_arrays(counts))
    return radiance, coverage, counts


def hit_pixels(hit) -> list:
    """A ray's hit position in pixels (x, y), NaN for a ray without a valid hit."""
    return [dr.select(hit.valid, hit.x, np.nan), dr.select(hit.valid, hit.y, np.nan)]


def setup_counts(n_rays: int) -> dict:
    """The work of ``raysetup.setup`` for `n_rays` rays: each reads its pixel's depth and its
    normal-depth texel."""
    return {"rays": [n_rays], "fetches_depth": [n_rays], "fetches_normal": [n_rays]}


def run_sslr(frame: Frame, settings) -> Reflection:
    """SSLR on one frame: linear march + binary refinement, then the blurred
    trace buffer for glossy pixels (see ``ssct.sslr``)."""
    T = backend.types()
    timer = PassTimer()
    idx_np, idx = lanes(frame)
    if idx_np.size == 0:
        return empty(frame, timer, "sslr")
    alpha_np, alpha = lane_alpha(frame)
    glossy = bool((alpha_np > 0).any())
    gb = gbuffer(frame)
    cam = gb.camera_constants(frame)

    work = Work()
    with timer.section("ray_setup"):
        rays = raysetup.setup(gb, idx, cam)
        raysetup.eval_rays(rays)
    work.add_all("ray_setup", setup_counts(int(idx_np.size)))
    uv_per_px = rays.uv_per_px(gb.width, gb.height)
    growth = 1.0
    if settings.stride_mode == "uv_roughness":
        # Hermanns: stride lerp(0.001, 0.1, alpha) in uv units, converted to pixels along the ray
        stride = dr.select(uv_per_px > 0, (0.001 + 0.099 * alpha) / uv_per_px, 1.0)
    elif settings.stride_mode == "extent":
        # extent_steps samples cover the ray's screen extent [0, t_end]: a step count that does
        # not grow with the resolution (the binary refinement then finds the crossing); a glossy
        # pixel starts from glossy_first_stride of those and its steps grow (sslr.glossy_march)
        first, growth = sslr.glossy_march(alpha, settings) if glossy else (1.0, 1.0)
        stride = dr.maximum(rays.t_end * (first / settings.extent_steps), settings.stride_px)
    else:
        stride = settings.stride_px
    if settings.stride_mode == "extent":
        max_steps = settings.extent_steps + 1  # and the last, partial step onto the ray's end
    else:
        max_steps = trace_linear.march_steps(
            settings.max_steps,
            settings.stride_px if settings.stride_mode == "px" else 0.001 * min(gb.width, gb.height),
            1.0,
            gb.width,
            gb.height,
        )
    with timer.section("linear_march"):
        hit, col, steps, counts = sslr_march(gb, rays, settings, stride, growth, max_steps, cam["f"])
    work.add_all("linear_march", counts)

    if glossy:
        with timer.section("trace_buffer_blur"):
            npx = gb.width * gb.height
            m = dr.zeros(T.Float, npx)
            dr.scatter(m, hit.weight, idx)
            planes = {}
            for k, c in zip(("rm", "gm", "bm"), col):
                planes[k] = dr.zeros(T.Float, npx)
                dr.scatter(planes[k], c * hit.weight, idx)
            planes.update(t=dr.zeros(T.Float, npx), m=m, dm=dr.zeros(T.Float, npx))
            dr.scatter(planes["t"], T.Float(1.0), idx)
            dr.scatter(planes["dm"], hit.distance * hit.weight, idx)
            # the chain packs its channels in this order, 4 to a packet (preconvolve.PACKET), so
            # that each lookup of the composite reads as few packets as it can
            chain = preconvolve.build({k: planes[k] for k in sslr.trace_buffer_order(settings)}, gb.width, gb.height)
        work.add("trace_buffer_blur", "fetches_color", preconvolve.build_fetches(gb.width, gb.height, len(planes)))
        with timer.section("composite"):
            radiance, coverage, counts = sslr_composite(chain, idx, alpha, hit, settings, uv_per_px)
        work.add_all("composite", counts)
    else:
        radiance = [c * hit.weight for c in col]
        coverage = hit.weight
    path = T.UInt32(dr.select(rays.degenerate, PATH_DEGENERATE, PATH_LINEAR))
    diag = {
        "method": "sslr",
        "rays": int(idx_np.size),
        "camera_facing_rays": int(dr.count(~rays.degenerate & (rays.dq >= 0))[0]),
        "hits": int(dr.count(hit.valid)[0]),
        **work.diagnostics(),
    }
    maps = {"path": (path, np.int8), "iterations": (steps, np.uint32), "hit_px": (hit_pixels(hit), np.float32)}
    return finish(frame, timer, idx, radiance, coverage, diag, maps)
