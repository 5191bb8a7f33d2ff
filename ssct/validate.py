"""Hit validation and fades, kept apart from traversal.

A traversal reports where a ray first went behind the depth buffer; whether
that is a reflection of something is decided here:

* the hit pixel must hold geometry (a sky hit is a miss);
* the ray must be within the surface's thickness: ``z_ray - z_s <= thickness * z_s``
  plus the depth the ray covers across one pixel (a ray passing behind a
  foreground object is not a hit on it), and not in front of it;
* not a self hit: at least MIN_HIT_DISTANCE_PX from the origin along the screen;
* not a back face: the surface must face the ray (``n . r < BACKFACE_COS``);
* border fade: the weight falls linearly to 0 over the last ``border_fade`` of
  the screen (fraction of the smaller side), so hits do not pop at the border.
"""
from __future__ import annotations

import dataclasses

import drjit as dr

from . import backend

#: Hits closer than this (pixels along the screen) to their origin are self hits.
MIN_HIT_DISTANCE_PX = 1.0
#: A surface whose normal has n . r above this faces away from the ray.
BACKFACE_COS = 0.05


@dataclasses.dataclass
class Hit:
    valid: object     # Bool
    x: object         # hit point, pixels
    y: object
    pixel: object     # UInt32 flat index of the hit pixel
    weight: object    # Float in [0, 1]: validity times fades
    distance: object  # screen-space distance from the origin, pixels


def validate(gb, rays, found, t, thickness: float, border_fade: float) -> Hit:
    T = backend.types()
    W, H = gb.width, gb.height
    x, y, q = rays.point(t)
    ix = dr.clip(T.Int32(dr.floor(x)), 0, W - 1)
    iy = dr.clip(T.Int32(dr.floor(y)), 0, H - 1)
    pixel = T.UInt32(iy * W + ix)
    q_s = dr.gather(T.Float, gb.inv_depth, pixel, found)
    z_s = dr.select(q_s > 0, dr.rcp(q_s), dr.inf)
    z_ray = dr.select(q > 0, dr.rcp(q), dr.inf)
    # depth the ray covers over one pixel of travel around the hit
    slack = dr.abs(dr.rcp(dr.maximum(q - dr.abs(rays.dq), 1e-30)) - z_ray)
    in_band = (z_ray - z_s <= thickness * z_s + slack) & (z_s - z_ray <= thickness * z_s + slack)
    n = [dr.gather(T.Float, c, pixel, found) for c in gb.normal]
    facing = n[0] * rays.rx + n[1] * rays.ry + n[2] * rays.r_z < BACKFACE_COS
    far_enough = t >= MIN_HIT_DISTANCE_PX
    valid = found & (q_s > 0) & in_band & facing & far_enough
    # ---- border fade ----------------------------------------------------------
    edge = dr.minimum(dr.minimum(x, W - x), dr.minimum(y, H - y))
    margin = border_fade * min(W, H)
    fade = dr.clip(edge / margin, 0.0, 1.0) if margin > 0 else 1.0
    weight = dr.select(valid, fade, 0.0)
    return Hit(valid, x, y, pixel, weight, t)
