"""Ray set-up in screen space.

A reflected ray ``p + r*s`` (view space, s >= 0) projects to a straight line
in the screen-space coordinates (x, y, q) with q = 1/z, because x, y and q are
all projective functions of the 3D point with the same denominator z. Its
derivative at s = 0 is

    dx/ds = f (r_x z - x r_z) / z^2,   dy/ds = -f (r_y z - y r_z) / z^2,   dq/ds = -r_z / z^2

so the screen-space ray is ``P(t) = P0 + D t`` with D that derivative scaled to
unit length in (x, y): t counts pixels along the screen. The ray ends at the
first of:

* the screen border (x or y leaves [0, W] x [0, H]);
* the point at infinity, q = 0 (rays away from the camera, r_z > 0):
  ``q0 + D_q t = 0  =>  t = -q0 / D_q``;
* the near plane, q = 1/near (rays towards the camera, r_z < 0):
  ``t = (1/near - q0) / D_q``; this is the near-plane clip of the end point.

A ray whose screen-space length is zero (reflected straight along its own
view ray) cannot be traced in screen space and is flagged ``degenerate``.
"""

from __future__ import annotations

import dataclasses
import math

import drjit as dr

from . import backend
from .buffers import normal_fetch

#: Below this screen-space speed (pixels per unit of view-space distance, times z)
#: a ray counts as degenerate (projects to a point).
DEGENERATE_SPEED = 1e-6


@dataclasses.dataclass
class Rays:
    """Screen-space rays of a set of lanes (one per traced pixel)."""

    pixel: object  # UInt32 flat pixel index of the ray's origin
    x0: object  # origin in pixels (pixel centre)
    y0: object
    q0: object  # origin inverse depth 1/z
    dx: object  # direction, unit length in (x, y)
    dy: object
    dq: object  # inverse-depth change per pixel of travel
    t_end: object  # where the ray leaves the screen or the depth range, pixels
    r_z: object  # view-space z of the unit reflected direction
    rx: object  # view-space reflected direction (unit)
    ry: object
    degenerate: object  # Bool: zero-length screen-space ray

    def point(self, t):
        return self.x0 + self.dx * t, self.y0 + self.dy * t, self.q0 + self.dq * t

    def uv_per_px(self, width: int, height: int):
        """Length in uv units (x / W, y / H) of one pixel of travel: Hermanns' shaders
        step and measure in uv."""
        return dr.sqrt((self.dx / width) ** 2 + (self.dy / height) ** 2)


def _safe_rcp(v):
    """1/v, with +-inf for v == 0 of the matching sign (never NaN)."""
    return dr.select(v == 0, dr.select(dr.sign(v) >= 0, dr.inf, -dr.inf), dr.rcp(v))


def setup(gb, pixel, cam) -> Rays:
    """Reflected rays of the pixels `pixel` (UInt32 flat indices).

    gb: the G-buffer arrays (pipeline.GBuffer); cam: dict with W, H, f, near (opaque Floats).
    """
    T = backend.types()
    W, H = gb.width, gb.height
    f = cam["f"]
    px = T.Float(pixel % W) + 0.5
    py = T.Float(pixel // W) + 0.5
    z = dr.gather(T.Float, gb.depth, pixel)
    n = normal_fetch(gb, pixel)  # from the pixel's normal-depth texel
    # ---- view-space position and mirror direction ---------------------------
    x = (px - 0.5 * W) * z / f
    y = (0.5 * H - py) * z / f
    inv_len = dr.rsqrt(dr.maximum(x * x + y * y + z * z, 1e-30))
    v = [x * inv_len, y * inv_len, z * inv_len]
    return _screen_ray(gb, pixel, cam, px, py, x, y, z, mirror(v, n))


def mirror(v, n) -> list:
    """The unit mirror direction of the unit view direction `v` about the unit normal `n` (3 Floats
    each): ``r = v - 2 (v . n) n``, normalised (0 where it vanishes)."""
    vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2]
    r = [v[k] - 2.0 * vn * n[k] for k in range(3)]
    r_len = dr.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    return [dr.select(r_len > 0, c / r_len, 0.0) for c in r]


