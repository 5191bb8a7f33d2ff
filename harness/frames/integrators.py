"""The reflection-only reference integrator and the pixel-centre renderer.

``ssr_reflection`` is a Python ``mi.SamplingIntegrator`` that, at the surface a
camera ray hits, samples **only** the glossy/delta reflection lobe of its BSDF
(a ``BSDFContext`` component mask) and returns the lobe-weighted radiance:

* ``mode='reflection'``: the lobe integral of the radiance arriving from the
  surface each reflected ray hits, that radiance being emission + direct light,
  i.e. exactly what the colour buffer (Mitsuba's ``direct`` integrator) holds
  there: the shading of the secondary hit is delegated to a ``direct``
  integrator. A reflected ray that misses the scene brings the environment's radiance
  (``scene.environment()``: an ``envmap`` or ``constant`` emitter; 0 without one). The emission
  of a hit area light is estimated with MIS (power heuristic) of lobe sampling
  and area-light sampling from the primary hit: 4-20x less relMSE where lights
  are reflected than lobe sampling alone; delta lights are never "hit" by a
  reflected ray, so they are not sampled there, and the environment is found by
  lobe sampling alone (a miss). Validated
  against ``path``: within 0.06 % of max_depth 3 minus 1 on a conductor floor
  at 4096 spp (tests/test_references.py checks 1 % at 256 spp).
  ``include_emitters=False`` drops the emission of the secondary hit (used to
  validate against ``path`` max_depth 3 minus 2).
* ``mode='white'``: the lobe weight alone, i.e. the directional albedo E(x) of
  the lobe (white, uniform incident radiance).
* ``mode='oracle'``: the same integral, but the radiance of a secondary hit is
  the colour buffer at the hit's pixel (nearest pixel of its projection) when
  the hit is visible on screen (inside the frame, in front of the near plane,
  and its view depth agrees with the depth buffer at that pixel within
  ``depth_tolerance`` relative, the buffer's depth being extrapolated along
  the pixel's tangent plane so slanted surfaces pass), else 0: the limit of a
  method whose estimate counts what it does not find on screen as 0 (the
  *masked* oracle). It is not a bound on every screen-space method: one that
  renormalises what it found (a ratio estimator) beats it, see ``'visible'``.
  Where the surfaces hit are diffuse it can only lose energy against
  ``reflection``; where they are glossy the colour buffer holds their radiance
  towards the camera, not towards the reflecting point, so there it may also
  be brighter.
* ``mode='visible'``: the lobe weight of the samples whose hit is visible on
  screen (the oracle's test), i.e. the oracle with the colour buffer replaced
  by 1. With the same seed it draws exactly the oracle's lobe directions, so
  ``oracle / visible`` is, per pixel, the lobe average of the colour buffer
  over the part of the lobe that reaches the screen, and ``oracle / visible *
  white`` the **ratio-estimator oracle** (``References.ratio_oracle`` in
  :mod:`harness.frames.cache`): the limit of a method that renormalises what it
  found to the whole lobe. ``visible <= white`` per pixel and channel.
* ``mode='escape'``: the lobe weight of the samples whose reflected ray leaves the scene (the
  environment's share of the lobe: ``white`` with every hit counted 0). With the same seed it
  draws the very directions of ``white``, ``oracle`` and ``visible``, so ``visible + escape <=
  white``; the rest of the lobe is hidden on screen or off the frame.

A pixel whose BSDF has no glossy or delta reflection lobe (sky, diffuse surfaces, an area light
the camera sees with its default diffuse BSDF) is not sampled: 0 in every mode, as the G-buffer
has it not ``reflective``. An area light with a glossy BSDF of its own is reflective, and its
reflection is defined: sampling the light from a point in its own plane gives a pdf near 1e20,
whose square the power heuristic takes in ratio form (tests/test_references_emitters.py checks
both against ``path``).

All reference images are rendered by :func:`render_pixel_centres`, which casts
the primary rays through the **exact pixel centres** (no film, no filter, no
jitter), ``spp`` lobe samples per pixel, in batches of lanes with a seeded
``independent`` sampler, and averages per pixel. Same seed => same lobe
directions in every mode, so reflection, white, oracle and visible are correlated
(their differences have less noise than each of them); white, oracle and visible
draw nothing but the lobe sample, so theirs are the very same directions.
"""

