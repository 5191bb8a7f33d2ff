"""Hit validation and fades, kept apart from traversal.

A traversal reports where a ray first went behind the depth buffer; whether
that is a reflection of something is decided here, each rule a setting of the
method (``thickness``, ``self_hit``, ``backface``, ``border_fade``,
``border_fade_shape``; docs/methods.md gives each one's source and effect):

* the hit pixel must hold geometry (a sky hit is a miss);
* the ray must be within the surface's thickness: no farther behind the surface at
  the hit's sub-pixel point (the pixel's tangent plane, ``ssct.buffers.plane_q_at``) than
  ``thickness * z_s`` plus the depth the ray and the surface's plane cover across one
  pixel of travel (a ray passing behind a foreground object is not a hit on it), and
  not as far in front of it;
* not a self hit. ``'plane'``: the hit surface is the origin's own surface, i.e.
  its point lies on the origin's tangent plane (``|n0 . (X_s - X_0)| <=
  SELF_HIT_PLANE_TOL z_s``) and it faces the same way (``n_s . n0 >=
  SELF_HIT_NORMAL_COS``); a ray leaving a plane can never hit that plane again,
  and a contact hit on another surface (an object standing on the floor) is
  kept however close it is. ``'distance'``: closer than MIN_HIT_DISTANCE_PX
  to the origin along the screen. ``'none'``: no test;
* not a back face: the surface must face the ray (``n . r < BACKFACE_COS``);
* border fade: ``'rect'``: the weight falls linearly to 0 over the last
  ``border_fade`` of the screen (fraction of the smaller side); ``'radial'``
  (Hermanns): ``1 - saturate((rho - (1 - border_fade)) / border_fade)`` with
  ``rho = 2 |uv - (0.5, 0.5)|``. 0 disables it.
"""

from __future__ import annotations

import dataclasses

import drjit as dr

from . import backend
from .buffers import pixel_at, plane_fetch, plane_q_at, surface_fetch
from .work import add_counts, lane_count

#: self_hit 'distance': hits closer than this (pixels along the screen) to their origin are self hits.
MIN_HIT_DISTANCE_PX = 1.0
#: self_hit 'plane': a hit point this close (fraction of its depth) to the origin's tangent plane ...
SELF_HIT_PLANE_TOL = 1e-3
#: ... on a surface facing the same way as the origin's (cosine of the normals) is the origin's own surface.
SELF_HIT_NORMAL_COS = 0.99
#: A surface whose normal has n . r above this faces away from the ray.
BACKFACE_COS = 0.05


@dataclasses.dataclass
class Hit:
    valid: object  # Bool
    x: object  # hit point, pixels
    y: object
    pixel: object  # UInt32 flat index of the hit pixel
    weight: object  # Float in [0, 1]: validity times fades
    distance: object  # screen-space distance from the origin, pixels


def view_point(gb, px, py, z, f):
    """View-space point at pixel coordinates (px, py) and depth z."""
    return [(px - 0.5 * gb.width) * z / f, (0.5 * gb.height - py) * z / f, z]


def origin_surface(gb, rays, f, active):
    """The rays' origin surface for :func:`on_own_surface`: (its normal, read from the
    normal-depth texel, and its view-space point). A caller that tests many points against
    the same origins (the cone's circles) reads it once."""
    return surface_fetch(gb, rays.pixel, active), view_point(gb, rays.x0, rays.y0, dr.rcp(rays.q0), f)


