"""The Frame's G-buffer as flat Dr.Jit arrays (one lane per pixel, row-major)."""

from __future__ import annotations

import dataclasses

import drjit as dr
import numpy as np

from . import backend
from .frame import Frame

#: A pixel's surface extent is widened by this fraction, so that neighbouring pixels
#: of one plane overlap (float rounding).
SURFACE_SLACK = 0.05


def pixel_xy(gb, x, y):
    """The pixel under (x, y), clamped into the image: (flat index, column, row).

    Truncation, not floor: the two differ only below 0, where the clamp makes both 0."""
    T = backend.types()
    ix = dr.clip(T.Int32(x), 0, gb.width - 1)
    iy = dr.clip(T.Int32(y), 0, gb.height - 1)
    return T.UInt32(iy * gb.width + ix), ix, iy


def pixel_at(gb, x, y):
    """Flat index of the pixel under (x, y), clamped into the image."""
    return pixel_xy(gb, x, y)[0]


def surface_planes(gb, f):
    """Screen-space gradient (dq/dx, dq/dy) of each pixel's tangent plane in inverse depth.

    A pixel's tangent plane ``n . X = c`` (c = n . p at its view point p) has, along
    the pixel rays ``X = z d(x, y)`` with ``d = ((x - W/2)/f, (H/2 - y)/f, 1)``,
    ``q = 1/z = (n . d) / c``: affine in screen space, with ``dq/dx = n_x / (f c)`` and
    ``dq/dy = -n_y / (f c)``. A surface seen edge-on (c = 0) gets 0 (its pixel centre's
    depth only); sky gets 0."""
    T = backend.types()
    W, H = gb.width, gb.height
    i = dr.arange(T.UInt32, W * H)
    geo = dr.isfinite(gb.depth)
    zz = dr.select(geo, gb.depth, 1.0)
    px, py = T.Float(i % W) + 0.5, T.Float(i // W) + 0.5
    p = [(px - 0.5 * W) * zz / f, (0.5 * H - py) * zz / f, zz]
    c = sum(gb.normal[k] * p[k] for k in range(3))
    ok = geo & (c != 0)
    inv_fc = dr.select(ok, dr.rcp(f * dr.select(ok, c, 1.0)), 0.0)
    dqdx, dqdy = gb.normal[0] * inv_fc, -gb.normal[1] * inv_fc
    fin = dr.isfinite(dqdx) & dr.isfinite(dqdy)
    return dr.select(fin, dqdx, 0.0), dr.select(fin, dqdy, 0.0)


def surface_extent(gb):
    """Inverse-depth interval [lo, hi] that each pixel's surface spans out to its
    neighbours' centres: ``q +- (|dq/dx| + |dq/dy|)`` (widened by SURFACE_SLACK), so
    that the intervals of neighbouring pixels of one plane overlap whatever its slope,
    two planes meeting in a crease touch wherever the crease runs between the pixel
    centres, and a depth step between two surfaces leaves a gap. Sky: lo = hi = +inf;
    a surface seen edge-on: [0, inf]."""
    geo = dr.isfinite(gb.depth)
    half = (dr.abs(gb.dqdx) + dr.abs(gb.dqdy)) * (1.0 + SURFACE_SLACK)
    edge_on = geo & (gb.dqdx == 0) & (gb.dqdy == 0) & (dr.abs(gb.normal[2]) < 1e-6)
    q = gb.inv_depth
    lo = dr.select(geo, dr.select(edge_on, 0.0, dr.maximum(q - half, 0.0)), dr.inf)
    hi = dr.select(geo, dr.select(edge_on, dr.inf, q + half), dr.inf)
    return lo, hi


def _on_plane(q, gx, gy, ix, iy, x, y):
    """The tangent plane (q at the centre of pixel (ix, iy), gradient (gx, gy)) at (x, y)."""
    T = backend.types()
    cx = T.Float(ix) + 0.5
    cy = T.Float(iy) + 0.5
    return dr.select(q > 0, dr.maximum(q + gx * (x - cx) + gy * (y - cy), 0.0), 0.0)


def plane_pack(gb):
    """Each pixel's (q, dq/dx, dq/dy, 0), interleaved in one Float buffer (4 per pixel): part of
    the G-buffer's layout, built by ``GBuffer.from_frame`` as ``gb.plane_packed``.

    The marches read all three at every sample. One packet gather of 4 consecutive
    floats is much cheaper on the CPU than three gathers: on the development VM a
    16-wide vgatherdps costs 45-90 cycles even from L1, and Dr.Jit compiles a packet
    gather into 16 vector loads and a transpose; one sample's values also share a
    cache line (docs/performance.md). CUDA: unmeasured."""
    T = backend.types()
    n = gb.width * gb.height
    packed = dr.empty(T.Float, 4 * n)
    dr.scatter(packed, T.Array4f(gb.inv_depth, gb.dqdx, gb.dqdy, 0.0), dr.arange(T.UInt32, n))
    dr.eval(packed)
    return packed


def plane_fetch(packed, pixel, active=True):
    """The plane (q, dq/dx, dq/dy, 0) of `pixel` from the buffer :func:`plane_pack` returned,
    in one packet gather (0 on inactive lanes). (Build `packed` before a symbolic loop: it is
    evaluated on first use.)"""
    return dr.gather(backend.types().Array4f, packed, pixel, active)


def color_fetch(gb, pixel, active=True):
    """The colour (r, g, b) and geometry mask of `pixel` from the G-buffer's colour target
    (``GBuffer.color_target``), in one packet gather (0 on inactive lanes): the values of
    ``gb.color`` and ``gb.geometry``, bit for bit."""
    return dr.gather(backend.types().Array4f, gb.color_target, pixel, active)


def surface_fetch(gb, pixel, active=True):
    """The surface (n_x, n_y, n_z, 1/z) of `pixel` from the G-buffer's normal-depth target
    (``GBuffer.surface``), in one packet gather (0 on inactive lanes): the values of
    ``gb.normal`` and ``gb.inv_depth``, bit for bit."""
    return dr.gather(backend.types().Array4f, gb.surface, pixel, active)


def normal_fetch(gb, pixel, active=True):
    """The normal [n_x, n_y, n_z] of `pixel`, from its normal-depth texel (:func:`surface_fetch`,
    one packet gather)."""
    surf = surface_fetch(gb, pixel, active)
    return [surf.x, surf.y, surf.z]


def plane_q_at(plane, ix, iy, x, y):
    """Inverse depth of the surface of the pixel in column and row (ix, iy) at sub-pixel
    point (x, y), on its tangent plane (0 on sky; never below 0), from its fetched `plane`
    (:func:`plane_fetch`): one fetch serves every point a caller evaluates on that plane."""
    return _on_plane(plane.x, plane.y, plane.z, ix, iy, x, y)


def plane_q_packed(packed, pixel, ix, iy, x, y):
    """:func:`plane_q_at` from the buffer :func:`plane_pack` returned (one packet gather), for
    a pixel whose column and row (ix, iy) the caller already has."""
    return plane_q_at(plane_fetch(packed, pixel), ix, iy, x, y)


@dataclasses.dataclass
class GBuffer:
    width: int
    height: int
    depth: object  # Float, linear view z, +inf on sky
    inv_depth: object  # Float, 1/z, 0 on sky
    normal: list  # 3 Floats, view space, unit, facing the camera
    color: list  # 3 Floats, linear radiance
    geometry: object  # Float, 1 on geometry, 0 on sky (the pre-convolution mask)
    dqdx: object = None  # Float, screen-space gradient of the pixel's tangent plane in 1/z (surface_planes)
    dqdy: object = None
    q_lo: object = None  # Float, inverse depth of the pixel's surface out to its neighbours' centres: far end
    q_hi: object = None  # ... near end (surface_extent); +inf on sky
    plane_packed: object = None  # Float, (inv_depth, dqdx, dqdy, 0) per pixel (plane_pack)
    surface: object = None  # Float, the normal-depth target: (n_x, n_y, n_z, inv_depth) per pixel, interleaved
    color_target: object = None  # Float, the colour target: (r, g, b, geometry) per pixel, interleaved

    @classmethod
    def from_frame(cls, frame: Frame) -> GBuffer:
        T = backend.types()
        H, W = frame.shape
        # copies: Dr.Jit aliases numpy memory on LLVM, and Frame arrays are read-only views
        z = T.Float(np.array(frame.depth, dtype=np.float32).ravel())
        geo = dr.isfinite(z)
        q = dr.select(geo, dr.rcp(z), 0.0)
        nrm = [T.Float(np.array(frame.normal[..., k], dtype=np.float32).ravel()) for k in range(3)]
        col = [T.Float(np.array(frame.color[..., k], dtype=np.float32).ravel()) for k in range(3)]
        g = dr.select(geo, 1.0, 0.0)
        dr.eval(z, q, g, *nrm, *col)
        gb = cls(W, H, z, q, nrm, col, g)
        # the normal-depth and colour targets, one RGBA texel per pixel as an engine's G-buffer
        # lays them out (one packet gather reads a hit's normal and depth, or its colour)
        gb.surface = dr.ravel(T.Array4f(*nrm, q))
        gb.color_target = dr.ravel(T.Array4f(*col, g))
        dr.eval(gb.surface, gb.color_target)
        gb.dqdx, gb.dqdy = surface_planes(gb, frame.camera.focal_px)
        dr.eval(gb.dqdx, gb.dqdy)
        gb.q_lo, gb.q_hi = surface_extent(gb)
        dr.eval(gb.q_lo, gb.q_hi)
        gb.plane_packed = plane_pack(gb)
        return gb

    def camera_constants(self, frame: Frame) -> dict:
        """Camera scalars as opaque Dr.Jit values, so a new camera reuses compiled kernels."""
        T = backend.types()
        return {"f": dr.opaque(T.Float, frame.camera.focal_px), "near": dr.opaque(T.Float, frame.camera.near)}