def setup_dirs(gb, pixel, cam, r) -> Rays:
    """Rays of the pixels `pixel` (UInt32 flat indices, repeats allowed) along given
    view-space directions `r` (3 Floats, unit length; stochastic SSR's sampled rays).

    The same screen-space set-up as :func:`setup`, whose mirror direction is one such
    direction: ``setup_dirs`` with the mirror direction returns the same rays."""
    T = backend.types()
    W, H = gb.width, gb.height
    f = cam["f"]
    px = T.Float(pixel % W) + 0.5
    py = T.Float(pixel // W) + 0.5
    z = dr.gather(T.Float, gb.depth, pixel)
    x = (px - 0.5 * W) * z / f
    y = (0.5 * H - py) * z / f
    return _screen_ray(gb, pixel, cam, px, py, x, y, z, list(r))


def _screen_ray(gb, pixel, cam, px, py, x, y, z, r) -> Rays:
    """The screen-space ray from the view point (x, y, z) at pixel (px, py) along the
    unit view-space direction r (a zero r is a degenerate ray)."""
    W, H = gb.width, gb.height
    f, near = cam["f"], cam["near"]
    # ---- screen-space derivative, normalised to one pixel per unit t ---------
    q0 = dr.rcp(z)
    dx = f * (r[0] * z - x * r[2]) * q0 * q0
    dy = -f * (r[1] * z - y * r[2]) * q0 * q0
    dq = -r[2] * q0 * q0
    speed = dr.sqrt(dx * dx + dy * dy)
    degenerate = speed <= DEGENERATE_SPEED * f * q0
    inv_speed = dr.select(degenerate, 0.0, dr.rcp(speed))
    dx, dy, dq = dx * inv_speed, dy * inv_speed, dq * inv_speed
    # ---- where the ray ends ---------------------------------------------------
    # screen border: x0 + dx t = W (dx > 0) or 0 (dx < 0)  =>  t = (edge - x0) / dx
    tx = dr.select(dx > 0, (W - px) * _safe_rcp(dx), dr.select(dx < 0, -px * _safe_rcp(dx), dr.inf))
    ty = dr.select(dy > 0, (H - py) * _safe_rcp(dy), dr.select(dy < 0, -py * _safe_rcp(dy), dr.inf))
    # depth range: q0 + dq t = 0 (away) or 1/near (towards the camera)
    tq = dr.select(dq < 0, -q0 * _safe_rcp(dq), dr.select(dq > 0, (dr.rcp(near) - q0) * _safe_rcp(dq), dr.inf))
    t_end = dr.minimum(dr.minimum(tx, ty), tq)
    t_end = dr.select(degenerate, 0.0, t_end)
    return Rays(pixel, px, py, q0, dx, dy, dq, t_end, r[2], r[0], r[1], degenerate)


def eval_rays(rays: Rays) -> None:
    """Evaluate every field of `rays` in one launch."""
    dr.eval(*[getattr(rays, fld.name) for fld in dataclasses.fields(rays)])


def take(rays: Rays, lanes) -> Rays:
    """The rays of a subset of lanes (UInt32 indices into `rays`)."""
    out = {}
    for fld in dataclasses.fields(Rays):
        a = getattr(rays, fld.name)
        out[fld.name] = dr.gather(type(a), a, lanes)
    return Rays(**out)


#: :func:`coherent_order` groups lanes in blocks of this many (consecutive in tile order, so
#: close on screen) ...
COHERENT_BLOCK = 1024
#: ... and inside a block by the sector, of this many, that holds the ray's screen direction.
DIRECTION_SECTORS = 16


def coherent_order(rays: Rays, lanes):
    """`lanes` (UInt32 indices into `rays`) reordered so that the rays of a SIMD packet march
    alike: inside each block of ``COHERENT_BLOCK`` consecutive lanes, grouped by the sector of
    their screen direction ``atan2(dy, dx)`` (``DIRECTION_SECTORS`` of them; a non-finite
    direction counts as sector 0). Stochastic rays (SSSR's 4 per pixel) leave a pixel in
    unrelated directions, so neighbouring lanes read far-apart texels; grouped, a packet's
    samples stay close and share cache lines.

    A counting sort on the device: per (block, sector) key its count, the exclusive prefix sum
    of the counts (block-major, so each block keeps its place), and each lane's rank in its key
    from an atomic increment. The order inside a key is whatever the increments give; every lane
    is traced on its own (tests/test_kernels.py), so no result depends on it."""
    T = backend.types()
    n = dr.width(lanes)
    if n < 2:
        return lanes
    dx = dr.gather(T.Float, rays.dx, lanes)
    dy = dr.gather(T.Float, rays.dy, lanes)
    a = (dr.atan2(dy, dx) + math.pi) * (DIRECTION_SECTORS / (2.0 * math.pi))
    sector = T.UInt32(dr.select(dr.isfinite(a), dr.clip(a, 0.0, DIRECTION_SECTORS - 1.0), 0.0))
    key = (dr.arange(T.UInt32, n) // COHERENT_BLOCK) * DIRECTION_SECTORS + sector
    n_keys = -(-n // COHERENT_BLOCK) * DIRECTION_SECTORS
    counts = dr.zeros(T.UInt32, n_keys)
    dr.scatter_reduce(dr.ReduceOp.Add, counts, T.UInt32(1), key)
    start = dr.prefix_sum(counts)  # exclusive: where each key's lanes begin
    rank = dr.scatter_inc(dr.zeros(T.UInt32, n_keys), key)
    dest = dr.gather(T.UInt32, start, key) + rank
    dr.eval(dest)
    out = dr.zeros(T.UInt32, n)
    dr.scatter(out, lanes, dest)
    dr.eval(out)
    return out
