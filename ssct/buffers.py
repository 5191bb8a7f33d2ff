"""The Frame's G-buffer as flat Dr.Jit arrays (one lane per pixel, row-major)."""
from __future__ import annotations

import dataclasses

import drjit as dr
import numpy as np

from . import backend
from .frame import Frame


@dataclasses.dataclass
class GBuffer:
    width: int
    height: int
    depth: object        # Float, linear view z, +inf on sky
    inv_depth: object    # Float, 1/z, 0 on sky
    normal: list         # 3 Floats, view space, unit, facing the camera
    color: list          # 3 Floats, linear radiance
    geometry: object     # Float, 1 on geometry, 0 on sky (the pre-convolution mask)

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
        return cls(W, H, z, q, nrm, col, g)

    def camera_constants(self, frame: Frame) -> dict:
        """Camera scalars as opaque Dr.Jit values, so a new camera reuses compiled kernels."""
        T = backend.types()
        return {"f": dr.opaque(T.Float, frame.camera.focal_px), "near": dr.opaque(T.Float, frame.camera.near)}
