"""Reduced-resolution tracing: the ``resolution_scale`` knob of every method.

At scale 1/k the method runs on a Frame of size (W//k, H//k) (at least 1x1)
whose G-buffer samples every k-th pixel (depth, normal, roughness, albedo and
the reflective flag of pixel (k*i + k//2, k*j + k//2)) and whose colour is the
k x k box average (what a half-resolution pass would read from a downsampled
colour buffer). The result is upsampled by nearest neighbour. For even k the
sampled pixel's centre sits half a full-resolution pixel from the reduced
pixel's centre: a reduced-resolution pass trades that accuracy for speed,
and the scores measure the trade.

The reduction and upsampling run in numpy; their wall time is reported as the
passes ``downsample`` and ``upsample`` (a GPU would do them as cheap kernels,
so this overstates their cost, never understates it).
"""
from __future__ import annotations

import time

import numpy as np

from .frame import Camera, Frame, Reflection

ALLOWED_SCALES = (1.0, 0.5, 0.25)


def factor(scale: float) -> int:
    if scale not in ALLOWED_SCALES:
        raise ValueError(f"resolution_scale must be one of {ALLOWED_SCALES}, got {scale!r}")
    return int(round(1.0 / scale))


def reduce(frame: Frame, k: int) -> Frame:
    H, W = frame.shape
    h, w = max(H // k, 1), max(W // k, 1)
    ys = np.minimum(np.arange(h) * k + k // 2, H - 1)
    xs = np.minimum(np.arange(w) * k + k // 2, W - 1)
    pick = lambda a: a[np.ix_(ys, xs)]
    # box average of the colour over each k x k block (clipped at the border)
    col = np.zeros((h, w, 3), np.float64)
    cnt = np.zeros((h, w, 1), np.float64)
    for dy in range(k):
        for dx in range(k):
            yy, xx = np.arange(h) * k + dy, np.arange(w) * k + dx
            ok = (yy[:, None] < H) & (xx[None, :] < W)
            c = frame.color[np.ix_(np.minimum(yy, H - 1), np.minimum(xx, W - 1))]
            col += np.where(ok[..., None], c, 0.0)
            cnt += ok[..., None]
    cam = frame.camera
    small = Camera(w, h, cam.fov_x, cam.near, cam.far, cam.world_to_view)
    return Frame(small, (col / cnt).astype(np.float32), pick(frame.depth), pick(frame.normal),
                 pick(frame.roughness), pick(frame.specular_albedo), pick(frame.reflective))


def upsample(refl: Reflection, frame: Frame, k: int) -> Reflection:
    H, W = frame.shape
    h, w = refl.coverage.shape
    ys = np.minimum(np.arange(H) // k, h - 1)
    xs = np.minimum(np.arange(W) // k, w - 1)
    up = lambda a: a[np.ix_(ys, xs)]
    keep = frame.reflective
    diag = dict(refl.diagnostics)
    for key in ("path", "iterations", "circles"):
        if key in diag:
            diag[key] = np.where(keep, up(diag[key]), 0).astype(diag[key].dtype)
    if "hit_px" in diag:
        diag["hit_px"] = np.where(keep[..., None], up(diag["hit_px"]) * (W / w), np.nan)
    diag["resolution_scale"] = 1.0 / k
    return Reflection(np.where(keep[..., None], up(refl.radiance), 0.0).astype(np.float32),
                      np.where(keep, up(refl.coverage), 0.0).astype(np.float32),
                      dict(refl.timings_ms), diag)


def run_scaled(run_fn, frame: Frame, settings) -> Reflection:
    k = factor(settings.resolution_scale)
    if k == 1:
        return run_fn(frame, settings)
    t0 = time.perf_counter()
    small = reduce(frame, k)
    t1 = time.perf_counter()
    refl = run_fn(small, settings)
    t2 = time.perf_counter()
    out = upsample(refl, frame, k)
    t3 = time.perf_counter()
    out.timings_ms = {"downsample": (t1 - t0) * 1e3, **refl.timings_ms, "upsample": (t3 - t2) * 1e3}
    out.diagnostics["passes"] = ["downsample", *refl.diagnostics.get("passes", []), "upsample"]
    return out
