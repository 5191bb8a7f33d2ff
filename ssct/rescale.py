"""Reduced-resolution tracing: the ``resolution_scale`` knob of every method.

At scale 1/k the method runs on a Frame of size (w, h) = (W//k, H//k) (at least
1x1) whose pixel grid is the full grid's with pitch k, centred on the same
principal point: reduced pixel i has its centre at full-resolution coordinate

    x(i) = W/2 + k (i + 1/2 - w/2)

and the reduced camera's focal length is exactly f/k (its fov is set from that),
so the grid is exact for any size, divisible by k or not. The G-buffer (depth,
normal, roughness, albedo, reflective flag) is point-sampled at the full pixel
whose centre is nearest to x(i) (at most half a full pixel away: exactly half
for even k and a divisible size, as in any half-resolution pass), the colour is
the k x k box average around x(i) (what a reduced pass would read from a
downsampled colour buffer). The result is upsampled by nearest neighbour: full
pixel p reads the reduced pixel whose cell holds its centre.

Both resamplings are Dr.Jit kernels, timed from the kernel history like every
other pass (``downsample``, ``upsample``); moving the arrays between numpy and
Dr.Jit is not timed, as for the full-resolution Frame.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

from . import backend
from .frame import Camera, Frame, Reflection
from .timing import PassTimer
from .work import FETCH_KEYS, merge, totals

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


def grid(n: int, k: int) -> tuple[int, int, int]:
    """Reduced size m = max(n // k, 1) and, for reduced index i, the full pixel nearest
    its centre and the first pixel of its k-block: ``pick = (n + k(2i+1) - k m) // 2``,
    ``start = (n + 2 k i - k m + 1) // 2`` (as integer offsets at i = 0; both grow by k)."""
    m = max(n // k, 1)
    return m, (n + k - k * m) // 2, (n - k * m + 1) // 2


def reduce(frame: Frame, k: int, timer: PassTimer | None = None) -> Frame:
    """The Frame at 1/k resolution (one kernel: point samples + box-averaged colour)."""
    T = backend.types()
    H, W = frame.shape
    (w, pick_x0, start_x0), (h, pick_y0, start_y0) = grid(W, k), grid(H, k)
    fields = {
        "depth": frame.depth,
        "normal": frame.normal,
        "roughness": frame.roughness,
        "specular_albedo": frame.specular_albedo,
        "reflective": frame.reflective.astype(np.float32),
    }
    src = {name: _planes(a) for name, a in fields.items()}
    color = _planes(frame.color)
    timer = timer or PassTimer()
    with timer.section("downsample"):
        i = dr.arange(T.Int32, w * h)
        x, y = i % w, i // w
        # point samples: the full pixel nearest the reduced pixel's centre, clamped into the frame
        px = dr.clip(pick_x0 + k * x, 0, W - 1)
        py = dr.clip(pick_y0 + k * y, 0, H - 1)
        pick = T.UInt32(py * W + px)
        out = {name: [dr.gather(T.Float, p, pick) for p in planes] for name, planes in src.items()}
        # colour: mean over the k x k block around the centre (clipped at the frame's border)
        acc = [dr.zeros(T.Float, w * h) for _ in color]
        cnt = dr.zeros(T.Float, w * h)
        for dy in range(k):
            for dx in range(k):
                sx, sy = start_x0 + k * x + dx, start_y0 + k * y + dy
                ok = (sx >= 0) & (sx < W) & (sy >= 0) & (sy < H)
                idx = T.UInt32(dr.clip(sy, 0, H - 1) * W + dr.clip(sx, 0, W - 1))
                for c in range(len(color)):
                    acc[c] += dr.gather(T.Float, color[c], idx, ok)
                cnt += dr.select(ok, 1.0, 0.0)
        col = [a / dr.maximum(cnt, 1.0) for a in acc]
        dr.eval(*col, *[p for planes in out.values() for p in planes])
    img = {name: _to_image(planes, h, w) for name, planes in out.items()}
    cam = frame.camera
    # focal length f / k exactly: tan(fov'/2) = (w/2) / (f/k)
    fov = math.degrees(2.0 * math.atan(0.5 * w * k / cam.focal_px))
    small = Camera(w, h, fov, cam.near, cam.far, cam.world_to_view)
    return Frame(
        small,
        _to_image(col, h, w),
        img["depth"],
        img["normal"],
        img["roughness"],
        img["specular_albedo"],
        img["reflective"] > 0.5,
    )


def upsample(refl: Reflection, frame: Frame, k: int, timer: PassTimer | None = None) -> Reflection:
    """Nearest-neighbour upsampling of a reduced Reflection (one kernel), zero off
    the frame's reflective pixels."""
    T = backend.types()
    H, W = frame.shape
    h, w = refl.coverage.shape
    src = _planes(refl.radiance) + _planes(refl.coverage)
    keep = T.Float(frame.reflective.astype(np.float32).ravel())
    timer = timer or PassTimer()
    # full pixel p -> reduced cell holding its centre: floor((p + 1/2 - W/2) / k + w/2)
    off_x = (k * w - W) / 2.0
    off_y = (k * h - H) / 2.0
    with timer.section("upsample"):
        i = dr.arange(T.UInt32, W * H)
        rx = dr.clip(T.Int32(dr.floor((T.Float(i % W) + 0.5 + off_x) / k)), 0, w - 1)
        ry = dr.clip(T.Int32(dr.floor((T.Float(i // W) + 0.5 + off_y) / k)), 0, h - 1)
        idx = T.UInt32(ry * w + rx)
        planes = [dr.gather(T.Float, p, idx) * keep for p in src]
        dr.eval(*planes)
    xs = np.clip(np.floor((np.arange(W) + 0.5 + off_x) / k).astype(int), 0, w - 1)
    ys = np.clip(np.floor((np.arange(H) + 0.5 + off_y) / k).astype(int), 0, h - 1)
    up = lambda a: a[np.ix_(ys, xs)]
    keep_np = frame.reflective
    diag = dict(refl.diagnostics)
    for key in ("path", "iterations", "circles"):
        if key in diag:
            diag[key] = np.where(keep_np, up(diag[key]), 0).astype(diag[key].dtype)
    if "hit_px" in diag:
        hp = up(diag["hit_px"])
        full = np.stack([W / 2 + k * (hp[..., 0] - w / 2), H / 2 + k * (hp[..., 1] - h / 2)], axis=-1)
        diag["hit_px"] = np.where(keep_np[..., None], full, np.nan)
    diag["resolution_scale"] = 1.0 / k
    return Reflection(
        _to_image(planes[:3], H, W).astype(np.float32),
        _to_image(planes[3:], H, W).astype(np.float32),
        dict(refl.timings_ms),
        diag,
    )


def scale_counts(frame: Frame, k: int) -> dict[str, dict[str, int]]:
    """The work (``ssct.work``) of :func:`reduce` and :func:`upsample` by factor k: per
    reduced pixel one point sample of depth, the 3 normals and 5 other planes (roughness,
    albedo, the reflective mask) and the 3 colours of every full pixel of its block inside
    the frame; per full pixel the 4 planes of the reduced Reflection."""
    H, W = frame.shape
    (w, _, start_x0), (h, _, start_y0) = grid(W, k), grid(H, k)

    def inside(start, n, full):
        s = start + k * np.arange(n)[:, None] + np.arange(k)[None, :]
        return int(((s >= 0) & (s < full)).sum())

    down = {
        "fetches_depth": w * h,
        "fetches_normal": 3 * w * h,
        "fetches_other": 5 * w * h,
        "fetches_color": 3 * inside(start_x0, w, W) * inside(start_y0, h, H),
    }
    return {"downsample": down, "upsample": {"fetches_other": 4 * W * H}}


def run_scaled(run_fn, frame: Frame, settings) -> Reflection:
    k = factor(settings.resolution_scale)
    if k == 1:
        return run_fn(frame, settings)
    timer = PassTimer()
    small = reduce(frame, k, timer)
    refl = run_fn(small, settings)
    out = upsample(refl, frame, k, timer)
    out.timings_ms = {
        "downsample": timer.exec_ms["downsample"],
        **refl.timings_ms,
        "upsample": timer.exec_ms["upsample"],
    }
    out.diagnostics["passes"] = ["downsample", *refl.diagnostics.get("passes", []), "upsample"]
    if "work_passes" in refl.diagnostics:
        own = scale_counts(frame, k)
        passes = merge(
            {"downsample": own["downsample"]}, refl.diagnostics["work_passes"], {"upsample": own["upsample"]}
        )
        for row in passes.values():
            row["fetches"] = sum(row.get(key, 0) for key in FETCH_KEYS if key != "fetches")
        out.diagnostics["work_passes"] = passes
        out.diagnostics["work"] = totals(passes)
    return out
