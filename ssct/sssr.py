"""Stochastic screen-space reflections (Stachowiak 2015; AMD FidelityFX SSSR).

Passes (keys of ``Reflection.timings_ms``): ``hiz``, ``ray_setup``, ``hiz_trace``,
``fallback_march``, ``resolve``.

1. **Rays** (``ray_setup``): each traced pixel draws ``rays_per_pixel`` GGX-VNDF
   half-vectors (``ssct.sampling``, stratified, seeded) and reflects the view
   direction about them; a mirror pixel (alpha = 0) traces one ray, its mirror ray.
   Pixels with alpha >= ``roughness_threshold`` trace nothing (FidelityFX falls back to
   an environment map there; the harness has none, so they stay black).
2. **Tracing**: as SSCT (``ssct.trace``): Hi-Z traversal for rays moving away from the
   camera, the fallback (``fallback_mode``: the closest-depth traversal, or the linear march)
   for the others (``fallback_epsilon``; on a frame with glossy pixels the fallback's lanes are
   grouped by screen direction first, ``raysetup.coherent_order``), SSCT's hit validation
   (``ssct.validate``). A traversal hit that validation rejects is marched again by the
   fallback: a ray leaving its surface at a low elevation (the lobe's grazing part, which
   a mirror ray rarely takes) descends onto that surface's own pixels in the traversal. A valid hit's radiance is the colour buffer at its pixel.
3. **Resolve** (``resolve``): per pixel p the ratio estimator over its own rays k,
   ``sum_k w_k V_k L_k / sum_k w_k`` with ``w_k = f cos / pdf = G1(l_k)``
   (``ssct.sampling``), V the hit's validity times fades; coverage
   ``sum_k w_k V_k / sum_k w_k``. Misses keep their weight (L = 0).
   With ``resolve_samples`` > 0 and ``resolve_radius`` > 0 (Stachowiak's ray reuse), p
   also takes every ray m of up to ``resolve_samples`` neighbours i drawn in a disc of
   that radius (pixels): its direction from p's own position ``l = normalize(Y_m - X_p)``
   (Y_m the hit point; a miss keeps its own direction, at infinity), weighted
   ``w = f_p(l) cos / pdf_i(l_m)``: p's BRDF times cosine for that direction (F
   constant, D G1(v) G1(l) / (4 v.n)) over the density with which i drew the ray. A
   neighbour counts only on a surface facing the same way (normals within
   ``RESOLVE_NORMAL_COS``) and where p is rough enough for its BRDF to be evaluated
   (alpha >= ``RESOLVE_MIN_ALPHA``; below that only p's own rays count).
"""

from __future__ import annotations

import dataclasses
import math

import drjit as dr
import numpy as np

from . import backend, raysetup, sampling, trace, validate
from .buffers import color_fetch, normal_fetch
from .frame import Frame, Reflection
from .framecache import derived, gbuffer, lane_alpha, lanes
from .output import empty, finish
from .timing import PassTimer
from .work import Work, add_counts, lane_arrays, lane_count

