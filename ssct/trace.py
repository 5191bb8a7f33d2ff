"""The hybrid trace that SSCT and SSSR share, written once.

A screen-space ray ``P(t) = P0 + D t`` (``ssct.raysetup``; t in pixels, q = 1/z affine in t)
is traced by one of two tracers, chosen by its inverse-depth step per pixel ``dq``:

1. **Facing split.** A ray whose relative step ``-dq / q0`` is at most ``epsilon`` (it moves
   towards the camera, parallel to the image plane, or away so slowly that it is nearly
   parallel) is *facing*. The Hi-Z traversal cannot trace it: its plane skip
   ``t' = (q_cell - q0) / dq`` would move it backwards or nowhere (GPU Pro 5, ch. II.4,
   "rays towards the camera"; Hermanns' SSCT, ForkENGINE ``SSCTReflectionPixelShader.glsl``,
   sends them to a linear march).
2. **Hi-Z traversal** (``ssct.trace_hiz``) of every other ray, then the end-of-ray hit
   (``ssct.trace_linear.end_of_ray_hit``: a ray running off to q = 0 inside the screen).
3. **Retry.** Rays away from the camera whose traversal result the fallback may improve
   on (``retry_lanes``: a hit validation rejects, a ray out of iterations, a miss).
4. **Fallback.** The facing rays and the retried ones are traced again and their results
   replace the traversal's: ``fallback_mode`` 'hiz' (the default) by the closest-depth
   traversal, which serves rays in any direction in a number of iterations logarithmic in the
   distance (``ssct.trace_closest``, FidelityFX SSSR's march; ``fallback_traverse``; its
   buffer is built with the pyramid, ``build_pyramid``), a retried ray resuming where the
   Hi-Z traversal left it (``RESUME_BACKUP_PX`` before its rejected hit or its last point);
   'linear' by the linear march from the ray's start (``fallback_march``, Hermanns' schedule).

The retry validates every traversal result (``ssct.validate``); the fallback validates its
own rays' results, and ``TraceResult.hit`` carries the validation of every final result to
the cone or resolve pass, so each result is validated once.

HZCT runs steps 1-2 only (with ``epsilon`` 0: exactly the rays with dq >= 0 are facing,
and the cone tracer fades them out).

Path codes in ``diagnostics['path']`` say which tracer produced a lane's result;
``TraceResult.unfinished`` counts per pass the rays whose budget ran out before they hit or
ended (the methods report it as ``diagnostics['unfinished']``).
"""

from __future__ import annotations

import contextlib
import dataclasses

import drjit as dr

from . import backend, pyramid, raysetup, trace_closest, trace_hiz, trace_linear, validate
from .work import add_counts, lane_arrays

#: Path codes in ``diagnostics['path']``.
PATH_NONE, PATH_HIZ, PATH_FALLBACK, PATH_LINEAR, PATH_FACING_DROPPED, PATH_DEGENERATE = 0, 1, 2, 3, 4, 5


@dataclasses.dataclass
class TraceResult:
    """What the hybrid trace found per lane and how many lanes took the fallback."""

    found: object  # Bool: the ray crossed behind the depth buffer
    t: object  # Float: ray parameter (pixels) of the crossing
    iterations: object  # UInt32: traversal iterations or march steps of the tracer that produced t
    path: object  # UInt32: PATH_* code of that tracer
    facing: object  # Bool: the lane was a facing ray (step 1)
    n_facing: int  # facing lanes
    n_retry: int  # retried lanes (step 3)
    unfinished: dict  # pass -> rays whose budget ran out before they hit or ended
    hit: object = None  # validate.Hit of the final (found, t), where the retry validated them; else None

    def validated(self, gb, rays, settings, f, counts: dict | None = None):
        """The validation (``validate.Hit``) of every final result: the trace's own where its
        retry made one, else ``validate.validate`` of (found, t), its fetches into `counts`."""
        if self.hit is not None:
            return self.hit
        return validate.validate(gb, rays, self.found, self.t, settings, f, counts)


