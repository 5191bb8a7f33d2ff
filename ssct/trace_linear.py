"""Linear ray march with binary refinement.

Two schedules share one kernel:

* SSLR: constant stride (pixels), ``max_steps`` samples, a last partial step
  onto the ray's end, then stop;
* SSCT's fallback (Hermanns): geometric steps (first step 1 px, x1.5 each),
  and at the border it backs up and halves the step, giving up after
  ``edge_tries`` consecutive border hits.

A sample at ray parameter t reads the depth buffer at the pixel under P(t), on
that pixel's tangent plane at P(t) (``ssct.buffers.plane_q_at``: the surface a slanted
pixel holds, not a flat tile at its centre's depth).
The ray is *behind* the surface when its inverse depth is no larger:
``q(t) <= q_scene``. A crossing counts only if the ray is within the
thickness of the surface: ``z_ray - z_scene <= thickness * z_scene + |dz| + |dz_s|``,
with |dz| the ray's own depth change over the last step and |dz_s| that of the
surface's plane (the two covered those depth intervals between the samples); a
ray that passes behind a thin object keeps marching. The thickness test runs in a symbolic
``if`` on the samples behind the surface only: most samples are in front, and the CPU
skips the test's four reciprocals for a packet with none behind.
After a crossing, at most ``refine_steps`` halvings of the last step locate the first
behind point (binary search between the last in-front and first behind t); a lane stops
early where a halving no longer moves either end (the interval has reached an ulp of t).
"""

from __future__ import annotations

import math

import drjit as dr

from . import backend
from .buffers import pixel_at, pixel_xy, plane_fetch, plane_q_at, plane_q_packed
from .work import add_counts, lane_count

#: A reported hit lies this far (pixels, along the ray) past the crossing, inside
#: the texel the ray entered (both tracers).
HIT_NUDGE_PX = 1e-2
#: The last sample of a march that stops at the border sits this far (pixels) before the ray's end.
END_PX = 1e-3


def _scene_q(gb, packed, x, y):
    """Inverse depth of the surface under (x, y) at that very point: the pixel's tangent
    plane (ssct.buffers.plane_q_at; a slanted surface's depth varies across its pixel), 0 for sky.
    `packed`: ``gb.plane_packed`` (ssct.buffers.plane_pack)."""
    pix, ix, iy = pixel_xy(gb, x, y)
    return plane_q_packed(packed, pix, ix, iy, x, y)


def end_of_ray_hit(gb, rays, found, t, counts: dict | None = None):
    """Hits of rays that run off to infinity (q -> 0) inside the screen.

    A ray away from the camera ends where ``q0 + dq t = 0``. Near that end its depth
    grows without bound within a fraction of a pixel, so the surface of the last pixel
    it crosses (a far wall at 5e4 seen from 1e-3) is passed between two samples, and no
    sample lands behind it. The ray does pass behind it: it crosses the pixel's depth
    plane at ``q0 + dq t* = q_s  =>  t* = (q_s - q0) / dq``; where t* lies in that same
    pixel, that is the hit. Returns (found, t) with those lanes added; adds its fetches
    (one 1/z per such lane, ``ssct.work``) to `counts` where given."""
    T = backend.types()
    t_inf = dr.select(rays.dq < 0, -rays.q0 / rays.dq, dr.inf)
    ends_at_inf = ~found & ~rays.degenerate & (rays.dq < 0) & (rays.t_end >= t_inf * (1.0 - 1e-6))
    te = rays.t_end - END_PX
    x, y, _ = rays.point(te)
    last = pixel_at(gb, x, y)
    q_s = dr.gather(T.Float, gb.inv_depth, last, ends_at_inf)
    add_counts(counts, "fetches_depth", lane_count(ends_at_inf))
    t_star = dr.select(q_s > 0, (q_s - rays.q0) / rays.dq, 0.0)
    xs, ys, _ = rays.point(t_star)
    hit = ends_at_inf & (q_s > 0) & (t_star > 0) & (pixel_at(gb, xs, ys) == last)
    return found | hit, dr.select(hit, dr.minimum(t_star, te), t)


