"""The fallback every method shares: a pre-filtered environment looked up where the screen
left part of the lobe.

A screen-space method finds some share ``c`` of each pixel's lobe on screen (its
``Reflection.coverage``: hits, masks, border and facing fades) and returns the radiance of that
share, premultiplied. What it did not find is filled from a map of the scene's surroundings, as
engines fill it from the sky or a reflection probe::

    L = L_ssr + (1 - c) * P(r, alpha)

with r the pixel's mirror direction in world space and P the map pre-filtered with the GGX lobe
of GGX alpha ``alpha`` (Karis' split sum: the lobe is taken around r with n = v = r, so its
stretch at grazing angles is not modelled; that is the approximation engines ship).

Source of P (a method's ``fallback`` setting, :data:`FALLBACKS`):

* ``'environment'``: the Frame's ``environment`` (the scene's ``envmap`` or ``constant``
  emitter), seen from anywhere;
* ``'probe'``: the Frame's ``probe``, the scene rendered from one point (no parallax
  correction: a reflection of something near reads the probe's view of it);
* ``'none'``: nothing, ``L = L_ssr``;
* ``'auto'``: ``'environment'`` where the Frame has one, else ``'none'``.

Pre-filtering (:func:`prefilter`, once per map and backend, not timed: an engine bakes it)
builds one map per alpha of :data:`ALPHAS`; level 0 is the map itself, read bilinearly as
Mitsuba's ``envmap`` reads it. A level of alpha > 0 averages :data:`PREFILTER_SAMPLES` GGX
samples per node, each read from a box-filtered mip of the map whose texels match the sample's
solid angle, one level finer (filtered importance sampling, Krivanek and Colbert, GPU Gems 3 ch.
20; :data:`LOD_BIAS`), so a bright spot does not alias. The lookup (:func:`fallback_pass`, timed as the pass ``probe``) blends the
two levels whose alphas bracket the pixel's, linearly in alpha: per lane 8 texel fetches and the
roughness (``fetches_other``) and the normal-depth texel (``fetches_normal``), one lane per
reflective pixel with ``c < 1``.
"""

from __future__ import annotations

import math
import weakref

import drjit as dr
import numpy as np

from . import backend, framecache
from .buffers import normal_fetch
from .frame import Environment, Frame, FrameError, Reflection
from .raysetup import mirror
from .sampling import ggx_d, tangent_frame, to_view
from .timing import PassTimer

__all__ = [
    "ALPHAS",
    "FALLBACKS",
    "PREFILTER_SAMPLES",
    "PROBE_PASS",
    "Prefiltered",
    "effective",
    "resolve",
    "prefilter",
    "lookup_numpy",
    "probe_image",
    "fallback_pass",
]

#: The GGX alphas of the pre-filtered levels; a pixel's alpha blends the two around it.
ALPHAS = (0.0, 0.025, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)
#: What a method's ``fallback`` setting may name (module docstring).
FALLBACKS = ("auto", "none", "environment", "probe")
#: GGX samples per node of a pre-filtered level.
PREFILTER_SAMPLES = 512
#: The name of the lookup pass in ``Reflection.timings_ms`` and ``work_passes``.
PROBE_PASS = "probe"
#: Texel fetches of one lookup: two levels, four nodes each.
FETCHES_PER_LOOKUP = 8
#: The coarsest pre-filtered level has this many nodes around the equator.
MIN_LEVEL_WIDTH = 32
#: Added to a sample's source mip (filtered importance sampling): one level finer than the texel
#: that holds the sample's solid angle. 0 blurred edges of the map by up to 6 % against the GGX
#: integral; -1 keeps every level within 2 % at 512 samples (tests/test_probe.py).
LOD_BIAS = -1.0


def effective(frame: Frame, fallback: str) -> str:
    """What `fallback` (one of :data:`FALLBACKS`) does on `frame`: ``'none'``, ``'environment'``
    or ``'probe'`` (``'auto'`` resolved). Raises FrameError when it names a map the frame lacks."""
    if fallback not in FALLBACKS:
        raise ValueError(f"fallback must be one of {', '.join(map(repr, FALLBACKS))}, got {fallback!r}")
    if fallback == "auto":
        return "environment" if frame.environment is not None else "none"
    if fallback != "none" and getattr(frame, fallback) is None:
        why = "an envmap or constant emitter" if fallback == "environment" else "a rendered probe (--probe)"
        raise FrameError(f"fallback={fallback!r} needs a frame with {why}; this frame has none")
    return fallback