def facing_mask(rays, epsilon: float | None):
    """Step 1: rays whose relative inverse-depth step ``-dq / q0`` is at most `epsilon`;
    None: exactly the rays with ``dq >= 0`` (towards the camera or parallel)."""
    if epsilon is None:
        return ~rays.degenerate & (rays.dq >= 0)
    # screen-space depth step below epsilon (relative inverse-depth change per pixel)
    return ~rays.degenerate & (rays.dq >= -epsilon * rays.q0)


def build_pyramid(gb, settings, *, fallback: bool, work=None):
    """The Hi-Z pyramid the hybrid trace reads (``pyramid.build_hiz``): ``q_back`` for the
    thick traversal, and the closest-depth traversal's quad (``pyramid.TRAVERSAL_QUAD``, in the
    same level kernels) where the fallback traverses (`fallback` and ``fallback_mode`` 'hiz').
    Its fetches go into `work`'s pass ``hiz`` where given."""
    quad = fallback and getattr(settings, "fallback_mode", "linear") == "hiz"
    q_lo = gb.q_lo if settings.thick_traversal else None
    pyr = pyramid.build_hiz(gb.depth, gb.width, gb.height, q_lo, gb if quad else None)
    if work is not None:
        n = pyramid.hiz_fetches(gb.width, gb.height, 3 if settings.thick_traversal else 2)
        work.add("hiz", "fetches_depth", n + (pyramid.traversal_quad_fetches(gb.width, gb.height) if quad else 0))
    return pyr


def _section(timer, name: str):
    return timer.section(name) if timer is not None else contextlib.nullcontext()


def fallback_march(gb, rays, lanes, settings, found, t, iterations=None, path=None, counts=None) -> None:
    """March the rays of `lanes` (UInt32 lane indices) with the fallback schedule of
    `settings` (``fallback_first_step`` in ``fallback_step_unit``, ``fallback_growth``,
    ``fallback_steps``, ``fallback_refine_steps``, ``thickness``; 3 border tries) and
    scatter the results into `found`, `t`, and `iterations` and `path` (PATH_FALLBACK)
    where given; its work per lane (``trace_linear.march_counts``) into `counts` where given.
    Returns (the rays of `lanes`, their found, their t)."""
    T = backend.types()
    sub = raysetup.take(rays, lanes)
    unit = getattr(settings, "fallback_step_unit", "px")
    first = settings.fallback_first_step
    if unit == "uv":
        # Hermanns: the first step in uv units, converted to pixels along each ray
        uv_per_px = sub.uv_per_px(gb.width, gb.height)
        first = dr.select(uv_per_px > 0, first / uv_per_px, 1.0)
    first_px = settings.fallback_first_step * (1.0 if unit == "px" else min(gb.width, gb.height))
    steps = trace_linear.march_steps(settings.fallback_steps, first_px, settings.fallback_growth, gb.width, gb.height)
    f_found, f_t, f_steps, f_halvings = trace_linear.march(
        gb,
        sub,
        first_step=first,
        growth=settings.fallback_growth,
        max_steps=steps,
        edge_tries=3,
        refine_steps=settings.fallback_refine_steps,
        thickness=settings.thickness,
    )
    if counts is not None:
        # the counts with the march's outputs, in the march's kernel (evaluated apart, they
        # would run the march again)
        mc = {k: parts[0] for k, parts in trace_linear.march_counts(f_steps, f_halvings).items()}
        dr.eval(f_found, f_t, f_steps, *mc.values())
        for k, v in mc.items():
            add_counts(counts, k, v)
    dr.scatter(found, f_found, lanes)
    dr.scatter(t, f_t, lanes)
    if iterations is not None:
        dr.scatter(iterations, f_steps, lanes)
    if path is not None:
        dr.scatter(path, T.UInt32(PATH_FALLBACK), lanes)
    return sub, f_found, f_t


#: A retried ray resumes the closest-depth traversal this far (pixels along the ray) before the
#: Hi-Z traversal's rejected hit: the Hi-Z cells hold the pixels' centres, the closest-depth ones
#: their tangent planes' nearest points, so a crossing near a pixel's edge can lie up to a pixel
#: before the point where the Hi-Z traversal stopped.
RESUME_BACKUP_PX = 2.0


