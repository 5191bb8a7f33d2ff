"""Reduced-resolution tracing: the ``resolution_scale`` knob of every method.

At scale 1/k the method runs on a Frame of size (W//k, H//k) (at least 1x1)
whose G-buffer samples every k-th pixel (depth, normal, roughness, albedo and
the reflective flag of pixel (k*i + k//2, k*j + k//2)) and whose colour is the
k x k box average (what a half-resolution pass would read from a downsampled
colour buffer). The result is upsampled by nearest neighbour. For even k the
sampled pixel's centre sits half a full-resolution pixel from the reduced
pixel's centre: a reduced-resolution pass trades that accuracy for speed,
and the scores measure the trade.

Both resamplings are Dr.Jit kernels, timed from the kernel history like every
other pass (``downsample``, ``upsample``); moving the arrays between numpy and
Dr.Jit is not timed, as for the full-resolution Frame.
"""
from __future__ import annotations

import drjit as dr
import numpy as np

from . import backend
from .frame import Camera, Frame, Reflection
from .timing import PassTimer

ALLOWED_SCALES = (1.0, 0.5, 0.25)


def factor(scale: float) -> int:
    if scale not in ALLOWED_SCALES:
        raise ValueError(f"resolution_scale must be one of {ALLOWED_SCALES}, got {scale!r}")
    return int(round(1.0 / scale))


def _planes(a: np.ndarray):
    """Flat Float planes of an (H, W) or (H, W, C) array."""
    T = backend.types()
    a = np.asarray(a, dtype=np.float32)
    if a.ndim == 2:
        return [T.Float(a.ravel())]
    return [T.Float(np.ascontiguousarray(a[..., c]).ravel()) for c in range(a.shape[2])]


def _to_image(planes, h: int, w: int) -> np.ndarray:
    if len(planes) == 1:
        return planes[0].numpy().reshape(h, w)
    return np.stack([p.numpy().reshape(h, w) for p in planes], axis=-1)


def reduce(frame: Frame, k: int, timer: PassTimer | None = None) -> Frame:
    """The Frame at 1/k resolution (one kernel: point samples + box-averaged colour)."""
    T = backend.types()
    H, W = frame.shape
    h, w = max(H // k, 1), max(W // k, 1)
    fields = {"depth": frame.depth, "normal": frame.normal, "roughness": frame.roughness,
              "specular_albedo": frame.specular_albedo, "reflective": frame.reflective.astype(np.float32)}
    src = {name: _planes(a) for name, a in fields.items()}
    color = _planes(frame.color)
    timer = timer or PassTimer()
    with timer.section("downsample"):
        i = dr.arange(T.UInt32, w * h)
        x, y = i % w, i // w
        # point samples: pixel (k x + k/2, k y + k/2), clamped into the frame
        pick = dr.minimum(y * k + k // 2, H - 1) * W + dr.minimum(x * k + k // 2, W - 1)
        out = {name: [dr.gather(T.Float, p, pick) for p in planes] for name, planes in src.items()}
        # colour: mean over the k x k block (clipped at the frame's border)
        acc = [dr.zeros(T.Float, w * h) for _ in color]
        cnt = dr.zeros(T.Float, w * h)
        for dy in range(k):
            for dx in range(k):
                sx, sy = x * k + dx, y * k + dy
                ok = (sx < W) & (sy < H)
                idx = dr.minimum(sy, H - 1) * W + dr.minimum(sx, W - 1)
                for c in range(len(color)):
                    acc[c] += dr.gather(T.Float, color[c], idx, ok)
                cnt += dr.select(ok, 1.0, 0.0)
        col = [a / cnt for a in acc]
        dr.eval(*col, *[p for planes in out.values() for p in planes])
    img = {name: _to_image(planes, h, w) for name, planes in out.items()}
    cam = frame.camera
    small = Camera(w, h, cam.fov_x, cam.near, cam.far, cam.world_to_view)
    return Frame(small, _to_image(col, h, w), img["depth"], img["normal"], img["roughness"],
                 img["specular_albedo"], img["reflective"] > 0.5)


def upsample(refl: Reflection, frame: Frame, k: int, timer: PassTimer | None = None) -> Reflection:
    """Nearest-neighbour upsampling of a reduced Reflection (one kernel), zero off
    the frame's reflective pixels."""
    T = backend.types()
    H, W = frame.shape
    h, w = refl.coverage.shape
    src = _planes(refl.radiance) + _planes(refl.coverage)
    keep = T.Float(frame.reflective.astype(np.float32).ravel())
    timer = timer or PassTimer()
    with timer.section("upsample"):
        i = dr.arange(T.UInt32, W * H)
        idx = dr.minimum((i // W) // k, h - 1) * w + dr.minimum((i % W) // k, w - 1)
        planes = [dr.gather(T.Float, p, idx) * keep for p in src]
        dr.eval(*planes)
    ys = np.minimum(np.arange(H) // k, h - 1)
    xs = np.minimum(np.arange(W) // k, w - 1)
    up = lambda a: a[np.ix_(ys, xs)]
    keep_np = frame.reflective
    diag = dict(refl.diagnostics)
    for key in ("path", "iterations", "circles"):
        if key in diag:
            diag[key] = np.where(keep_np, up(diag[key]), 0).astype(diag[key].dtype)
    if "hit_px" in diag:
        diag["hit_px"] = np.where(keep_np[..., None], up(diag["hit_px"]) * (W / w), np.nan)
    diag["resolution_scale"] = 1.0 / k
    return Reflection(_to_image(planes[:3], H, W).astype(np.float32), _to_image(planes[3:], H, W).astype(np.float32),
                      dict(refl.timings_ms), diag)


def run_scaled(run_fn, frame: Frame, settings) -> Reflection:
    k = factor(settings.resolution_scale)
    if k == 1:
        return run_fn(frame, settings)
    timer = PassTimer()
    small = reduce(frame, k, timer)
    refl = run_fn(small, settings)
    out = upsample(refl, frame, k, timer)
    out.timings_ms = {"downsample": timer.exec_ms["downsample"], **refl.timings_ms,
                      "upsample": timer.exec_ms["upsample"]}
    out.diagnostics["passes"] = ["downsample", *refl.diagnostics.get("passes", []), "upsample"]
    return out
