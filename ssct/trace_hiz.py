"""Hi-Z traversal (GPU Pro 5, ch. II.4) in inverse depth q = 1/z.

The min-Z quadtree becomes a max-q quadtree (``q_near``): a cell proves that
nothing in it is nearer than 1/q_near. A ray moving away from the camera
(dq < 0) that is still in front of that plane may skip straight to it:

    q0 + dq t' = q_cell   =>   t' = (q_cell - q0) / dq

If that point lies beyond the current cell, the ray instead advances to the
cell boundary and climbs one level (``climb`` 'parent', the default: only where that
boundary is also the parent cell's; a crossing inside the parent stays on the sibling's
level, see :func:`next_level`); otherwise it moves onto the plane and descends one level.
The ray has hit when it descends below level 0.

Published fixes built in (J. Grenier's Stingray Hi-Z notes, bitsquid.blogspot.com 2017/08;
S. Lee, "SSR implementation and optimization part 2: Hi-Z tracing", sugulee.wordpress.com 2021):
* escape the start cell: the ray starts where it leaves its own pixel;
* snap to cell edges: the boundary is intersected un-offset and the cell of a
  point is looked up PROBE_PX ahead along the ray, so a point exactly on an
  edge belongs to the cell the ray is entering and no axis-aligned ray sticks;
* real per-level cell counts (non-power-of-two sizes), iteration cap, and exit
  at the screen border / depth range (``t_end``).

Rays towards the camera (dq >= 0) are not traversed here: the plane skip
would move them backwards. HZCT fades them; SSCT hands them to the linear fallback.
Hit validation (sky, thickness, back faces, fades) lives in ``validate``.
"""

from __future__ import annotations

import drjit as dr

from . import backend
from .pyramid import TRAVERSAL_PAIR, Pyramid, cell_of
from .trace_linear import HIT_NUDGE_PX

#: Level the traversal starts at after escaping the start pixel (book demo: 2).
HIZ_START_LEVEL = 2
#: A ray within this distance (pixels) of its end has ended (see ``trace``).
END_TOL_PX = 1e-3
#: Cell lookups probe this far ahead along the ray (pixels), so a point on a
#: cell edge is classified into the cell being entered.
PROBE_PX = 1e-3


class RayConsts:
    """Per-ray values the traversal loop reuses every iteration, computed once
    before it: which cell edge lies ahead on each axis and the probe offsets."""

    def __init__(self, rays):
        self.pos_x, self.pos_y = rays.dx > 0, rays.dy > 0
        # an axis the ray moves along (neither 0 nor NaN): its exit is finite
        self.moves_x = self.pos_x | (rays.dx < 0)
        self.moves_y = self.pos_y | (rays.dy < 0)
        self.probe_x = dr.sign(rays.dx) * dr.select(rays.dx == 0, 0.0, PROBE_PX)
        self.probe_y = dr.sign(rays.dy) * dr.select(rays.dy == 0, 0.0, PROBE_PX)
        # the cell edge ahead is cell c's own left (top) edge, c << l, moving towards
        # -x (-y), and its right (bottom) edge, (c + 1) << l, moving towards +x (+y)
        T = backend.types()
        self.ahead_x = T.UInt32(dr.select(self.pos_x, 1, 0))
        self.ahead_y = T.UInt32(dr.select(self.pos_y, 1, 0))


def cell_exit(pyr: Pyramid, rays, k: RayConsts, cx, cy, w, h, level, parent: bool = False):
    """t at which the ray leaves cell (cx, cy) of `level`; with `parent`, (t, whether that
    edge is also an edge of the parent cell at level + 1).

    Cell c spans pixels [c << l, (c+1) << l), the last one reaching to W (H).
    o + d t = edge  =>  t = (edge - o) / d, for the edge ahead on each axis
    (one division per axis: the edge behind is never needed). The edge ahead is
    e << l with e = c + ahead; e == w only for the last cell's far edge, which is W (H).
    The minimum is a compare-select: both t are finite or +inf, never NaN.

    Edge e << l is a cell edge at level l + 1 iff e is even; an odd one lies inside the
    parent, so a ray crossing it is still in the same parent cell (:func:`next_level`)."""
    T = backend.types()
    lvl = T.UInt32(level)
    ex, ey = cx + k.ahead_x, cy + k.ahead_y
    edge_x = dr.select(ex == w, float(pyr.width), T.Float(ex << lvl))
    edge_y = dr.select(ey == h, float(pyr.height), T.Float(ey << lvl))
    tx = dr.select(k.moves_x, (edge_x - rays.x0) / rays.dx, dr.inf)
    ty = dr.select(k.moves_y, (edge_y - rays.y0) / rays.dy, dr.inf)
    by_x = tx < ty
    t = dr.select(by_x, tx, ty)
    if not parent:
        return t
    return t, (dr.select(by_x, ex, ey) & 1) == 0