def on_own_surface(gb, rays, pixel, z_s, n_s, f, active, origin=None):
    """The surface at `pixel` (depth z_s, normal n_s) is the rays' origin surface
    (self_hit 'plane'); `origin`: :func:`origin_surface`, read here where None."""
    T = backend.types()
    n0, p0 = origin_surface(gb, rays, f, active) if origin is None else origin
    cx = T.Float(pixel % gb.width) + 0.5
    cy = T.Float(pixel // gb.width) + 0.5
    ps = view_point(gb, cx, cy, z_s, f)
    dist = dr.abs(sum(n0[k] * (ps[k] - p0[k]) for k in range(3)))
    same_way = sum(n0[k] * n_s[k] for k in range(3)) >= SELF_HIT_NORMAL_COS
    return (dist <= SELF_HIT_PLANE_TOL * z_s) & same_way


def border_weight(gb, x, y, border_fade: float, shape: str):
    """Border fade of hits at pixel coordinates (x, y), in [0, 1]."""
    W, H = gb.width, gb.height
    if border_fade <= 0:
        return 1.0
    if shape == "radial":
        u, v = 2.0 * (x / W - 0.5), 2.0 * (y / H - 0.5)
        rho = dr.sqrt(u * u + v * v)
        return 1.0 - dr.clip((rho - (1.0 - border_fade)) / border_fade, 0.0, 1.0)
    edge = dr.minimum(dr.minimum(x, W - x), dr.minimum(y, H - y))
    return dr.clip(edge / (border_fade * min(W, H)), 0.0, 1.0)


def hit_point(gb, rays, t):
    """The ray point at `t`: (x, y, q, flat index of the pixel under it, clamped into the image)."""
    x, y, q = rays.point(t)
    return x, y, q, pixel_at(gb, x, y)


def hit_at(gb, rays, t, valid, weight) -> Hit:
    """The :class:`Hit` at `t` of a validation made earlier (its `valid` and `weight`): the
    same point, pixel and distance :func:`validate` gives, without validating again."""
    x, y, _, pixel = hit_point(gb, rays, t)
    return Hit(valid, x, y, pixel, weight, t)


def validate(gb, rays, found, t, settings, f, counts: dict | None = None) -> Hit:
    """Validate the traversal's hits (`found`, at ray parameter `t`) under the
    method's `settings`; f: focal length in pixels. Adds its fetches per lane
    (``ssct.work``) to `counts` where given."""
    x, y, q, pixel = hit_point(gb, rays, t)
    surf = surface_fetch(gb, pixel, found)  # the hit pixel's normal and 1/z, one fetch
    q_s = surf.w
    z_s = dr.select(q_s > 0, dr.rcp(q_s), dr.inf)
    z_ray = dr.select(q > 0, dr.rcp(q), dr.inf)
    valid = found & (q_s > 0)
    # ---- thickness: the ray is within the surface's depth band --------------------
    if settings.thickness != float("inf"):
        # depth the ray covers over one pixel of travel around the hit
        slack = dr.abs(dr.rcp(dr.maximum(q - dr.abs(rays.dq), 1e-30)) - z_ray)
        band = settings.thickness * z_s + slack
        # the surface at the hit's sub-pixel point, on the pixel's tangent plane, and the depth
        # that plane covers over one pixel of the ray's travel (a steep surface the ray crossed
        # just before the sample)
        plane = plane_fetch(gb.plane_packed, pixel, found)  # one fetch for both points
        ix, iy = pixel % gb.width, pixel // gb.width
        q_p = plane_q_at(plane, ix, iy, x, y)
        z_p = dr.select(q_p > 0, dr.rcp(q_p), dr.inf)
        xb, yb, _ = rays.point(t - 0.5)
        q_b = plane_q_at(plane, ix, iy, xb, yb)
        band += dr.select((q_b > 0) & (q_p > 0), dr.abs(dr.rcp(dr.maximum(q_b, 1e-30)) - z_p), 0.0)
        valid &= (z_ray - z_p <= band) & (z_p - z_ray <= band)
    n = [surf.x, surf.y, surf.z]
    # the hit's normal-depth texel, and with a finite thickness its packed tangent plane
    add_counts(counts, "fetches_normal", lane_count(found))
    if settings.thickness != float("inf"):
        add_counts(counts, "fetches_depth", lane_count(found))
    if settings.backface:
        valid &= n[0] * rays.rx + n[1] * rays.ry + n[2] * rays.r_z < BACKFACE_COS
    # ---- self hits ----------------------------------------------------------------
    if settings.self_hit == "distance":
        valid &= t >= MIN_HIT_DISTANCE_PX
    elif settings.self_hit == "plane":
        add_counts(counts, "fetches_normal", lane_count(valid))  # the origin's normal-depth texel
        valid &= ~on_own_surface(gb, rays, pixel, z_s, n, f, valid)
    # ---- border fade --------------------------------------------------------------
    fade = border_weight(gb, x, y, settings.border_fade, settings.border_fade_shape)
    weight = dr.select(valid, fade, 0.0)
    return Hit(valid, x, y, pixel, weight, t)