#: Below this alpha a pixel's BRDF is too peaked to weight other pixels' rays with in float32.
RESOLVE_MIN_ALPHA = 1e-2
#: A neighbour's rays are reused only where its normal is within this cosine of the pixel's.
RESOLVE_NORMAL_COS = 0.9


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sample_directions(gb, ray_pixel, ray_index, alpha, settings, f):
    """View-space reflected directions of the rays, their weights G1(l), densities and
    whether each is above the surface (traced)."""
    T = backend.types()
    W, H = gb.width, gb.height
    z = dr.gather(T.Float, gb.depth, ray_pixel)
    px = T.Float(ray_pixel % W) + 0.5
    py = T.Float(ray_pixel // W) + 0.5
    x = (px - 0.5 * W) * z / f
    y = (0.5 * H - py) * z / f
    inv_len = dr.rsqrt(dr.maximum(x * x + y * y + z * z, 1e-30))
    v = [x * inv_len, y * inv_len, z * inv_len]  # from the camera into the scene
    n = normal_fetch(gb, ray_pixel)  # from the pixel's normal-depth texel
    t, b = sampling.tangent_frame(n)
    wo = sampling.to_local([-v[0], -v[1], -v[2]], t, b, n)  # towards the camera
    glossy = alpha > 0
    ok_view = wo[2] > 0
    u1, u2 = sampling.stratified2(ray_pixel, ray_index, settings.rays_per_pixel, settings.seed)
    a = dr.select(glossy, alpha, 1.0)
    h_loc = sampling.sample_vndf([wo[0], wo[1], dr.maximum(wo[2], 1e-6)], a, u1, u2)
    h = sampling.to_view(h_loc, t, b, n)
    # alpha = 0: the mirror ray, the same expression as raysetup.setup's
    h = [dr.select(glossy, h[k], n[k]) for k in range(3)]
    vh = _dot(v, h)
    r = [v[k] - 2.0 * vh * h[k] for k in range(3)]
    r_len = dr.sqrt(_dot(r, r))
    r = [dr.select(r_len > 0, c / r_len, 0.0) for c in r]
    l_loc = sampling.to_local(r, t, b, n)
    cos_l = l_loc[2]
    sin2_l = l_loc[0] * l_loc[0] + l_loc[1] * l_loc[1]
    above = cos_l > 0
    w = dr.select(glossy, sampling.smith_g1(cos_l, sin2_l, a), dr.select(above, 1.0, 0.0))
    # pdf(l) = G1(wo) D(h) / (4 wo.z)
    cos_v = dr.maximum(wo[2], 1e-6)
    g1v = sampling.smith_g1(cos_v, wo[0] * wo[0] + wo[1] * wo[1], a)
    d = sampling.ggx_d(h_loc[2], h_loc[0] * h_loc[0] + h_loc[1] * h_loc[1], a)
    pdf = dr.select(glossy, g1v * d / (4.0 * cos_v), 0.0)
    ok = above & ok_view & (w > 0)
    return r, dr.select(ok, w, 0.0), dr.select(ok, pdf, 0.0), ok


def ray_buffer(w, v, L, pdf, Y, d) -> dict:
    """The resolve's per-ray buffer in three packets of 4 floats per ray, so that a reused ray
    is 3 packet gathers instead of 12 gathers: ``vL`` (validity v, radiance L), ``Ypdf`` (hit
    point Y in view space, density pdf) and ``dw`` (direction d, own weight w)."""
    T = backend.types()
    return {
        "vL": dr.ravel(T.Array4f(v, *L)),
        "Ypdf": dr.ravel(T.Array4f(*Y, pdf)),
        "dw": dr.ravel(T.Array4f(*d, w)),
    }


def _ray(rd, key, m):
    """Packet `key` of ray m (:func:`ray_buffer`)."""
    return dr.gather(backend.types().Array4f, rd[key], m)


def _accumulate(vl, w, sum_w, sum_wv, sum_r, sum_g, sum_b):
    """Add a ray's radiance and validity (its packet ``vL``) to a pixel's ratio-estimator sums
    with weight w."""
    return (
        sum_w + w,
        sum_wv + w * vl[0],
        sum_r + w * vl[1],
        sum_g + w * vl[2],
        sum_b + w * vl[3],
    )


@dr.syntax
def _resolve(gb, lane_pixel, lane_alpha, start_full, count_full, rd, f, n_neighbours: int, radius: float, seed: int):
    """Ratio estimator per pixel lane over its own rays and (do_resolve) its neighbours'.

    Returns (radiance, coverage, work): `work` counts per lane the neighbours drawn inside
    the frame (``inside``, each 2 table fetches and its normal-depth texel) and the neighbour rays reused
    (``resolve_reuse``, each 3 ray-buffer packets), as loop state."""
    T = backend.types()
    W, H = gb.width, gb.height
    start = dr.gather(T.UInt32, start_full, lane_pixel)
    count = dr.gather(T.UInt32, count_full, lane_pixel)
    sum_w = T.Float(0.0)
    sum_wv = T.Float(0.0)
    sum_r, sum_g, sum_b = T.Float(0.0), T.Float(0.0), T.Float(0.0)
    k = T.UInt32(0)
    n_inside, n_reuse = T.UInt32(0), T.UInt32(0)
    while k < count:
        m = start + k
        sum_w, sum_wv, sum_r, sum_g, sum_b = _accumulate(
            _ray(rd, "vL", m), _ray(rd, "dw", m)[3], sum_w, sum_wv, sum_r, sum_g, sum_b
        )
        k += 1

    if n_neighbours > 0:
        # ---- the pixel's own frame, view direction and BRDF constants -----------
        z = dr.gather(T.Float, gb.depth, lane_pixel)
        px = T.Float(lane_pixel % W) + 0.5
        py = T.Float(lane_pixel // W) + 0.5
        xp = [(px - 0.5 * W) * z / f, (0.5 * H - py) * z / f, z]
        inv_len = dr.rsqrt(dr.maximum(_dot(xp, xp), 1e-30))
        n = normal_fetch(gb, lane_pixel)  # from the pixel's normal-depth texel
        t, b = sampling.tangent_frame(n)
        wo = sampling.to_local([-xp[0] * inv_len, -xp[1] * inv_len, -xp[2] * inv_len], t, b, n)
        cos_v = dr.maximum(wo[2], 1e-6)
        a = dr.maximum(lane_alpha, RESOLVE_MIN_ALPHA)
        g1v = sampling.smith_g1(cos_v, wo[0] * wo[0] + wo[1] * wo[1], a)
        brdf_scale = g1v / (4.0 * cos_v)
        reuse = (lane_alpha >= RESOLVE_MIN_ALPHA) & (wo[2] > 0)
        j = T.UInt32(0)
        while reuse & (j < n_neighbours):
            u1, u2 = sampling.uniform2(lane_pixel, j, seed, stream=1)
            rad = radius * dr.sqrt(u1)
            s, c = dr.sincos(2.0 * math.pi * u2)
            ox = T.Int32(dr.floor(rad * c + 0.5))
            oy = T.Int32(dr.floor(rad * s + 0.5))
            qx = T.Int32(lane_pixel % W) + ox
            qy = T.Int32(lane_pixel // W) + oy
            inside = (qx >= 0) & (qx < W) & (qy >= 0) & (qy < H) & ((ox != 0) | (oy != 0))
            q = T.UInt32(dr.select(inside, qy * W + qx, 0))
            q_count = dr.gather(T.UInt32, count_full, q, inside)
            q_start = dr.gather(T.UInt32, start_full, q, inside)
            nq = normal_fetch(gb, q, inside)  # from the neighbour's normal-depth texel
            use = inside & (q_count > 0) & (_dot(n, nq) >= RESOLVE_NORMAL_COS)
            n_inside += dr.select(inside, T.UInt32(1), T.UInt32(0))
            i = T.UInt32(0)
            while use & (i < q_count):
                m = q_start + i
                vl, ypdf, dw = _ray(rd, "vL", m), _ray(rd, "Ypdf", m), _ray(rd, "dw", m)
                pdf = ypdf[3]
                hitm = vl[0] > 0
                y = [ypdf[e] for e in range(3)]
                dm = [dw[e] for e in range(3)]
                d = [dr.select(hitm, y[e] - xp[e], dm[e]) for e in range(3)]
                dl = dr.sqrt(_dot(d, d))
                d = [dr.select(dl > 0, d[e] / dr.maximum(dl, 1e-30), 0.0) for e in range(3)]
                ll = sampling.to_local(d, t, b, n)
                hh = [wo[e] + ll[e] for e in range(3)]
                hl = dr.sqrt(_dot(hh, hh))
                hh = [dr.select(hl > 0, hh[e] / dr.maximum(hl, 1e-30), 0.0) for e in range(3)]
                dd = sampling.ggx_d(hh[2], hh[0] * hh[0] + hh[1] * hh[1], a)
                g1l = sampling.smith_g1(ll[2], ll[0] * ll[0] + ll[1] * ll[1], a)
                w = dr.select((pdf > 0) & (ll[2] > 0), dd * brdf_scale * g1l / dr.maximum(pdf, 1e-30), 0.0)
                w = dr.select(dr.isfinite(w), w, 0.0)
                sum_w, sum_wv, sum_r, sum_g, sum_b = _accumulate(vl, w, sum_w, sum_wv, sum_r, sum_g, sum_b)
                n_reuse += 1
                i += 1
            j += 1

    inv = dr.select(sum_w > 0, dr.rcp(dr.maximum(sum_w, 1e-30)), 0.0)
    coverage = dr.clip(sum_wv * inv, 0.0, 1.0)
    return [sum_r * inv, sum_g * inv, sum_b * inv], coverage, {"inside": n_inside, "resolve_reuse": n_reuse}


def resolve_counts(n_pixels: int, n_rays: int, n_neighbours: int, lane_work: dict) -> list:
    """The resolve's work (``ssct.work``) beside its validation, as (counter, int or per-lane
    array) pairs: per pixel its ray table (start, count: 2 fetches) and per own ray its
    packets ``vL`` and ``dw`` (2, :func:`ray_buffer`); with neighbours, per pixel its depth and
    normal-depth texel, per neighbour inside the frame its table and normal-depth texel
    (2 + 1), per reused ray its three packets (3)."""
    inside, reuse = lane_work["inside"], lane_work["resolve_reuse"]
    out = [
        ("fetches_other", 2 * n_pixels + 2 * n_rays),
        ("fetches_other", 2 * inside + 3 * reuse),
        ("fetches_normal", inside),
        ("resolve_reuse", reuse),
    ]
    if n_neighbours > 0:
        out += [("fetches_depth", n_pixels), ("fetches_normal", n_pixels)]
    return out


@dataclasses.dataclass
class RayLayout:
    """Where each pixel's rays sit among the traced rays: a function of the frame, the ray count
    and the roughness threshold alone, so it is built once per frame and setting
    (``ssct.framecache.derived``), like the G-buffer an engine uploads once."""

    count: np.ndarray  #: (lanes,) uint32 rays of each pixel (0: past the threshold, 1: a mirror)
    n_rays: int
    ray_pixel: object  #: UInt32 (rays,) flat pixel index of each ray's origin
    ray_alpha: object  #: Float (rays,) its pixel's alpha
    ray_index: object  #: UInt32 (rays,) the ray's number among its pixel's rays
    start_full: object  #: UInt32 (H * W,) first ray of each pixel (0 off the lanes)
    count_full: object  #: UInt32 (H * W,) rays of each pixel
    first: object  #: UInt32 (lanes,) index of each pixel's first ray
    has: object  #: Bool (lanes,) the pixel traces at least one ray

    @classmethod
    def of(cls, frame: Frame, settings) -> RayLayout:
        T = backend.types()
        H, W = frame.shape
        idx_np, _ = lanes(frame)
        alpha, _ = lane_alpha(frame)
        traced = alpha < settings.roughness_threshold
        count = np.where(traced, np.where(alpha > 0, settings.rays_per_pixel, 1), 0).astype(np.uint32)
        n_rays = int(count.sum())
        start = np.zeros_like(count)
        start[1:] = np.cumsum(count)[:-1]
        owner = np.repeat(np.arange(idx_np.size), count)
        ray_index = (np.arange(n_rays) - start[owner]).astype(np.uint32)
        start_full = np.zeros(H * W, np.uint32)
        count_full = np.zeros(H * W, np.uint32)
        start_full[idx_np], count_full[idx_np] = start, count
        return cls(
            count,
            n_rays,
            T.UInt32(idx_np[owner]),
            T.Float(alpha[owner].astype(np.float32)),
            T.UInt32(ray_index),
            T.UInt32(start_full),
            T.UInt32(count_full),
            T.UInt32(start),
            T.Bool(count > 0),
        )


def run_sssr(frame: Frame, settings) -> Reflection:
    """Stochastic SSR on one frame (see the module docstring)."""
    T = backend.types()
    timer = PassTimer()
    idx_np, idx = lanes(frame)
    lay = derived(
        frame,
        ("sssr rays", settings.rays_per_pixel, settings.roughness_threshold),
        lambda: RayLayout.of(frame, settings),
    )
    count_np, n_rays = lay.count, lay.n_rays
    if idx_np.size == 0 or n_rays == 0:
        return empty(frame, timer, "sssr")

    gb = gbuffer(frame)
    cam = gb.camera_constants(frame)
    f = cam["f"]

    work = Work()
    with timer.section("hiz"):
        pyr = trace.build_pyramid(gb, settings, fallback=True, work=work)

    with timer.section("ray_setup"):
        ray_pixel, ray_alpha = lay.ray_pixel, lay.ray_alpha
        r, w, pdf, ok = _sample_directions(gb, ray_pixel, lay.ray_index, ray_alpha, settings, f)
        rays = raysetup.setup_dirs(gb, ray_pixel, cam, r)
        rays.degenerate = rays.degenerate | ~ok  # rays below the surface are not traced
        rays.t_end = dr.select(rays.degenerate, 0.0, rays.t_end)
        dr.eval(
            *r,
            w,
            pdf,
            ok,
            rays.x0,
            rays.y0,
            rays.q0,
            rays.dx,
            rays.dy,
            rays.dq,
            rays.t_end,
            rays.r_z,
            rays.rx,
            rays.ry,
            rays.degenerate,
        )
    # per ray: depth and normal (the sampling frame), depth again (raysetup.setup_dirs)
    work.add_all("ray_setup", {"rays": [n_rays], "fetches_depth": [2 * n_rays], "fetches_normal": [n_rays]})

    tr = trace.hybrid_trace(
        gb,
        pyr,
        rays,
        settings,
        f,
        epsilon=settings.fallback_epsilon,
        fallback=True,
        timer=timer,
        work=work,
        coherent_fallback=bool((count_np > 1).any()),  # stochastic rays: march them grouped by direction
    )
    iterations, path = tr.iterations, tr.path
    n_facing, n_retry = tr.n_facing, tr.n_retry

    counts = {}
    with timer.section("resolve"):
        hit = tr.validated(gb, rays, settings, f, counts)
        vis = dr.select(hit.valid, hit.weight, 0.0)
        texel = color_fetch(gb, hit.pixel, hit.valid)  # the colour target, one fetch
        col = [dr.select(hit.valid, texel[k] * vis, 0.0) for k in range(3)]
        add_counts(counts, "fetches_color", lane_count(hit.valid))
        # the hit point in view space (resolve: its direction from a neighbour)
        _, _, qh = rays.point(hit.distance)
        zh = dr.select(hit.valid & (qh > 0), dr.rcp(dr.maximum(qh, 1e-30)), 0.0)
        yv = validate.view_point(gb, hit.x, hit.y, zh, f)
        rd = ray_buffer(w, vis, col, pdf, yv, r)
        dr.eval(*rd.values(), *lane_arrays(counts))
        lane_pixel = idx
        n_neighbours = settings.resolve_samples if settings.resolve_radius > 0 else 0
        radiance, coverage, lane_work = _resolve(
            gb,
            lane_pixel,
            lane_alpha(frame)[1],
            lay.start_full,
            lay.count_full,
            rd,
            f,
            n_neighbours,
            float(settings.resolve_radius),
            settings.seed,
        )
        dr.eval(*radiance, coverage, *lane_work.values())
    work.add_all("resolve", counts)
    for key, value in resolve_counts(int(idx_np.size), n_rays, n_neighbours, lane_work):
        work.add("resolve", key, value)

    # diagnostics of each pixel's first ray (a mirror pixel's only ray, its mirror ray)
    first, has = lay.first, lay.has
    first_valid = dr.gather(T.Bool, hit.valid, first, has) & has
    glossy_np = count_np > 1

    def hit_px():
        hx = dr.select(first_valid, dr.gather(T.Float, hit.x, first, has), np.nan)
        hy = dr.select(first_valid, dr.gather(T.Float, hit.y, first, has), np.nan)
        if settings.mirror_hits and glossy_np.any():
            # hit_px is the mirror ray's hit (the contract's diagnostics, as the other methods
            # report it): glossy pixels trace it too, untimed and outside the estimate, when
            # the map is first read (ssct.diagnostics)
            lanes_np = np.flatnonzero(glossy_np).astype(np.uint32)
            mrays = raysetup.setup(gb, T.UInt32(idx_np[lanes_np]), cam)
            mtr = trace.hybrid_trace(gb, pyr, mrays, settings, f, epsilon=settings.fallback_epsilon, fallback=True)
            mh = mtr.validated(gb, mrays, settings, f)
            glossy_lanes = T.UInt32(lanes_np)
            dr.scatter(hx, dr.select(mh.valid, mh.x, np.nan), glossy_lanes)
            dr.scatter(hy, dr.select(mh.valid, mh.y, np.nan), glossy_lanes)
        return [hx, hy]

    diag = {
        "method": "sssr",
        "rays": n_rays,
        "pixels": int(idx_np.size),
        "rays_per_pixel": settings.rays_per_pixel,
        "camera_facing_rays": n_facing,
        "fallback_rays": n_facing + n_retry,
        "retried_rays": n_retry,
        "unfinished": tr.unfinished,
        "hits": int(dr.count(hit.valid)[0]),
        **work.diagnostics(),
    }
    maps = {
        "path": (dr.select(has, dr.gather(T.UInt32, path, first, has), 0), np.int8),
        "iterations": (dr.select(has, dr.gather(T.UInt32, iterations, first, has), 0), np.uint32),
        "hit_px": (hit_px, np.float32),
    }
    return finish(frame, timer, idx, radiance, coverage, diag, maps)