def next_level(level, descend, leaves_parent, top: int, climb: str):
    """The level after a step: one down where the ray descends; after crossing the cell, one
    up where it also left the parent cell (``cell_exit(..., parent=True)``), else the same
    (``climb`` 'parent'); with ``climb`` 'always' (the book) one up after every crossing.

    A crossing inside the parent stays on the sibling's level and climbs at the parent's
    far edge. The book climbs after every crossing; where the parent brackets the ray (as it
    did when the ray descended from it) that costs a visit that only descends again. Measured
    on atrium (docs/performance.md): 0.83x the iterations, the same hits; climbing
    back where the ray had arrived on its level by climbing took 0.89x."""
    up = dr.minimum(level + 1, top)
    if climb == "always":
        return dr.select(descend, level - 1, up)
    return dr.select(descend, level - 1, dr.select(leaves_parent, up, level))


def probe_cell(pyr: Pyramid, rays, k: RayConsts, t, level):
    """Cell (flat index, cx, cy, w, h) of the ray point at t, probed PROBE_PX ahead.

    Truncation, not floor: the two differ only below 0, where cell_of clamps both to 0."""
    T = backend.types()
    x, y, _ = rays.point(t)
    ix = T.Int32(x + k.probe_x)
    iy = T.Int32(y + k.probe_y)
    return cell_of(pyr, ix, iy, level)


@backend.frozen
@dr.syntax
def trace(pyr: Pyramid, rays, max_iterations: int, thickness: float | None = None, climb: str = "parent"):
    """Hi-Z traversal of rays moving away from the camera (frozen: ``ssct.backend.frozen``).

    ``climb`` 'parent' goes up a level after crossing a cell only where the crossing also
    left the parent cell (:func:`next_level`); 'always' is the book's rule, one level up
    after every crossing.

    ``thickness`` None is the book's traversal: the depth buffer is a height
    field of infinite thickness, so a ray stops at the first surface it passes
    behind (and hit validation then rejects it when it is far behind). A float
    enables the min-max form of the published fix (sugulee, Pathos, Godot cross
    texels a ray is far behind): a ray more than ``thickness * z`` behind the
    *farthest* surface of a cell (``q_back``: the far ends of the pixels' surface
    extents, else ``q_far``) at the point it enters it stays
    behind all of that cell, so it crosses the cell and climbs, at any level.
    Rays pass behind thin foreground objects as a linear march does, without
    crawling texel by texel.

    Returns (hit: Bool, t: Float, iterations: UInt32). ``t`` is the ray
    parameter (pixels) of the hit; lanes with dq >= 0 or degenerate rays are
    returned as misses with 0 iterations.
    """
    T = backend.types()
    top = pyr.n_levels - 1
    inv_dq = dr.select(rays.dq < 0, dr.rcp(rays.dq), 0.0)
    k = RayConsts(rays)

    # ---- loop state --------------------------------------------------------
    _, cx, cy, w, h = probe_cell(pyr, rays, k, T.Float(0.0), 0)
    t = cell_exit(pyr, rays, k, cx, cy, w, h, 0)  # ray parameter, pixels: escape the start pixel
    level = T.Int32(min(HIZ_START_LEVEL, top))  # current Hi-Z level
    iterations = T.UInt32(0)  # traversal steps taken
    # a ray within END_TOL_PX of its end has ended: its exit from the last cell may round to
    # just below t_end, where it would stay, climbing, until the iteration cap
    t_last = rays.t_end - END_TOL_PX
    active = (rays.dq < 0) & ~rays.degenerate & (t < t_last)

    while active:
        flat, cx, cy, w, h = probe_cell(pyr, rays, k, t, level)
        # the cell's (q_near, q_back) in one packet gather (pyramid.TRAVERSAL_PAIR)
        q_pair = dr.gather(T.Array2f, pyr.data[TRAVERSAL_PAIR], flat)
        q_cell = q_pair.x
        # ---- move onto the cell's nearest depth plane if the ray is in front of it
        # (a compare-select max: active rays have finite t, q_cell and inv_dq)
        t_q = (q_cell - rays.q0) * inv_dq
        t_plane = dr.select(t_q > t, t_q, t)
        t_cell, leaves_parent = cell_exit(pyr, rays, k, cx, cy, w, h, level, parent=True)
        descend = t_plane < t_cell
        if thickness is not None:
            # ---- a ray behind the cell's farthest surface by more than the
            # thickness stays behind all of it (z grows along the ray): skip the cell
            q_back = q_pair.y
            z_ray = dr.rcp(rays.q0 + rays.dq * t)
            descend &= ~(z_ray * q_back > 1.0 + thickness)
        # ---- descend onto the plane, or cross the cell boundary (and climb if it left the parent)
        t = dr.select(descend, t_plane, t_cell)
        level = next_level(level, descend, leaves_parent, top, climb)
        iterations += 1
        active = (level >= 0) & (iterations < max_iterations) & (t < t_last)

    hit = (level < 0) & (t < rays.t_end) & (rays.dq < 0) & ~rays.degenerate
    # a hit on entering a texel lies on its edge: report it just inside
    t = dr.select(hit, dr.minimum(t + HIT_NUDGE_PX, rays.t_end), t)
    return hit, t, iterations
