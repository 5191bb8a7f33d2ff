"""Temporal accumulation of a method's output along a camera path (reprojection + clamped history).

What a renderer's temporal pass does to a stochastic reflection buffer, as a numpy post-process per
frame, so ``ssct-harness temporal`` can measure the error with and without it. It lives in the
harness, not in ``ssct``: it consumes only what the Frame contract already has (depth, normals,
camera), runs after the method on whole images (no Dr.Jit kernel), and its output is scored, not fed
back into any method.

For frame t and the accumulated output ``A_{t-1}`` of the frame before (``A_0`` = frame 0's output):

1. **Reprojection**: each pixel's surface point ``X = V_t^-1 (depth * pixel direction)`` goes
   through frame t-1's camera: ``x' = V_{t-1} X``, projected to pixel coordinates ``(px, py)``
   (:meth:`ssct.frame.Camera.project`). This is the surface's motion (``motion='surface'``), not
   the reflection's: on a mirror the reflected point moves with its own parallax, and a history
   read at the surface's motion is the reflection seen from the old camera, shifted, which only the
   clamp below limits. ``motion='reflection'`` reads the history where the reflection's mirror image
   moved instead (:func:`reflection_points`: along the view ray at the distance camera -> surface ->
   mirror hit, from the method's ``diagnostics['hit_px']``; Stachowiak's reflection parallax), on
   the pixels with a hit, the surface's motion elsewhere.
2. **History read**: ``A_{t-1}`` bilinearly at ``(px, py)`` over the four taps around it. Rejected
   (no history) where the point falls off frame t-1's screen (``px`` outside ``[0, W]``, ``py``
   outside ``[0, H]``) or behind its camera. Each tap counts only where it is valid in frame t-1
   (finite depth; reflective when a mask is given) and where the reprojected point lies on that
   tap's surface: ``|n_tap . (x' - X_tap)| <= depth_tolerance * z'`` with ``X_tap``, ``n_tap`` frame
   t-1's view position and normal at the tap and ``z'`` the point's depth in frame t-1, and where
   the tap's normal is within ``normal_cos`` of the point's (both in frame t-1's view space). On a
   surface facing the camera the first test is ``|z' - z_tap| <= depth_tolerance * z'``, the usual
   relative depth test; on a surface seen at a grazing angle it does not reject the surface's own
   neighbouring pixels (whose depth differs by far more than the tolerance within one pixel). The
   normal test rejects the other surface at a crease, whose plane passes near the point. The valid taps'
   bilinear weights are renormalised; no valid tap: disoccluded, no history.
3. **Clamp**: the history is clamped per channel to the current frame's 3x3 neighbourhood (over the
   neighbours inside the mask, the pixel itself included): ``clamp='minmax'`` to its min and max,
   ``'variance'`` to ``mean +- clamp_k * sigma`` (population sigma over the same neighbours;
   Salvi's variance clipping, tighter than min/max where one outlier widens the box), ``'none'``
   not at all. The blend of a clamped history and the current value then stays inside the min/max
   box for ``'minmax'``.
4. **Blend**: ``A_t = lerp(history, current, blend) = history + blend * (current - history)``;
   ``A_t = current`` where the history is rejected or the pixel is outside the mask.

A deterministic method accumulates (on a static camera) to itself; a stochastic one needs a new seed
every frame for the history to average anything (``harness.suites.temporal`` uses seed = base + frame
index).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ssct.frame import Frame

__all__ = [
    "AccumulateSettings",
    "CLAMP_MODES",
    "MOTIONS",
    "reproject",
    "reflection_points",
    "reproject_history",
    "neighbourhood_clamp",
    "accumulate_step",
    "accumulate",
]

CLAMP_MODES = ("minmax", "variance", "none")
MOTIONS = ("surface", "reflection")


@dataclasses.dataclass(frozen=True)
class AccumulateSettings:
    """Knobs of the temporal accumulation (module docstring)."""

    blend: float = 0.1  #: weight of the current frame where the history is valid, (0, 1]; 1 = no accumulation
    depth_tolerance: float = (
        0.02  #: disocclusion: the point may lie this fraction of its depth off a tap's surface, > 0
    )
    clamp: str = "minmax"  #: history clamp to the current 3x3 neighbourhood: 'minmax', 'variance' or 'none'
    clamp_k: float = 1.0  #: 'variance': mean +- clamp_k * sigma, > 0
    normal_cos: float = (
        0.9  #: disocclusion: a tap's normal must be within this cosine of the point's, in [-1, 1] (-1: no test)
    )
    motion: str = "surface"  #: where the history is read: 'surface' (the surface point's motion) or 'reflection' (the mirror hit's, needs hit_px)

    def __post_init__(self):
        for name, lo_open in (("blend", 0.0), ("depth_tolerance", 0.0), ("clamp_k", 0.0)):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, (bool, np.bool_)):
                raise ValueError(f"AccumulateSettings.{name} must be a real number, got {v!r}")
            if not (math.isfinite(v) and v > lo_open):
                raise ValueError(f"AccumulateSettings.{name} must be finite and > {lo_open:g}, got {v!r}")
        if not (
            isinstance(self.normal_cos, (int, float, np.integer, np.floating))
            and not isinstance(self.normal_cos, (bool, np.bool_))
            and -1.0 <= self.normal_cos <= 1.0
        ):
            raise ValueError(f"AccumulateSettings.normal_cos must be in [-1, 1], got {self.normal_cos!r}")
        if self.blend > 1:
            raise ValueError(f"AccumulateSettings.blend must be in (0, 1], got {self.blend!r}")
        if self.motion not in MOTIONS:
            raise ValueError(f"AccumulateSettings.motion must be one of {', '.join(MOTIONS)}, got {self.motion!r}")
        if self.clamp not in CLAMP_MODES:
            raise ValueError(f"AccumulateSettings.clamp must be one of {', '.join(CLAMP_MODES)}, got {self.clamp!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _view_to_world(frame: Frame) -> np.ndarray:
    return np.linalg.inv(frame.camera.world_to_view)


def reproject(cur: Frame, prev: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each pixel's surface point of `cur` lies in `prev`: ``(px, py, p_view)``, pixel
    coordinates (``(W/2, H/2)`` = the centre, pixel (i, j) centred at (j + 0.5, i + 0.5)) and the
    point in `prev`'s view space, (H, W), (H, W), (H, W, 3). NaN on sky pixels."""
    if cur.shape != prev.shape:
        raise ValueError(f"frames of one path share a resolution: {cur.shape} vs {prev.shape}")
    p = cur.view_positions()  # inf on sky
    sky = ~np.isfinite(cur.depth)
    p = np.where(sky[..., None], np.nan, p)
    M = prev.camera.world_to_view @ _view_to_world(cur)  # cur view -> prev view
    q = p @ M[:3, :3].T + M[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        pix = prev.camera.project(q)
    return pix[..., 0], pix[..., 1], q


def reflection_points(cur: Frame, hit_px: np.ndarray) -> np.ndarray:
    """The mirror images (view space, (H, W, 3)) of each pixel's reflected point: along the pixel's
    view ray at the distance camera -> surface -> hit, ``V = X + |Y - X| * X / |X|`` with ``X`` the
    surface point and ``Y`` the surface at the hit pixel ``hit_px`` ((H, W, 2) pixel coordinates,
    NaN: no hit). A planar mirror shows the reflection exactly there, so ``V``'s motion is the
    reflection's. NaN where there is no hit (or it lies on sky)."""
    H, W = cur.shape
    hp = np.asarray(hit_px, np.float64)
    if hp.shape != (H, W, 2):
        raise ValueError(f"hit_px must be (H, W, 2) = {(H, W, 2)}, got {hp.shape}")
    ok = np.isfinite(hp).all(-1) & np.isfinite(cur.depth)
    hx, hy = np.where(ok, hp[..., 0], 0.5), np.where(ok, hp[..., 1], 0.5)
    j = np.clip(np.floor(hx).astype(np.int64), 0, W - 1)
    i = np.clip(np.floor(hy).astype(np.int64), 0, H - 1)
    zy = cur.depth[i, j].astype(np.float64)
    ok &= np.isfinite(zy)
    Y = cur.camera.unproject(hx, hy, np.where(ok, zy, 1.0))
    X = np.where(ok[..., None], cur.view_positions(), 0.0)
    dist = np.linalg.norm(Y - X, axis=-1)
    V = X + (dist / np.maximum(np.linalg.norm(X, axis=-1), 1e-30))[..., None] * X
    return np.where(ok[..., None], V, np.nan)


def reproject_history(
    history: np.ndarray,
    cur: Frame,
    prev: Frame,
    *,
    depth_tolerance: float = 0.02,
    normal_cos: float = 0.9,
    prev_mask: np.ndarray | None = None,
    hit_px: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """`history` (an (H, W[, C]) image on `prev`'s pixels) read at each `cur` pixel's reprojected
    point: bilinear over the taps that pass the disocclusion test (module docstring, step 2).
    With `hit_px` (motion 'reflection') the read is where the reflection's mirror image
    (:func:`reflection_points`) reprojects, on the pixels with a hit; the taps are tested against
    the surface point as before (they must lie on its surface). Returns ``(image, valid)``;
    ``image`` is 0 where ``valid`` is False."""
    hist = np.asarray(history)
    H, W = cur.shape
    if hist.shape[:2] != (H, W):
        raise ValueError(f"history is {hist.shape[:2]}, the frames are {(H, W)}")
    squeeze = hist.ndim == 2
    h = hist[..., None] if squeeze else hist
    h = h.astype(np.float64).reshape(H * W, -1)
    px, py, q = reproject(cur, prev)
    z = q[..., 2]
    if hit_px is not None:
        V = reflection_points(cur, hit_px)
        M = prev.camera.world_to_view @ _view_to_world(cur)
        qv = V @ M[:3, :3].T + M[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            rv = prev.camera.project(qv)
            use = np.isfinite(rv).all(-1) & (qv[..., 2] > 0)
        px, py = np.where(use, rv[..., 0], px), np.where(use, rv[..., 1], py)
    with np.errstate(invalid="ignore"):
        on = np.isfinite(px) & np.isfinite(py) & (z > 0) & (px >= 0) & (px <= W) & (py >= 0) & (py <= H)
    x = np.where(on, px, 0.5) - 0.5
    y = np.where(on, py, 0.5) - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    prev_pos = prev.view_positions().reshape(H * W, 3)
    prev_n = prev.normal.reshape(H * W, 3).astype(np.float64)
    prev_ok = np.isfinite(prev.depth).reshape(H * W)
    if prev_mask is not None:
        prev_ok = prev_ok & np.asarray(prev_mask, bool).reshape(H * W)
    qz = np.where(on, z, 1.0)
    qq = np.where(on[..., None], q, 0.0)
    M = prev.camera.world_to_view[:3, :3] @ _view_to_world(cur)[:3, :3]
    qn = np.where(on[..., None], cur.normal.astype(np.float64) @ M.T, 0.0)  # the point's normal in prev's view
    acc = np.zeros((H, W, h.shape[1]))
    wsum = np.zeros((H, W))
    for dy, dx in ((0, 0), (0, 1), (1, 0), (1, 1)):
        xi = np.clip(x0 + dx, 0, W - 1)
        yi = np.clip(y0 + dy, 0, H - 1)
        t = yi * W + xi
        w = (fx if dx else 1.0 - fx) * (fy if dy else 1.0 - fy)
        with np.errstate(invalid="ignore"):
            d = np.abs(((qq - np.where(prev_ok[t][..., None], prev_pos[t], 0.0)) * prev_n[t]).sum(-1))
            facing = (qn * prev_n[t]).sum(-1) >= normal_cos
        ok = on & prev_ok[t] & (d <= depth_tolerance * qz) & facing
        w = np.where(ok, w, 0.0)
        acc += w[..., None] * h[t]
        wsum += w
    valid = wsum > 0
    out = np.where(valid[..., None], acc / np.where(valid, wsum, 1.0)[..., None], 0.0)
    out = out.astype(hist.dtype if np.issubdtype(hist.dtype, np.floating) else np.float64)
    return (out[..., 0] if squeeze else out), valid


def _shifts(img: np.ndarray, fill) -> np.ndarray:
    """The 9 images of the 3x3 neighbourhood, (9, H, W, ...), padded with `fill`."""
    H, W = img.shape[:2]
    pad = [(1, 1), (1, 1)] + [(0, 0)] * (img.ndim - 2)
    p = np.pad(img, pad, constant_values=fill)
    return np.stack([p[1 + dy : 1 + dy + H, 1 + dx : 1 + dx + W] for dy in (-1, 0, 1) for dx in (-1, 0, 1)])


def neighbourhood_clamp(
    history: np.ndarray, current: np.ndarray, mask: np.ndarray | None = None, mode: str = "minmax", k: float = 1.0
) -> np.ndarray:
    """`history` clamped per channel to `current`'s 3x3 neighbourhood over the pixels in `mask`
    (module docstring, step 3). Pixels outside `mask` are returned unchanged."""
    if mode not in CLAMP_MODES:
        raise ValueError(f"clamp must be one of {', '.join(CLAMP_MODES)}, got {mode!r}")
    hist = np.asarray(history, np.float64)
    cur = np.asarray(current, np.float64)
    if mode == "none":
        return hist
    H, W = cur.shape[:2]
    m = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    ms = _shifts(m, False)
    if cur.ndim == 3:
        ms = ms[..., None]  # (9, H, W, 1)
    cs = _shifts(cur, 0.0)
    if mode == "minmax":
        lo = np.where(ms, cs, np.inf).min(0)
        hi = np.where(ms, cs, -np.inf).max(0)
    else:
        n = np.maximum(ms.sum(0), 1)
        mean = np.where(ms, cs, 0.0).sum(0) / n
        var = np.maximum(np.where(ms, cs * cs, 0.0).sum(0) / n - mean * mean, 0.0)
        s = k * np.sqrt(var)
        lo, hi = mean - s, mean + s
    inside = m[..., None] if cur.ndim == 3 else m
    return np.where(inside, np.clip(hist, lo, hi), hist)


def accumulate_step(
    history: np.ndarray,
    current: np.ndarray,
    cur: Frame,
    prev: Frame,
    settings: AccumulateSettings = AccumulateSettings(),
    *,
    mask: np.ndarray | None = None,
    prev_mask: np.ndarray | None = None,
    hit_px: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One frame: ``(A_t, history valid)`` from the accumulated ``A_{t-1}`` (`history`, on `prev`'s
    pixels) and frame t's output (`current`). `mask` / `prev_mask`: the pixels accumulated in each
    frame (None: all). `hit_px`: frame t's mirror-ray hits, (H, W, 2), for ``motion='reflection'``."""
    if settings.motion == "reflection" and hit_px is None:
        raise ValueError("AccumulateSettings.motion 'reflection' needs the frame's hit_px (the method's diagnostics)")
    cur_img = np.asarray(current)
    H, W = cur.shape
    m = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    hist, valid = reproject_history(
        history,
        cur,
        prev,
        depth_tolerance=settings.depth_tolerance,
        normal_cos=settings.normal_cos,
        prev_mask=prev_mask,
        hit_px=hit_px if settings.motion == "reflection" else None,
    )
    valid = valid & m
    clamped = neighbourhood_clamp(hist, cur_img, m, settings.clamp, settings.clamp_k)
    c = cur_img.astype(np.float64)
    blended = clamped + settings.blend * (c - clamped)
    v = valid[..., None] if cur_img.ndim == 3 else valid
    out = np.where(v, blended, c).astype(cur_img.dtype if np.issubdtype(cur_img.dtype, np.floating) else np.float64)
    return out, valid


def accumulate(
    images: Sequence[np.ndarray],
    frames: Sequence[Frame],
    settings: AccumulateSettings = AccumulateSettings(),
    masks: Sequence[np.ndarray] | None = None,
    hits: Sequence[np.ndarray | None] | None = None,
) -> tuple[list[np.ndarray], list[float]]:
    """The accumulated sequence of `images` (one per Frame of a path) and, per frame, the fraction of
    the masked pixels whose history was used (frame 0: 0, it has none). `hits`: each frame's
    ``diagnostics['hit_px']``, for ``motion='reflection'``."""
    if len(images) != len(frames):
        raise ValueError(f"{len(images)} images for {len(frames)} frames")
    if masks is not None and len(masks) != len(frames):
        raise ValueError(f"{len(masks)} masks for {len(frames)} frames")
    if not images:
        return [], []
    out = [np.asarray(images[0]).copy()]
    used = [0.0]
    for k in range(1, len(images)):
        m = None if masks is None else masks[k]
        a, valid = accumulate_step(
            out[-1],
            images[k],
            frames[k],
            frames[k - 1],
            settings,
            mask=m,
            prev_mask=None if masks is None else masks[k - 1],
            hit_px=None if hits is None else hits[k],
        )
        out.append(a)
        denom = valid.size if m is None else int(np.count_nonzero(m))
        used.append(float(np.count_nonzero(valid)) / denom if denom else 0.0)
    return out, used