from __future__ import annotations

import numpy as np

from harness.errors import HarnessError

__all__ = [
    "INTEGRATOR_VERSION",
    "MODES",
    "SCREEN_MODES",
    "DEFAULT_DEPTH_TOLERANCE",
    "register",
    "make_integrator",
    "pixel_centre_rays",
    "render_pixel_centres",
    "batch_seed",
    "check_pixels",
]

#: Bump whenever anything here changes what a reference image contains.
#: ssr_reflection-3: mode 'visible' (the lobe weight the oracle's screen test passes).
#: ssr_reflection-4: a reflected ray that misses brings the environment (mode 'reflection').
INTEGRATOR_VERSION = "ssr_reflection-4"
MODES = ("reflection", "white", "oracle", "visible", "escape")
#: The modes that read the screen of a Frame (``set_oracle_frame``).
SCREEN_MODES = ("oracle", "visible")
#: Oracle visibility: |z_hit - z_buffer| <= tol * z (z_buffer extrapolated along the pixel's tangent plane).
DEFAULT_DEPTH_TOLERANCE = 1e-2
#: Lanes per batch of the pixel-centre renderer (fixed: results depend on the batching).
BATCH_LANES = 1 << 21

_classes: dict[str, type] = {}


def _lobes(mi):
    return mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DeltaReflection