def resolve(frame: Frame, fallback: str) -> Environment | None:
    """The map that `fallback` reads on `frame` (:func:`effective`), or None for none."""
    kind = effective(frame, fallback)
    return None if kind == "none" else getattr(frame, kind)


# ---------------------------------------------------------------------------------------------
# Lat-long maps: nodes, bilinear reads (numpy and Dr.Jit)


def _uv(d):
    """Direction (x, y, z) -> (u, v) in [0, 1): u = atan2(x, -z) / 2 pi, v = acos(y) / pi."""
    u = np.arctan2(d[..., 0], -d[..., 2]) / (2 * np.pi)
    v = np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / np.pi
    return u - np.floor(u), v


def lookup_numpy(radiance: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(..., 3) float64: the bilinear read of the (h, w, 3) lat-long map `radiance` along the
    unit directions `d` (..., 3), as :func:`fallback_pass` reads level 0 (for tests and bakes)."""
    h, w = radiance.shape[:2]
    u, v = _uv(np.asarray(d, dtype=np.float64))
    x, y = u * w - 0.5, v * (h - 1)  # node j sits at u = (j + 1/2) / w
    x = np.where(x < 0, x + w, x)
    j0 = np.floor(x).astype(np.int64) % w
    i0 = np.minimum(np.floor(y).astype(np.int64), h - 2)
    fx, fy = (x - np.floor(x))[..., None], (y - i0)[..., None]
    j1 = (j0 + 1) % w
    r = radiance.astype(np.float64)
    top = r[i0, j0] * (1 - fx) + r[i0, j1] * fx
    bot = r[i0 + 1, j0] * (1 - fx) + r[i0 + 1, j1] * fx
    return top * (1 - fy) + bot * fy


def _fetch(tex, level_info, level, d, active=True):
    """Bilinear read of `level` (UInt32 per lane) of the flat chain `tex` (3 interleaved
    floats per node) along the unit world directions `d`: 4 packet gathers. `level_info` is
    (offset, h, w) per level as UInt32 arrays."""
    T = backend.types()
    off = dr.gather(T.UInt32, level_info[0], level, active)
    h = dr.gather(T.UInt32, level_info[1], level, active)
    w = dr.gather(T.UInt32, level_info[2], level, active)
    # u = atan2(x, -z) / 2 pi in [0, 1), v = acos(y) / pi
    u = dr.atan2(d[0], -d[2]) * (0.5 / math.pi)
    u = u - dr.floor(u)
    v = dr.safe_acos(d[1]) * (1.0 / math.pi)
    x, y = u * T.Float(w) - 0.5, v * T.Float(h - 1)  # node j sits at u = (j + 1/2) / w
    x = dr.select(x < 0, x + T.Float(w), x)
    j0 = dr.minimum(T.UInt32(x), w - 1)  # x >= 0: truncation is floor
    i0 = dr.minimum(T.UInt32(y), h - 2)
    fx, fy = x - T.Float(j0), y - T.Float(i0)
    j1 = dr.select(j0 + 1 == w, 0, j0 + 1)
    row0, row1 = off + i0 * w, off + (i0 + 1) * w

    def tap(i):
        return dr.gather(T.Array3f, tex, i, active)

    top = dr.fma(tap(row0 + j1) - tap(row0 + j0), fx, tap(row0 + j0))
    bot = dr.fma(tap(row1 + j1) - tap(row1 + j0), fx, tap(row1 + j0))
    return dr.fma(bot - top, fy, top)


def _chain(levels: list) -> tuple:
    """The flat device chain (3 floats per node) and its (offset, h, w) tables of `levels`."""
    T = backend.types()
    flat = np.concatenate([np.ascontiguousarray(a, np.float32).ravel() for a in levels])
    offs = np.cumsum([0] + [a.shape[0] * a.shape[1] for a in levels[:-1]])
    info = tuple(
        T.UInt32(np.array(v, np.uint32)) for v in (offs, [a.shape[0] for a in levels], [a.shape[1] for a in levels])
    )
    return T.Float(flat), info


# ---------------------------------------------------------------------------------------------
# Pre-filtering


def _level_size(alpha: float, h0: int, w0: int) -> tuple[int, int]:
    """Nodes of the level of `alpha`: about 8 per lobe width (2 alpha radians), at most the map's."""
    if alpha == 0.0:
        return h0, w0
    w = 1 << max(int(math.ceil(math.log2(8.0 * math.pi / alpha))), int(math.log2(MIN_LEVEL_WIDTH)))
    w = min(w, max(w0, MIN_LEVEL_WIDTH))
    return w // 2 + 1, w


def _source_mips(radiance: np.ndarray) -> list:
    """Box-filtered mips of the map for filtered importance sampling: the map resampled onto
    (2^n + 1, 2^(n+1)) nodes (2^(n+1) >= its width, at most 1024), then halved down to 8 x 16."""
    h0, w0 = radiance.shape[:2]
    w = 1 << min(max(int(math.ceil(math.log2(w0))), 4), 10)
    base = lookup_numpy(radiance, Environment.node_directions(w // 2 + 1, w)).astype(np.float32)
    mips = [base]
    while mips[-1].shape[1] > 16:
        a = mips[-1]
        cols = 0.5 * (a[:, 0::2] + a[:, 1::2])  # node j' at u = (j' + 1/2) / w', between 2j' and 2j'+1
        rows = cols[0::2].copy()  # a [1, 2, 1] / 4 filter along theta, the poles [3, 1] / 4
        rows[1:-1] = 0.25 * cols[1:-2:2] + 0.5 * cols[2:-1:2] + 0.25 * cols[3::2]
        rows[0] = 0.75 * cols[0] + 0.25 * cols[1]
        rows[-1] = 0.75 * cols[-1] + 0.25 * cols[-2]
        mips.append(rows.astype(np.float32))
    return mips


def _radical_inverse(n: int) -> np.ndarray:
    """Van der Corput's base-2 radical inverse of 0 .. n-1 (Hammersley's second coordinate)."""
    i = np.arange(n, dtype=np.uint32)
    out = np.zeros(n)
    scale = 0.5
    for _ in range(32):
        out += (i & 1) * scale
        i >>= 1
        scale *= 0.5
    return out


def _prefilter_level(src, src_info, n_src: int, texel_sr: float, alpha: float, shape) -> np.ndarray:
    """One level: at every node r, the mean of PREFILTER_SAMPLES GGX samples l (n = v = r, pdf
    D(h) / 4), each read at the source mip whose texels hold the sample's solid angle."""
    T = backend.types()
    h, w = shape
    d = Environment.node_directions(h, w).reshape(-1, 3)
    r = [T.Float(d[:, k].astype(np.float32)) for k in range(3)]
    s, t = tangent_frame(r)  # an orthonormal frame (s, t, r) around r
    xi2 = T.Float(_radical_inverse(PREFILTER_SAMPLES).astype(np.float32))
    M, a2 = PREFILTER_SAMPLES, alpha * alpha
    lanes = dr.width(r[0])
    k = dr.zeros(T.UInt32, lanes)  # the sample
    acc = dr.zeros(T.Array3f, lanes)  # the sum of the samples' radiance
    n = dr.zeros(T.Float, lanes)  # the samples above the horizon of r

    def cond(k, acc, n):
        return k < M

    def body(k, acc, n):
        xi1 = (T.Float(k) + 0.5) / M
        e2 = dr.gather(T.Float, xi2, k)
        # GGX half vector around r: tan^2 theta_h = a^2 xi1 / (1 - xi1), phi = 2 pi xi2
        cos2 = (1.0 - xi1) / dr.fma(a2 - 1.0, xi1, 1.0)
        ct = dr.sqrt(cos2)
        st = dr.safe_sqrt(1.0 - cos2)
        sp, cp = dr.sincos(2.0 * math.pi * e2)
        hv = to_view([st * cp, st * sp, ct], s, t, r)
        # l = 2 (r . h) h - r (v = r), and its pdf D(h) / 4
        l_dir = [2.0 * ct * hv[c] - r[c] for c in range(3)]
        nl = 2.0 * ct * ct - 1.0
        ok = nl > 0
        pdf = ggx_d(ct, 1.0 - cos2, alpha) * 0.25
        # the mip whose texel's solid angle is the sample's, 1 / (M pdf)
        lod = 0.5 * dr.log2(dr.maximum(1.0 / (M * dr.maximum(pdf, 1e-30) * texel_sr), 1.0)) + LOD_BIAS
        lod = dr.maximum(lod, 0.0)
        lod = dr.minimum(lod, n_src - 1.0)
        lo = T.UInt32(lod)
        hi = dr.minimum(lo + 1, n_src - 1)
        c0 = _fetch(src, src_info, lo, l_dir, ok)
        c1 = _fetch(src, src_info, hi, l_dir, ok)
        c = dr.fma(c1 - c0, lod - T.Float(lo), c0)
        acc = dr.select(ok, acc + c, acc)
        n = dr.select(ok, n + 1.0, n)
        return k + 1, acc, n

    k, acc, n = dr.while_loop((k, acc, n), cond, body)
    inv = dr.select(n > 0, dr.rcp(dr.maximum(n, 1.0)), 0.0)
    out = acc * inv
    dr.eval(out)
    return np.stack([out[c].numpy() for c in range(3)], axis=-1).reshape(h, w, 3).astype(np.float32)


class Prefiltered:
    """A map's pre-filtered levels on the active backend: ``tex`` (the flat chain), ``info``
    ((offset, h, w) per level, UInt32) and ``levels`` (the numpy levels, one per ALPHAS)."""

    def __init__(self, env: Environment):
        h0, w0 = env.shape
        mips = _source_mips(env.radiance)
        src, src_info = _chain(mips)
        texel_sr = 4.0 * math.pi / (mips[0].shape[0] * mips[0].shape[1])
        levels = [env.radiance]
        for alpha in ALPHAS[1:]:
            levels.append(_prefilter_level(src, src_info, len(mips), texel_sr, alpha, _level_size(alpha, h0, w0)))
        for a in levels:
            a.setflags(write=False)
        self.levels = levels
        self.tex, self.info = _chain(levels)


_PREFILTERED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def prefilter(env: Environment) -> Prefiltered:
    """`env`'s :class:`Prefiltered` levels on the active backend, built on first use and kept
    for the map's lifetime."""
    per_env = _PREFILTERED.setdefault(env, {})
    key = backend.active()
    if key not in per_env:
        per_env[key] = Prefiltered(env)
    return per_env[key]


# ---------------------------------------------------------------------------------------------
# The pass


def _lane_directions(frame: Frame, gb, pix):
    """Per lane (flat pixel index `pix`): the mirror direction in world space (3 Floats), from
    the pixel's normal-depth texel (one fetch)."""
    T = backend.types()
    H, W = frame.shape
    f = frame.camera.focal_px
    n = normal_fetch(gb, pix)
    # the view ray through the pixel centre, v = ((px - W/2) / f, (H/2 - py) / f, 1) / |.|
    v = [(T.Float(pix % W) + 0.5 - 0.5 * W) / f, (0.5 * H - T.Float(pix // W) - 0.5) / f, T.Float(1.0)]
    inv = dr.rsqrt(v[0] * v[0] + v[1] * v[1] + 1.0)
    r = mirror([c * inv for c in v], n)
    # view -> world: the inverse of world_to_view's linear part, then unit length
    m = np.linalg.inv(frame.camera.world_to_view)[:3, :3]
    rw = [sum(float(m[i, k]) * r[k] for k in range(3)) for i in range(3)]
    length = dr.sqrt(rw[0] * rw[0] + rw[1] * rw[1] + rw[2] * rw[2])
    return [dr.select(length > 0, c / dr.maximum(length, 1e-30), 0.0) for c in rw]


def _lane_levels(alpha):
    """The two levels around each lane's alpha and the weight of the upper one."""
    T = backend.types()
    hi = T.UInt32(1)
    for k in range(1, len(ALPHAS) - 1):
        hi = dr.select(alpha > ALPHAS[k], k + 1, hi)
    table = T.Float(np.array(ALPHAS, np.float32))
    a_lo = dr.gather(T.Float, table, hi - 1)
    a_hi = dr.gather(T.Float, table, hi)
    t = dr.clip((alpha - a_lo) / (a_hi - a_lo), 0.0, 1.0)
    return hi - 1, hi, t


def _roughness(frame: Frame):
    """The frame's roughness on the device (a Float per pixel), kept with the frame."""
    T = backend.types()
    return framecache.derived(frame, "roughness", lambda: T.Float(np.array(frame.roughness, np.float32).ravel()))


def _probe_lanes(frame: Frame, pre: Prefiltered, pix):
    """P(r, alpha) of the lanes' pixels `pix` (UInt32): their mirror directions and alphas, the
    two levels around each alpha, blended (Array3f)."""
    T = backend.types()
    d = _lane_directions(frame, framecache.gbuffer(frame), pix)
    alpha = dr.gather(T.Float, _roughness(frame), pix)
    lo, hi, t = _lane_levels(alpha)
    c0 = _fetch(pre.tex, pre.info, lo, d)
    c1 = _fetch(pre.tex, pre.info, hi, d)
    return dr.fma(c1 - c0, t, c0)


def probe_image(frame: Frame, env: Environment) -> np.ndarray:
    """(H, W, 3) float32: P(r, alpha) of `env` at every reflective pixel (0 elsewhere), as the
    pass reads it; untimed (for reports)."""
    T = backend.types()
    pix_np = np.flatnonzero(frame.reflective.ravel()).astype(np.uint32)
    out = np.zeros((frame.shape[0] * frame.shape[1], 3), np.float32)
    if pix_np.size:
        p = _probe_lanes(frame, prefilter(env), T.UInt32(pix_np))
        dr.eval(p)
        out[pix_np] = np.stack([p[c].numpy() for c in range(3)], axis=-1)
    return out.reshape(frame.shape + (3,))


def fallback_pass(frame: Frame, refl: Reflection, env: Environment) -> Reflection:
    """`refl` with what it did not find filled from `env`: ``L + (1 - c) P(r, alpha)`` on every
    reflective pixel with coverage c < 1 (module docstring), in one timed and counted pass
    ``probe``. The probe's radiance (``probe``, 0 where it was not read) and weight ``1 - c``
    (``probe_share``) go into the diagnostics; the coverage stays the screen's."""
    T = backend.types()
    pre = prefilter(env)
    H, W = frame.shape
    pix_np = np.flatnonzero((frame.reflective & (refl.coverage < 1.0)).ravel()).astype(np.uint32)
    probe_img = np.zeros((H * W, 3), np.float32)
    share = np.where(frame.reflective, 1.0 - refl.coverage, 0.0).astype(np.float32)
    radiance = np.array(refl.radiance, dtype=np.float32)
    if pix_np.size:
        # the lanes' screen-space answer, as the method left it
        pix = T.UInt32(pix_np)
        c = T.Float(refl.coverage.ravel()[pix_np].astype(np.float32))
        ssr = [T.Float(radiance.reshape(-1, 3)[pix_np, k]) for k in range(3)]
        timer = PassTimer()
        with timer.section(PROBE_PASS):
            p = _probe_lanes(frame, pre, pix)
            blended = [dr.fma(1.0 - c, p[k], ssr[k]) for k in range(3)]  # L_ssr + (1 - c) P
            dr.eval(p, *blended)
        probe_img[pix_np] = np.stack([p[k].numpy() for k in range(3)], axis=-1)
        radiance.reshape(-1, 3)[pix_np] = np.stack([v.numpy() for v in blended], axis=-1)
        _record(refl, timer, int(pix_np.size))
    diag = refl.diagnostics
    diag["probe"] = probe_img.reshape(H, W, 3)
    diag["probe_share"] = share
    diag["fallback"] = env.source
    return Reflection(radiance, refl.coverage, refl.timings_ms, diag)


def _record(refl: Reflection, timer: PassTimer, lanes: int) -> None:
    """The probe pass's time and work into `refl` (in place)."""
    refl.timings_ms[PROBE_PASS] = timer.exec_ms[PROBE_PASS]
    diag = refl.diagnostics
    for key in ("compile_ms", "wall_ms", "kernels"):
        if key in diag:
            diag[key][PROBE_PASS] = getattr(timer, key)[PROBE_PASS]
    if "passes" in diag:
        diag["passes"] = [*diag["passes"], PROBE_PASS]
    # per lane: the map's 8 texels and the roughness (other), the normal-depth texel (normal)
    row = {"fetches_other": (FETCHES_PER_LOOKUP + 1) * lanes, "fetches_normal": lanes}
    row["fetches"] = sum(row.values())
    if "work_passes" in diag:
        diag["work_passes"] = {**diag["work_passes"], PROBE_PASS: row}
    if "work" in diag:
        work = dict(diag["work"])
        for key, v in row.items():
            work[key] = work.get(key, 0) + v
        diag["work"] = work
