"""A complete plugin method: a mirror-ray march in numpy, scored by ssct-harness like a built-in.

    ssct-harness compare --methods sslr,examples.plugin_march:march --scenes cylinder --out reports/mine

`march` is a callable ``f(frame, settings) -> Reflection``; its settings class is the annotation
of ``settings`` and ``march.sweep()`` lists the variants of the error-against-time plot.
(``METHOD`` below is the same as an ``ssct.Method``, for ``--methods examples.plugin_march:METHOD``
or an entry point in the group ``ssct_harness.methods``.)
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ssct import Frame, Method, Reflection


@dataclasses.dataclass(frozen=True)
class MarchSettings:
    steps: int = 128  #: samples along each reflected ray
    step: float = 0.03  #: sample spacing, as a fraction of the origin's depth
    thickness: float = 0.05  #: a sample this far (fraction of depth) behind the depth buffer is a hit


def march(frame: Frame, settings: MarchSettings) -> Reflection:
    t0 = time.perf_counter()
    H, W = frame.shape
    cam = frame.camera
    ii, jj = np.nonzero(frame.reflective)
    p = frame.view_positions()[ii, jj]  # origins, view space (+z forward)
    v = p / np.linalg.norm(p, axis=-1, keepdims=True)  # camera -> origin
    n = frame.normal[ii, jj].astype(np.float64)
    r = v - 2.0 * np.sum(v * n, axis=-1, keepdims=True) * n  # mirror direction
    radiance = np.zeros((H, W, 3), np.float32)
    coverage = np.zeros((H, W), np.float32)
    alive = np.ones(len(ii), bool)
    for k in range(1, settings.steps + 1):
        q = p + r * (k * settings.step * p[:, 2:3])  # the k-th sample of every ray
        with np.errstate(divide="ignore", invalid="ignore"):
            px = cam.project(q)
        x, y = np.floor(px[:, 0]), np.floor(px[:, 1])
        alive &= (q[:, 2] > cam.near) & (x >= 0) & (x < W) & (y >= 0) & (y < H)
        xi, yi = np.clip(x, 0, W - 1).astype(int), np.clip(y, 0, H - 1).astype(int)
        d = frame.depth[yi, xi]
        hit = alive & np.isfinite(d) & (q[:, 2] > d) & (q[:, 2] < d * (1 + settings.thickness))
        radiance[ii[hit], jj[hit]] = frame.color[yi[hit], xi[hit]]
        coverage[ii[hit], jj[hit]] = 1.0
        alive &= ~hit
    return Reflection(radiance, coverage, {"march": (time.perf_counter() - t0) * 1e3}, {"passes": ["march"]})


march.sweep = lambda: [MarchSettings(steps=s, step=3.84 / s) for s in (32, 64, 128, 256)]

METHOD = Method("march", "Mirror march (numpy plugin)", MarchSettings, march, march.sweep)
