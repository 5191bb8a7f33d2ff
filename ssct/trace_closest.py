"""Closest-depth hierarchical traversal for rays in any direction.

The idea is FidelityFX SSSR's (AMD, ``ffx_sssr.h``: ``FFX_SSSR_HierarchicalRaymarch``,
``FFX_SSSR_AdvanceRay``): one march over the closest-depth pyramid (here ``q_near``, the
largest inverse depth q = 1/z of each cell) serves every ray, towards the camera or away
from it, in a number of steps logarithmic in the distance it crosses.

The screen-space ray is ``P(t) = P0 + D t`` (``ssct.raysetup``), q affine in t. Each
iteration looks at the cell of the current level that holds P(t) and intersects the ray
with that cell's boundary planes:

* the cell's far edges: ``x0 + dx t = edge  =>  t = (edge - x0) / dx`` (per axis, the
  nearer one: ``t_cell``, ``ssct.trace_hiz.cell_exit``);
* the cell's closest depth plane, **only for rays moving away from the camera**
  (dq < 0): ``q0 + dq t = q_cell  =>  t = (q_cell - q0) / dq``. A ray coming closer
  (dq >= 0) never reaches a nearer plane that it is in front of.

Then:

* **ahead of the closest surface** over the whole cell (away: the plane lies beyond the
  cell; towards: the ray is in front of it where it enters, and only comes closer): the ray
  skips to ``t_cell`` and goes **up** a level where it also left the parent cell (else it
  stays on the sibling's level: ``ssct.trace_hiz.next_level``), so it crosses empty screen
  in steps that double;
* otherwise it goes **down** a level (away: onto the plane; towards: where it is);
* **min-max thickness** (``q_back``, the far ends of the pixels' surface extents,
  ``ssct.buffers.surface_extent``): a ray more than ``thickness * z`` behind the deepest
  surface of a cell at its own nearest point in that cell (its entry going away, its exit
  coming closer) stays behind all of the cell: it skips the cell and goes up;
* **level 0 on the tangent plane**: a pixel's surface is its tangent plane
  (``ssct.buffers.plane_q_at``), affine in screen space, so along the ray it is affine in t as
  well. The ray crosses it inside the pixel where ``d(t) = q_ray(t) - q_s(t)`` changes
  sign between the pixel's entry t_in and exit t_out:
  ``t* = t_in + (t_out - t_in) d_in / (d_in - d_out)``. A ray that enters the pixel already
  behind its plane hits at t_in if it is within the thickness (the depth it and the plane
  cover across the pixel added, as the linear march does), and passes behind it otherwise;
  a ray in front of the plane across the pixel goes on (up a level): a ray leaving a plane
  never hits that plane. This test runs in a symbolic ``if`` on the lanes at a pixel only
  (the other iterations skip its four reciprocals).

It ends at a hit, at the ray's end ``t_end`` (screen border, q = 0 or the near plane), or
when its iteration budget is spent (*unfinished*). Hit validation stays in ``ssct.validate``.
"""

from __future__ import annotations

import drjit as dr

from . import backend
from .pyramid import Pyramid, traversal_quad
from .trace_hiz import END_TOL_PX, RayConsts, cell_exit, next_level, probe_cell
from .trace_linear import HIT_NUDGE_PX

#: Level the traversal starts at after escaping its own pixel (FidelityFX: the most detailed one).
START_LEVEL = 0


def _on_plane(quad, cx, cy, x, y):
    """The level-0 pixel (cx, cy)'s tangent plane at (x, y): its centre's q plus the
    gradient (``quad.z``, ``quad.w``) times the offset from the centre; 0 on sky. The quad
    holds the plane's nearest q over the pixel, ``q + (|dq/dx| + |dq/dy|) / 2``: the centre's
    q is that less the half-gradients."""
    T = backend.types()
    ox = x - (T.Float(cx) + 0.5)
    oy = y - (T.Float(cy) + 0.5)
    q_c = quad.x - 0.5 * (dr.abs(quad.z) + dr.abs(quad.w))
    return dr.select(quad.x > 0, dr.maximum(q_c + quad.z * ox + quad.w * oy, 0.0), 0.0)