def fallback_traverse(gb, pyr, rays, lanes, settings, found, t, iterations=None, path=None, counts=None, resume=None):
    """Trace the rays of `lanes` (UInt32 lane indices) with the closest-depth traversal
    (``ssct.trace_closest``, budget ``fallback_iterations``), then the end-of-ray hit, and
    scatter the results as :func:`fallback_march` does. Returns (the rays of `lanes`, their
    found, their t, the mask of those left unfinished). Its work (one quad fetch per
    iteration, the end-of-ray hit) goes into `counts` where given; `pyr` holds the quad
    (:func:`build_pyramid`). With `resume` (Bool per lane of `rays`), those rays start
    RESUME_BACKUP_PX before their traversal's `t` (where the Hi-Z traversal left them in front
    of every surface) instead of at their origin."""
    T = backend.types()
    sub = raysetup.take(rays, lanes)
    t_start = None
    if resume is not None:
        back = dr.gather(T.Float, t, lanes) - RESUME_BACKUP_PX
        t_start = dr.select(dr.gather(T.Bool, resume, lanes), back, 0.0)
    f_found, f_t, f_it, f_unfinished = trace_closest.trace(
        pyr, gb, sub, settings.fallback_iterations, settings.thickness, t_start, settings.hiz_climb
    )
    add_counts(counts, "closest_iterations", f_it)
    add_counts(counts, "fetches_depth", f_it)
    if settings.end_hit:
        f_found, f_t = trace_linear.end_of_ray_hit(gb, sub, f_found, f_t, counts)
    # the traversal's outputs and counts in its own kernel: the scatters below, evaluated
    # with them, made Dr.Jit run the whole traversal a second time (a second kernel as long)
    dr.eval(f_found, f_t, f_it, f_unfinished, *lane_arrays(counts))
    dr.scatter(found, f_found, lanes)
    dr.scatter(t, f_t, lanes)
    if iterations is not None:
        dr.scatter(iterations, f_it, lanes)
    if path is not None:
        dr.scatter(path, T.UInt32(PATH_FALLBACK), lanes)
    return sub, f_found, f_t, f_unfinished


def retry_lanes(rays, facing, found, valid, iterations, settings, mode: str):
    """Step 3: rays away from the camera whose traversal result the fallback march may
    improve on (``SSCTSettings.fallback_retry``), as a Bool mask, from the traversal's
    `found` and its validation `valid` (``validate.validate``; unused for 'none'):

    * 'rejected': the traversal's hit is one validation rejects (a ray leaving its
      surface at a low elevation descends onto that surface's own pixels);
    * 'unfinished': those, and the rays that ran out of ``settings.max_iterations``;
    * 'missed': those, and every traversal miss;
    * 'none': no ray."""
    T = backend.types()
    away = ~facing & ~rays.degenerate
    if mode == "none":
        return T.Bool(False) & away
    retry = away & found & ~valid
    if mode == "unfinished":
        retry |= away & ~found & (iterations >= settings.max_iterations)
    elif mode == "missed":
        retry |= away & ~found
    return retry