def _power(a, b):
    """Power-heuristic MIS weight of a strategy with pdf a against one with pdf b. A pdf whose
    square overflows float32 (an area light sampled from a point in its own plane: ~1e20) takes
    the ratio form 1 / (1 + (b/a)^2) rather than inf/inf = NaN; elsewhere the plain form, bit
    for bit."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render

    a2, b2 = a * a, b * b
    w = dr.select(a2 > 0, a2 / (a2 + b2), 0.0)
    big = (a > 0) & (dr.isinf(a2) | dr.isinf(b2))
    w = dr.select(big, 1.0 / (1.0 + dr.square(b / a)), w)
    return dr.select(dr.isfinite(w), w, 0.0)


def _integrator_class():
    """The integrator class for the active variant (Mitsuba's base classes are per variant); the
    work of its methods is in the module-level functions below."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    variant = mi.variant()
    if variant in _classes:
        return _classes[variant]

    class ReflectionIntegrator(mi.SamplingIntegrator):
        """See the module docstring. Properties: mode, include_emitters, depth_tolerance."""

        def __init__(self, props):
            super().__init__(props)
            self.mode = props.get("mode", "reflection")
            if self.mode not in MODES:
                raise ValueError(f"ssr_reflection: unknown mode {self.mode!r}; use one of {MODES}")
            self.include_emitters = bool(props.get("include_emitters", True))
            self.depth_tolerance = float(props.get("depth_tolerance", DEFAULT_DEPTH_TOLERANCE))
            self._direct = mi.load_dict({"type": "direct"}) if self.mode == "reflection" else None
            self._oracle = None

        def set_oracle_frame(self, frame) -> None:
            """Give the oracle the screen it may read (an ssct.Frame)."""
            self._oracle = _oracle_screen(frame)

        def sample(self, scene, sampler, ray, _medium=None, active=True):
            return _sample(self, scene, sampler, ray, active)

        def aov_names(self):
            return []

        def to_string(self):
            return f"ReflectionIntegrator[mode={self.mode}, include_emitters={self.include_emitters}]"

    mi.register_integrator("ssr_reflection", lambda props: ReflectionIntegrator(props))
    _classes[variant] = ReflectionIntegrator
    return ReflectionIntegrator


def _oracle_screen(frame) -> dict:
    """What the oracle reads of a Frame: camera, world-to-view and the colour, depth and normal buffers."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    cam = frame.camera
    return {
        "W": cam.width,
        "H": cam.height,
        "f": cam.focal_px,
        "near": cam.near,
        "V": np.asarray(cam.world_to_view, dtype=np.float64),
        "color": mi.Float(np.ascontiguousarray(frame.color, dtype=np.float32).ravel().copy()),
        "depth": mi.Float(np.ascontiguousarray(frame.depth, dtype=np.float32).ravel().copy()),
        "normal": mi.Float(np.ascontiguousarray(frame.normal, dtype=np.float32).ravel().copy()),
    }


def _screen_radiance(o: dict | None, tol: float, p, active):
    """(the colour buffer at the pixel of the world point ``p`` where it is visible on screen, else 0;
    whether it is visible)."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    if o is None:
        raise RuntimeError(f"ssr_reflection modes {SCREEN_MODES} need set_oracle_frame(frame) first")
    V = o["V"]
    row = lambda r: (mi.ScalarVector3f(*[float(x) for x in V[r, :3]]), float(V[r, 3]))
    (r0, t0), (r1, t1), (r2, t2) = row(0), row(1), row(2)
    x, y, z = dr.dot(r0, p) + t0, dr.dot(r1, p) + t1, dr.dot(r2, p) + t2
    W, H, f = o["W"], o["H"], o["f"]
    front = active & (z > o["near"])
    zs = dr.select(front, z, 1.0)
    px, py = W / 2 + f * x / zs, H / 2 - f * y / zs
    inside = front & (px >= 0) & (px < W) & (py >= 0) & (py < H)
    ix = mi.UInt32(dr.clip(dr.floor(px), 0, W - 1))
    iy = mi.UInt32(dr.clip(dr.floor(py), 0, H - 1))
    idx = iy * W + ix
    d = dr.gather(mi.Float, o["depth"], idx, inside)
    n = dr.gather(mi.Vector3f, o["normal"], idx, inside)
    # view point of the pixel centre and the ray through the hit's sub-pixel position (z = 1)
    c = mi.Vector3f((mi.Float(ix) + 0.5 - W / 2) / f, (H / 2 - mi.Float(iy) - 0.5) / f, 1.0) * d
    q = mi.Vector3f((px - W / 2) / f, (H / 2 - py) / f, 1.0)
    z_plane = dr.dot(n, c) / dr.dot(n, q)  # depth of the pixel's tangent plane along q
    same = (dr.abs(z - d) <= tol * d) | (dr.abs(z - z_plane) <= tol * z)
    vis = inside & dr.isfinite(d) & same
    L = dr.gather(mi.Color3f, o["color"], idx, vis)
    return dr.select(vis, L, 0.0), vis


def _sample(integ, scene, sampler, ray, active):
    """``ReflectionIntegrator.sample``: one lobe sample per lane, (value, valid, aovs)."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    ray = mi.Ray3f(ray)
    si = scene.ray_intersect(ray, active)
    bsdf = si.bsdf(ray)
    # a pixel whose BSDF has no reflection lobe (a diffuse area light seen by the camera) is not
    # reflective (the G-buffer's definition): 0 in every mode, never a sample of another lobe
    valid = active & si.is_valid() & ((bsdf.flags() & int(_lobes(mi))) != 0)
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, _lobes(mi))
    bs, w = bsdf.sample(ctx, si, sampler.next_1d(valid), sampler.next_2d(valid), valid)
    ok = valid & (bs.pdf > 0) & (dr.max(w) > 0) & dr.all(dr.isfinite(w))
    if integ.mode == "white":
        return dr.select(ok, w, 0.0), valid, []
    ray2 = si.spawn_ray(si.to_world(bs.wo))
    si2 = scene.ray_intersect(ray2, ok)
    hit = ok & si2.is_valid()
    if integ.mode == "escape":
        return dr.select(ok & ~si2.is_valid(), w, 0.0), valid, []
    if integ.mode in SCREEN_MODES:
        L, vis = _screen_radiance(integ._oracle, integ.depth_tolerance, si2.p, hit)
        if integ.mode == "visible":
            return dr.select(ok & vis, w, 0.0), valid, []
        return dr.select(ok, w * L, 0.0), valid, []
    # radiance leaving the secondary hit towards si, as the colour buffer defines it (direct)
    L, _, _ = integ._direct.sample(scene, sampler, mi.RayDifferential3f(ray2), None, hit)
    em = dr.select(hit, si2.emitter(scene).eval(si2, hit), 0.0)
    result = dr.select(hit, w * (mi.Color3f(L) - em), 0.0)
    env = scene.environment()
    if env is not None:
        # a reflected ray that leaves the scene sees the environment (lobe sampling alone)
        miss = ok & ~si2.is_valid()
        result += dr.select(miss, w * env.eval(si2, miss), 0.0)
    if integ.include_emitters:
        lobe, light = _emitter_terms(scene, sampler, si, si2, bsdf, ctx, bs, w, em, hit, valid)
        result += lobe  # added one after the other, as ever (float sums do not reassociate)
        result += light
    return dr.select(valid, result, 0.0), valid, []


def _emitter_terms(scene, sampler, si, si2, bsdf, ctx, bs, w, em, hit, valid):
    """Emission of the surface hit, MIS (power heuristic) of lobe sampling and area-light sampling:
    the (lobe-sampled, light-sampled) terms."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
    ds = mi.DirectionSample3f(scene, si2, si)
    p_em = scene.pdf_emitter_direction(si, ds, hit & ~delta)
    lobe = dr.select(hit, w * em * dr.select(delta, 1.0, _power(bs.pdf, p_em)), 0.0)
    ds_e, we = scene.sample_emitter_direction(si, sampler.next_2d(valid), True, valid)
    surf = valid & (ds_e.pdf > 0) & ~ds_e.delta & mi.has_flag(ds_e.emitter.flags(), mi.EmitterFlags.Surface)
    wo = si.to_local(ds_e.d)
    f = bsdf.eval(ctx, si, wo, surf)
    pb = bsdf.pdf(ctx, si, wo, surf)
    return lobe, dr.select(surf, f * we * _power(ds_e.pdf, pb), 0.0)


def register() -> None:
    """Register ``ssr_reflection`` with Mitsuba for the active variant (idempotent)."""
    _integrator_class()


def make_integrator(
    mode: str = "reflection",
    *,
    include_emitters: bool = True,
    frame=None,
    depth_tolerance: float = DEFAULT_DEPTH_TOLERANCE,
):
    """An ``ssr_reflection`` integrator; ``frame`` (ssct.Frame) is required for the modes that
    read the screen (:data:`SCREEN_MODES`: 'oracle', 'visible')."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    register()
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; use one of {MODES}")
    integ = mi.load_dict(
        {
            "type": "ssr_reflection",
            "mode": mode,
            "include_emitters": include_emitters,
            "depth_tolerance": float(depth_tolerance),
        }
    )
    if mode in SCREEN_MODES:
        if frame is None:
            raise ValueError(f"mode={mode!r} needs the frame whose screen it reads")
        integ.set_oracle_frame(frame)
    return integ


def film_size(sensor) -> tuple[int, int]:
    film = sensor.film()
    size, crop = tuple(int(v) for v in film.size()), tuple(int(v) for v in film.crop_size())
    if size != crop or tuple(int(v) for v in film.crop_offset()) != (0, 0):
        raise HarnessError(f"film crop windows are not supported (size {size}, crop {crop})")
    return size


def pixel_centre_rays(sensor, pixel, width: int, height: int):
    """Camera rays through the centres of the pixels ``pixel`` (mi.UInt32 of row-major indices)."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    x = mi.Float(pixel % width) + 0.5
    y = mi.Float(pixel // width) + 0.5
    ray, _ = sensor.sample_ray(
        time=0.0, sample1=0.5, sample2=mi.Point2f(x / width, y / height), sample3=mi.Point2f(0.5, 0.5)
    )
    return ray


def batch_seed(seed: int, batch: int) -> int:
    """32-bit seed of one batch (a splitmix64 mix of the user's seed and the batch index)."""
    z = (int(seed) * 0x9E3779B97F4A7C15 + int(batch) * 0xBF58476D1CE4E5B9 + 0x94D049BB133111EB) & (2**64 - 1)
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & (2**64 - 1)
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & (2**64 - 1)
    return (z ^ (z >> 31)) & 0xFFFFFFFF


def _offset_sampler_class():
    """A Python ``mi.Sampler`` that draws exactly the numbers Mitsuba's ``independent`` sampler
    gives lanes ``start .. start + n - 1`` of a wavefront seeded with ``seed`` (the same TEA
    scramble of seed and lane index into a PCG32 per lane), for any ``start``: a tile of a batch
    gets the random numbers its lanes have in the whole batch. Per variant, like the integrator."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    key = "offset_sampler:" + mi.variant()
    if key in _classes:
        return _classes[key]

    class OffsetIndependentSampler(mi.Sampler):
        def __init__(self):
            super().__init__(mi.Properties())
            self._rng = None

        def seed_lanes(self, seed: int, start: int, n: int) -> None:
            idx = dr.arange(mi.UInt32, n) + dr.opaque(mi.UInt32, int(start))
            v0, v1 = mi.sample_tea_32(dr.opaque(mi.UInt32, int(seed)), idx)
            self._rng = mi.PCG32(n)
            self._rng.seed(mi.UInt64(v0), mi.UInt64(v1))

        def next_1d(self, active=True):
            return self._rng.next_float32(active)

        def next_2d(self, active=True):
            a = self.next_1d(active)
            b = self.next_1d(active)
            return mi.Point2f(a, b)

        def to_string(self):
            return "OffsetIndependentSampler[]"

    _classes[key] = OffsetIndependentSampler
    return OffsetIndependentSampler


def check_pixels(pixels, P: int) -> tuple[int, int]:
    """A pixel range ``(start, stop)`` of row-major indices, 0 <= start < stop <= P."""
    p0, p1 = (int(v) for v in pixels)
    if not 0 <= p0 < p1 <= P:
        raise ValueError(f"pixel range {pixels!r} is not inside [0, {P}) or is empty")
    return p0, p1


def render_pixel_centres(
    scene,
    integrator,
    spp: int,
    seed: int = 0,
    *,
    progress=None,
    batch_lanes: int = BATCH_LANES,
    pixels: tuple[int, int] | None = None,
) -> np.ndarray:
    """Average of ``spp`` integrator samples per pixel, every primary ray through the exact
    pixel centre. Returns (H, W, 3) float32. ``progress(n)`` is called with the samples per
    pixel finished by each batch.

    ``pixels=(start, stop)``: only the row-major pixels ``start .. stop - 1`` (a tile), returned
    as (stop - start, 3) float32, bit for bit what the whole render has there: the batches are
    those of the whole image (their size set by W x H, not by the tile) and each lane draws the
    random numbers it has in the whole batch (:func:`_offset_sampler_class`), so tiles of any
    count stitch into the single render exactly (tests/test_distributed.py)."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    if spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    sensor = scene.sensors()[0]
    W, H = film_size(sensor)
    P = W * H
    k = max(1, min(int(spp), batch_lanes // P))
    if pixels is None:
        p0, p1, tile = 0, P, None
        sampler = mi.load_dict({"type": "independent"})
    else:
        p0, p1 = check_pixels(pixels, P)
        tile = _offset_sampler_class()()
        sampler = tile
    Pt = p1 - p0
    acc = np.zeros((Pt, 3), dtype=np.float64)
    done, b = 0, 0
    while done < spp:
        kb = min(k, spp - done)
        n = Pt * kb
        lane = dr.arange(mi.UInt32, n)
        if tile is None:
            ray = pixel_centre_rays(sensor, lane // kb, W, H)  # kb consecutive lanes per pixel
            sampler.seed(batch_seed(seed, b), n)
        else:
            ray = pixel_centre_rays(sensor, lane // kb + dr.opaque(mi.UInt32, p0), W, H)
            tile.seed_lanes(batch_seed(seed, b), p0 * kb, n)
        L, _, _ = integrator.sample(scene, sampler, ray, None, dr.full(mi.Bool, True, n))
        L = mi.Color3f(L)
        dr.eval(L)  # one kernel for all three channels (block_sum evaluates them one by one)
        S = dr.block_sum(L, kb) if kb > 1 else L
        dr.eval(S)
        acc += np.stack([S.x.numpy(), S.y.numpy(), S.z.numpy()], axis=1)
        done += kb
        b += 1
        if progress is not None:
            progress(kb)
    out = (acc / spp).astype(np.float32)
    return out.reshape(H, W, 3) if tile is None else out
