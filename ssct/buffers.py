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


def surface_extent(gb, f):
    """Inverse-depth interval [lo, hi] that each pixel's surface spans out to its
    neighbours' centres.

    A pixel's tangent plane ``n . X = c`` (c = n . p at its view point p) has, along
    the pixel rays ``X = z d(x, y)``, ``q = 1/z = (n . d) / c``: affine in screen space
    with ``dq/dx = n_x / (f c)`` and ``dq/dy = -n_y / (f c)``. The interval is the plane
    out to the neighbouring pixel centres, ``q +- (|dq/dx| + |dq/dy|)`` (widened by
    SURFACE_SLACK): the intervals of neighbouring pixels of one plane overlap whatever
    its slope, two planes meeting in a crease touch wherever the crease runs between
    the pixel centres, and a depth step between two surfaces leaves a gap. A ray
    sample anywhere in the pixel that lies within the interval is on the surface.
    Sky: lo = hi = +inf; a surface seen edge-on (c = 0): [0, inf]."""
    T = backend.types()
    W, H = gb.width, gb.height
    i = dr.arange(T.UInt32, W * H)
    z = gb.depth
    geo = dr.isfinite(z)
    zz = dr.select(geo, z, 1.0)
    px, py = T.Float(i % W) + 0.5, T.Float(i // W) + 0.5
    p = [(px - 0.5 * W) * zz / f, (0.5 * H - py) * zz / f, zz]
    c = dr.abs(sum(gb.normal[k] * p[k] for k in range(3)))
    inv_fc = dr.select(c > 0, dr.rcp(f * c), dr.inf)
    half = (dr.abs(gb.normal[0]) + dr.abs(gb.normal[1])) * inv_fc * (1.0 + SURFACE_SLACK)
    q = gb.inv_depth
    lo = dr.select(geo, dr.maximum(q - half, 0.0), dr.inf)
    hi = dr.select(geo, q + half, dr.inf)
    return lo, hi


@dataclasses.dataclass
class GBuffer:
    width: int
    height: int
    depth: object        # Float, linear view z, +inf on sky
    inv_depth: object    # Float, 1/z, 0 on sky
    normal: list         # 3 Floats, view space, unit, facing the camera
    color: list          # 3 Floats, linear radiance
    geometry: object     # Float, 1 on geometry, 0 on sky (the pre-convolution mask)
    q_lo: object = None  # Float, inverse depth of the pixel's surface out to its neighbours' centres: far end
    q_hi: object = None  # ... near end (see surface_extent); +inf on sky

    @classmethod
    def from_frame(cls, frame: Frame) -> "GBuffer":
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
        gb.q_lo, gb.q_hi = surface_extent(gb, frame.camera.focal_px)
        dr.eval(gb.q_lo, gb.q_hi)
        return gb

    def camera_constants(self, frame: Frame) -> dict:
        """Camera scalars as opaque Dr.Jit values, so a new camera reuses compiled kernels."""
        T = backend.types()
        return {"f": dr.opaque(T.Float, frame.camera.focal_px), "near": dr.opaque(T.Float, frame.camera.near)}