@dr.syntax
def trace(pyr: Pyramid, gb, rays, max_iterations: int, thickness: float, t_start=None, climb: str = "parent"):
    """Closest-depth traversal of `rays` in any direction (see the module docstring).

    `t_start` (Float per ray, pixels; None: 0): where each ray starts, if beyond the point
    where it leaves its own pixel: a ray known to be in front of every surface up to there
    (a retried ray resumes the Hi-Z traversal's walk) skips the cells before it. `climb`: as
    ``ssct.trace_hiz.trace``'s ('parent': up a level only after leaving the parent cell).

    Returns (hit: Bool, t: Float, iterations: UInt32, unfinished: Bool). ``t`` is the ray
    parameter (pixels) of the hit; ``unfinished``: the budget ran out before the ray hit
    or ended."""
    T = backend.types()
    quad_buf = traversal_quad(pyr)  # (q_near, q_back, dq/dx, dq/dy) per atlas texel
    top = pyr.n_levels - 1
    away = rays.dq < 0
    inv_dq = dr.select(away, dr.rcp(rays.dq), 0.0)
    k = RayConsts(rays)

    # ---- loop state --------------------------------------------------------
    _, cx, cy, w, h = probe_cell(pyr, rays, k, T.Float(0.0), 0)
    t = cell_exit(pyr, rays, k, cx, cy, w, h, 0)  # ray parameter, pixels: escape the start pixel
    if t_start is not None:
        t = dr.maximum(t, t_start)
    level = T.Int32(min(START_LEVEL, top))  # current level
    iterations = T.UInt32(0)  # traversal steps taken
    found = T.Bool(False)
    t_last = rays.t_end - END_TOL_PX
    active = ~rays.degenerate & (t < t_last)

    while active:
        flat, cx, cy, w, h = probe_cell(pyr, rays, k, t, level)
        quad = dr.gather(T.Array4f, quad_buf, flat)  # one packet gather
        q_cell = quad.x
        t_exit, leaves_parent = cell_exit(pyr, rays, k, cx, cy, w, h, level, parent=True)
        t_cell = dr.minimum(t_exit, rays.t_end)
        # ---- away: onto the closest depth plane if the ray reaches it inside the cell,
        # q0 + dq t' = q_cell  =>  t' = (q_cell - q0) / dq;
        # towards (or parallel): down wherever the ray is not in front of the closest surface
        t_q = (q_cell - rays.q0) * inv_dq
        t_plane = dr.select(t_q > t, t_q, t)
        descend = dr.select(away, t_plane < t_cell, rays.q0 + rays.dq * t <= q_cell)
        # ---- min-max thickness: more than the thickness behind the cell's deepest surface
        # at the ray's nearest point in the cell (entry going away, exit coming closer)
        q_near_ray = rays.q0 + rays.dq * dr.select(away, t, t_cell)
        descend &= ~(quad.y > q_near_ray * (1.0 + thickness))
        t_in = dr.select(away, t_plane, t)
        # ---- level 0: cross the pixel's tangent plane between t_in and t_cell
        at_pixel = descend & (level == 0)
        found = T.Bool(False)  # a hit in this pixel
        t_hit = T.Float(t_in)  # ... and where
        if at_pixel:
            x_in, y_in, q_in = rays.point(t_in)
            x_out, y_out, q_out = rays.point(t_cell)
            qs_in = _on_plane(quad, cx, cy, x_in, y_in)
            qs_out = _on_plane(quad, cx, cy, x_out, y_out)
            d_in, d_out = q_in - qs_in, q_out - qs_out  # > 0: the ray is in front of the plane
            crosses = (d_in > 0) & (d_out <= 0)
            # d affine in t: d(t*) = 0  =>  t* = t_in + (t_cell - t_in) d_in / (d_in - d_out)
            t_cross = t_in + (t_cell - t_in) * d_in / dr.maximum(d_in - d_out, 1e-30)
            # entering already behind: a hit if within the thickness plus the depth the ray and
            # the plane cover across the pixel (as the linear march's test)
            z_in, z_s = dr.rcp(q_in), dr.rcp(dr.maximum(qs_in, 1e-30))
            slack = dr.abs(dr.rcp(q_out) - z_in) + dr.abs(dr.rcp(dr.maximum(qs_out, 1e-30)) - z_s)
            within = (d_in <= 0) & (z_in - z_s <= thickness * z_s + slack)
            found = (qs_in > 0) & (crosses | within)
            t_hit = dr.select(crosses, t_cross, t_in)
        go_down = descend & ~at_pixel
        t = dr.select(found, t_hit, dr.select(go_down, t_in, t_cell))
        level = next_level(level, go_down, leaves_parent, top, climb)
        iterations += 1
        active = ~found & (iterations < max_iterations) & (t < t_last)

    unfinished = ~found & ~rays.degenerate & (t < t_last)
    # a hit found on entering a pixel lies on its edge: report it just inside
    t = dr.select(found, dr.minimum(t + HIT_NUDGE_PX, rays.t_end), t)
    return found, t, iterations, unfinished