@dr.syntax
def march(
    gb, rays, *, first_step: float, growth: float, max_steps: int, edge_tries: int, refine_steps: int, thickness: float
):
    """March `rays` through the depth buffer.

    Parameters
    ----------
    first_step : float or Float
        Length of the first step, pixels (SSLR: its stride), one for all rays or one per ray.
    growth : float or Float
        Step multiplier per step (1 = constant stride), one for all rays or one per ray.
    max_steps : int
        Sample cap.
    edge_tries : int
        0: stop at the border. N > 0: at the border back up, halve the step, and
        give up after N consecutive border hits.
    refine_steps : int
        Binary-search halvings after the first crossing; 0: the hit is the
        midpoint of the last two samples (Hermanns' SSLR).
    thickness : float
        Surface thickness as a fraction of its depth.

    Returns (hit: Bool, t: Float, steps: UInt32, halvings: UInt32): the samples the march took
    and the refinement's halvings per lane (at most ``refine_steps``; fewer where the interval
    reached an ulp of t and stopped shrinking, the result the same bits as all of them).
    """
    T = backend.types()
    packed = gb.plane_packed  # every sample reads its pixel's plane from it
    # ---- loop state --------------------------------------------------------
    # The ray cannot hit its own pixel (that holds its own depth): start where it
    # leaves it. Pixel centre o, edge o +- 0.5  =>  t = 0.5 / |d| per axis
    t_exit = dr.minimum(
        dr.select(rays.dx != 0, 0.5 / dr.abs(rays.dx), dr.inf), dr.select(rays.dy != 0, 0.5 / dr.abs(rays.dy), dr.inf)
    )
    t_front = T.Float(dr.minimum(t_exit, rays.t_end))  # last ray parameter known in front of the surface
    t_front_prev = T.Float(t_front)  # t_front at the start of the latest step
    t = T.Float(0.0)  # current sample
    step = T.Float(first_step) if isinstance(first_step, T.Float) else dr.full(T.Float, first_step, dr.width(rays.x0))
    #                                    ^ current step length, pixels (a Float: one per ray)
    steps = T.UInt32(0)  # samples taken
    border_hits = T.UInt32(0)  # consecutive border hits (fallback schedule)
    found = T.Bool(False)  # a crossing within the thickness was found
    active = ~rays.degenerate & (rays.t_end > 0)

    while active:
        t_next = t_front + step
        at_border = t_next >= rays.t_end
        if edge_tries > 0:
            # back up and halve the step instead of leaving the screen
            border_hits = dr.select(at_border, border_hits + 1, 0)
            step = dr.select(at_border, step * 0.5, step * growth)
            t_next = dr.select(at_border, t_front, t_next)
            sample_ok = ~at_border
        else:
            # a last, partial step onto the end of the ray, then stop
            step = step * growth
            sample_ok = ~at_border | (t_front < rays.t_end - END_PX)
            t_next = dr.select(at_border, rays.t_end - END_PX, t_next)
        x, y, q = rays.point(t_next)
        pix, ix, iy = pixel_xy(gb, x, y)
        plane = plane_fetch(packed, pix)  # one fetch for both points on the sample's plane
        q_s = plane_q_at(plane, ix, iy, x, y)
        behind = (q <= q_s) & sample_ok
        found = T.Bool(False)
        if behind:
            # ---- the thickness test, only where the sample is behind the surface
            x_front, y_front, q_front = rays.point(t_front)  # the step's start (the previous sample)
            z_ray = dr.rcp(q)
            z_s = dr.rcp(q_s)
            # the depth the surface's plane covers over the same step: a steep surface
            # passes from behind the previous sample to in front of this one
            q_sp = plane_q_at(plane, ix, iy, x_front, y_front)
            dz_s = dr.select(q_sp > 0, dr.abs(dr.rcp(q_sp) - z_s), 0.0)
            found = (z_ray - z_s) <= thickness * z_s + dr.abs(z_ray - dr.rcp(q_front)) + dz_s
        t = dr.select(found, t_next, t)
        # the next sample's position depends on the border test only, not on this
        # sample's gathers: the CPU can start the next step's gathers before this
        # step's have returned. A ray that found its crossing stops here, and its
        # in-front point is the one it started this step from.
        t_front_prev = T.Float(t_front)
        t_front = dr.select(at_border, t_front, t_next)
        steps += 1
        if edge_tries > 0:
            stop = border_hits >= edge_tries
        else:
            stop = at_border
        active = ~found & ~stop & (steps < max_steps)

    # ---- binary refinement between t_front (in front) and t (behind) ---------
    lo = T.Float(t_front_prev)  # last ray parameter known in front
    hi = T.Float(t)  # first ray parameter known behind
    halvings = T.UInt32(0)  # halvings taken
    refining = found & (refine_steps > 0)
    while refining:
        mid = 0.5 * (lo + hi)
        x, y, q = rays.point(mid)
        behind_mid = q <= _scene_q(gb, packed, x, y)
        hi_next = dr.select(behind_mid, mid, hi)
        lo_next = dr.select(behind_mid, lo, mid)
        # float32 halves the interval only down to an ulp of t: a halving that moves neither end
        # would repeat itself (the same mid, the same sample) until refine_steps, so the lane
        # stops there with the same bits
        moved = (hi_next != hi) | (lo_next != lo)
        hi, lo = hi_next, lo_next
        halvings += 1
        refining = moved & (halvings < refine_steps)
    # the search converges onto the texel edge where the depth sample flips; report
    # the hit just inside the texel the ray entered, so a lookup a hair behind the
    # hit (the cone's first circle, r -> 0) still reads the hit texel
    if refine_steps == 0:
        # no search: the midpoint of the last two samples (Hermanns' SSLR)
        hi = 0.5 * (lo + hi)
    # never past the last sample of the ray (END_PX before its end): a hit nudged onto the screen's
    # border would report a position outside the image (y = H on the materials scene)
    t = dr.select(found, dr.minimum(hi + HIT_NUDGE_PX, rays.t_end - END_PX), t)
    return found, t, steps, halvings


def march_counts(steps, halvings) -> dict:
    """The work (``ssct.work``, counter -> [parts]) of a :func:`march` from its returned steps
    and halvings, per lane: one packed-plane fetch per sample (the sample's pixel, evaluated at
    the sample and at the step's start) and one per halving of the refinement."""
    return {"march_steps": [steps], "refine_steps": [halvings], "fetches_depth": [steps + halvings]}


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