def hybrid_trace(
    gb, pyr, rays, settings, f, *, epsilon, fallback: bool, timer=None, work=None, coherent_fallback: bool = False
) -> TraceResult:
    """Trace `rays` (``ssct.raysetup.Rays``) through the Hi-Z pyramid `pyr` and, with
    `fallback`, march the facing and retried rays again (see the module docstring).

    `settings` supplies ``max_iterations``, ``thick_traversal``, ``thickness``, ``end_hit``
    and (with `fallback`) the fallback knobs of ``SSCTSettings``; f: the focal length in
    pixels; `epsilon`: the facing split (``facing_mask``). With a `timer` the traversal
    runs in its pass ``hiz_trace`` and the fallback in ``fallback_march``; with a `work`
    (``ssct.work.Work``) each pass's counts go there (one Hi-Z pair fetch per iteration).
    `coherent_fallback` orders the fallback's lanes by screen direction first
    (``raysetup.coherent_order``): for stochastic rays (SSSR's glossy ones: its fallback march
    0.87x at 1080p alpha 0.1); mirror rays in tile order already march alike (SSCT's fallback
    took 1.4x sorted).

    A retry (``fallback_retry`` other than 'none') validates every traversal result to
    choose its rays; the fallback then validates its own rays' results, and
    ``TraceResult.hit`` is the validation of every final result, which the caller uses
    instead of validating again (the same bits: each result is validated once, by
    ``validate.validate``)."""
    T = backend.types()
    facing = facing_mask(rays, epsilon)
    counts = {} if work is not None else None
    retrying = fallback and settings.fallback_retry != "none"
    with _section(timer, "hiz_trace"):
        traced = raysetup.Rays(**{fl.name: getattr(rays, fl.name) for fl in dataclasses.fields(rays)})
        traced.dq = dr.select(facing, 0.0, rays.dq)  # facing lanes are not traversed
        found, t, iterations = trace_hiz.trace(
            pyr,
            traced,
            settings.max_iterations,
            settings.thickness if settings.thick_traversal else None,
            settings.hiz_climb,
        )
        add_counts(counts, "hiz_iterations", iterations)
        add_counts(counts, "fetches_depth", iterations)
        # the traversal in its own kernel, what follows in the next one: fused, the gathers
        # after the loop (end-of-ray hit, validation) made the traversal's kernel slower than both
        dr.eval(found, t, iterations, *lane_arrays(counts))
        if settings.end_hit:
            found, t = trace_linear.end_of_ray_hit(gb, traced, found, t, counts)
        hit = validate.validate(gb, rays, found, t, settings, f, counts) if retrying else None
        retry = (
            retry_lanes(
                rays, facing, found, hit.valid if retrying else None, iterations, settings, settings.fallback_retry
            )
            if fallback
            else None
        )
        extra = [retry] if fallback else []
        extra += [hit.valid, hit.weight] if retrying else []
        dr.eval(found, t, iterations, *extra, *lane_arrays(counts))

    n_facing = int(dr.count(facing)[0]) if dr.width(facing) else 0
    n_retry = int(dr.count(retry)[0]) if fallback and dr.width(retry) else 0
    path = dr.select(rays.degenerate, PATH_DEGENERATE, dr.select(facing, PATH_FACING_DROPPED, PATH_HIZ))
    path = T.UInt32(path)
    # unfinished: traversed, no hit, budget spent before the ray's end (counted before the
    # fallback overwrites these lanes)
    left = (
        ~facing
        & ~rays.degenerate
        & ~found
        & (iterations >= settings.max_iterations)
        & (t < rays.t_end - trace_hiz.END_TOL_PX)
    )
    unfinished = {"hiz_trace": int(dr.count(left)[0]) if dr.width(left) else 0}
    if work is not None:
        work.add_all("hiz_trace", counts)
        work.add("hiz_trace", "unfinished", unfinished["hiz_trace"])
    if fallback and n_facing + n_retry > 0:
        counts = {} if work is not None else None
        with _section(timer, "fallback_march"):
            lanes = dr.compress(facing | retry)
            if coherent_fallback:
                lanes = raysetup.coherent_order(rays, lanes)
            if getattr(settings, "fallback_mode", "linear") == "hiz":
                sub, f_found, f_t, left = fallback_traverse(
                    gb, pyr, rays, lanes, settings, found, t, iterations, path, counts, resume=retry
                )
            else:
                sub, f_found, f_t = fallback_march(gb, rays, lanes, settings, found, t, iterations, path, counts)
                left = None
            outs = [found, t, iterations, path] + ([left] if left is not None else [])
            if retrying:
                # the fallback's results validated once, here, on its own rays
                f_hit = validate.validate(gb, sub, f_found, f_t, settings, f, counts)
                dr.scatter(hit.valid, f_hit.valid, lanes)
                dr.scatter(hit.weight, f_hit.weight, lanes)
                outs += [hit.valid, hit.weight]
            dr.eval(*outs, *lane_arrays(counts))
            if left is not None:
                unfinished["fallback_march"] = int(dr.count(left)[0]) if dr.width(left) else 0
        if work is not None:
            work.add_all("fallback_march", counts)
            work.add("fallback_march", "unfinished", unfinished.get("fallback_march", 0))
    final = validate.hit_at(gb, rays, t, hit.valid, hit.weight) if retrying else None
    return TraceResult(found, t, iterations, path, facing, n_facing, n_retry, unfinished, final)
