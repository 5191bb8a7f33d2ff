"""Cone tracing (GPU Pro 5): from a ray hit to the lobe-averaged radiance.

Cone angle from GGX alpha
-------------------------
For the GGX distribution (alpha as Mitsuba defines it), the fraction of
microfacet normals within theta_h of the macro normal, weighted as sampled
(D(h) cos theta_h), is ``tan^2 theta_h / (alpha^2 + tan^2 theta_h)``. Asking
for a fraction E (``LOBE_FRACTION``) gives ``tan theta_h = alpha sqrt(E / (1 - E))``,
and a reflected direction deviates by about twice the half-vector's angle, so
the cone's half angle is

    theta(alpha) = 2 atan(alpha sqrt(E / (1 - E)))        (E = 0.5: 2 atan(alpha))

The cone then holds a fraction E of the reflected lobe's energy at normal
incidence. tests/test_cone.py measures it on Mitsuba's roughconductor samples
(energy-weighted fraction of reflected directions within theta of the mirror
direction), for E = 0.5:

    alpha   0 deg   30 deg   60 deg   80 deg
    0.02    0.50    0.53     0.63     0.70
    0.1     0.51    0.54     0.64     0.64
    0.3     0.57    0.61     0.65     0.48
    0.6     0.79    0.77     0.64     0.48

so the mapping is exact for small alpha at normal incidence and holds 45-80%
of the lobe elsewhere (shadowing-masking and the lobe's change of shape at
oblique incidence are not modelled).

Circles and mip levels
----------------------
In screen space the cone is an isosceles triangle with apex at the ray's
origin P0 and base ``a = 2 tan(theta) h`` at height h. Its inscribed circle has
radius ``r = a (sqrt(a^2 + 4 h^2) - a) / (4 h) = k h`` with
``k = t (sqrt(1 + t^2) - t)``, t = tan(theta), and its centre at ``h - r`` from
P0; the next circle fits in the remaining triangle of height ``h - 2r``.
Where the first triangle ends is the ``first_circle`` setting, with P1 the hit
and h0 = |P1 - P0|:

* ``'apex'`` (GPU Pro 5): h = h0, so the first circle is centred ``k h0`` before
  the hit and later ones creep back onto the reflector;
* ``'extend'`` (Hermanns, ForkENGINE): h = h0 + a(h0), which puts the first
  centre ``~t h0`` past the hit;
* ``'hit'`` (default): h = h0 / (1 - k), so the first circle is centred exactly
  on the hit.

A circle of radius r is read from the pre-convolved colour at a Gaussian blur
(``footprint``): ``'gaussian'``: ``sigma = sigma_per_radius * r`` (the default 1.0
has the lowest mean HDR-FLIP against the oracle of the values swept, docs/methods.md;
0.85 holds LOBE_FRACTION of the Gaussian inside r);
``'log2'`` (GPU Pro 5, Hermanns): mip level ``log2(r_uv max(W, H))``, the radius in
uv units times the larger side, as the book's listing and Hermanns' shader do.

Anisotropic footprint (``aniso_taps`` > 1): at incidence theta_i the reflected
lobe keeps its width in the plane of incidence (a half-vector tilt of d turns
the reflected direction by 2d) but narrows by cos(theta_i) across it. That
plane projects onto the ray's screen direction u, so each circle is read as
``aniso_taps`` taps along u, each blurred with ``sigma cos(theta_i)``, spread so
that their variance along u adds up to sigma^2 (second moments exact).

Accumulation runs from the hit towards the origin: each circle adds
``w = min(V * m, 1 - sum w)``, V the pre-integrated visibility under the circle
at its level, m the geometry coverage of the footprint, until the weight is
full or ``cone_steps`` circles were read, or (``stop_at_reflector``) the next
circle's centre lies on the reflector's own surface: what the circles did not
find is missing coverage, not the reflector's colour. The result is the
radiance summed with those weights (misses count as 0) and the total weight,
which is the coverage; ``normalize`` (Hermanns) divides the radiance by it.

For wide cones (alpha -> 1) the circles' radii tend to h/2: with
``first_circle='apex'`` the footprint then covers the reflecting pixel itself.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

from . import backend
from .buffers import pixel_at, surface_fetch
from .preconvolve import level_for_sigma, level_sigmas, sample, sample_fetches
from .pyramid import cell_of
from .validate import on_own_surface, origin_surface
from .work import add_counts, lane_count

#: Fraction of the GGX lobe (at normal incidence) the cone holds.
LOBE_FRACTION = 0.5
#: sigma of the Gaussian whose disc of radius r holds LOBE_FRACTION of it, per unit r.
SIGMA_PER_RADIUS = 1.0 / math.sqrt(-2.0 * math.log(1.0 - LOBE_FRACTION))
_TAN_SCALE = math.sqrt(LOBE_FRACTION / (1.0 - LOBE_FRACTION))
#: Widest cone (radians, 85 degrees: tan = 11.4): a cone's half angle cannot reach 90 degrees.
MAX_HALF_ANGLE = math.radians(85.0)


def cone_half_angle(alpha):
    """theta(alpha) = min(2 atan(alpha sqrt(E/(1-E))), MAX_HALF_ANGLE), radians;
    numpy or Dr.Jit input. The cap keeps tan(theta) finite and positive: at
    alpha = 1 the formula gives pi/2, where float32 tan is -2.3e7."""
    if isinstance(alpha, (float, int, np.ndarray, np.floating)):
        return np.minimum(2.0 * np.arctan(np.asarray(alpha, dtype=np.float64) * _TAN_SCALE), MAX_HALF_ANGLE)
    return dr.minimum(2.0 * dr.atan(alpha * _TAN_SCALE), MAX_HALF_ANGLE)


def footprint_sigma(distance_px, alpha):
    """Blur (pixels) matching the lobe footprint at a screen distance from the origin."""
    return distance_px * dr.tan(cone_half_angle(alpha)) * SIGMA_PER_RADIUS


def half_angle(alpha, model: str):
    """Cone half angle for the ``cone_angle`` setting: 'ggx' (:func:`cone_half_angle`)
    or 'hermanns' (ForkENGINE's RoughnessToConeAngle, alpha radians, halved)."""
    if model == "hermanns":
        return dr.minimum(0.5 * alpha, MAX_HALF_ANGLE)
    return cone_half_angle(alpha)


def inradius_ratio(tan_theta):
    """r / h of the circle inscribed in the cone's triangle: ``t (sqrt(1 + t^2) - t)``."""
    return tan_theta * (dr.sqrt(1.0 + tan_theta * tan_theta) - tan_theta)


def _footprint(chain, names, cx, cy, level, ux, uy, spread, taps: int, active):
    """Mean of `taps` (odd) lookups along (ux, uy) at offsets spread * s_j, s_j evenly
    spaced in [-1, 1]; where spread is 0 the centre tap alone (exactly the one lookup)."""
    if taps == 1:
        return sample(chain, names, cx, cy, level, active)
    acc, centre = None, None
    for j in range(taps):
        s_j = -1.0 + 2.0 * j / (taps - 1)
        vals = sample(chain, names, cx + ux * spread * s_j, cy + uy * spread * s_j, level, active)
        if 2 * j == taps - 1:
            centre = vals
        acc = vals if acc is None else [a + v for a, v in zip(acc, vals)]
    return [dr.select(spread > 0, a * (1.0 / taps), c) for a, c in zip(acc, centre)]


class _Knobs:
    """The cone's settings as plain attributes (a frozen dataclass in a symbolic
    loop's scope would be traversed as loop state)."""

    def __init__(self, settings):
        for name in (
            "cone_steps",
            "cone_angle",
            "first_circle",
            "footprint",
            "sigma_per_radius",
            "aniso_taps",
            "stop_at_reflector",
            "normalize",
            "visibility_depth",
        ):
            setattr(self, name, getattr(settings, name))


def _depth_aware(pyr, vis, cx, cy, level, q_hit, active):
    """Visibility of the hit's own surface in the cell under the circle.

    The pre-integrated V is the visibility of the cell's back surface. A hit at the
    cell's front depth has nothing in front of it (1), one at its back depth sees
    V, and one in between the blend ``lerp(1, V, s)`` with
    ``s = saturate((q_near - q_hit) / (q_near - q_far))`` (inverse depths of the cell,
    at the nearest integer level): the book's weight for a cone sphere above, in
    between or below the cell's min-max range."""
    T = backend.types()
    lvl = T.Int32(dr.clip(dr.round(level), 0.0, float(pyr.n_levels - 1)))
    ix = T.Int32(dr.floor(cx))
    iy = T.Int32(dr.floor(cy))
    flat = cell_of(pyr, ix, iy, lvl)[0]
    q_n = dr.gather(T.Float, pyr.data["q_near"], flat, active)
    q_f = dr.gather(T.Float, pyr.data["q_far"], flat, active)
    span = q_n - q_f
    s = dr.select(dr.isfinite(q_f) & (span > 0), dr.clip((q_n - q_hit) / span, 0.0, 1.0), 1.0)
    return dr.lerp(1.0, vis, s)


def _reads_reflector(gb, rays, cx, cy, f, active, origin):
    """The pixel under (cx, cy) lies on the rays' origin surface (`origin`:
    ``validate.origin_surface``)."""
    pix = pixel_at(gb, cx, cy)
    surf = surface_fetch(gb, pix, active)  # the pixel's normal and 1/z, one fetch
    z_c = dr.select(surf.w > 0, dr.rcp(surf.w), dr.inf)
    return on_own_surface(gb, rays, pix, z_c, surf, f, active, origin)


def _circle(chain, settings, sigmas, cx, cy, r, ux, uy, aniso, uv_scale, active):
    """Premultiplied colour, coverage and level of one circle of radius r at (cx, cy), and
    the colour fetches of its lookups per lane (``preconvolve.sample_fetches``)."""
    names = ("r", "g", "b", "m")
    if settings.footprint == "log2":
        level = dr.log2(dr.maximum(r * uv_scale, 1e-30))
        return (*sample(chain, names, cx, cy, level, active), level, sample_fetches(chain, names, level, active))
    sigma = r * settings.sigma_per_radius
    level = level_for_sigma(sigma, sigmas)
    if aniso is None:
        return (*sample(chain, names, cx, cy, level, active), level, sample_fetches(chain, names, level, active))
    cos_i, spread_per_sigma = aniso
    minor = level_for_sigma(sigma * cos_i, sigmas)
    return (
        *_footprint(chain, names, cx, cy, minor, ux, uy, sigma * spread_per_sigma, settings.aniso_taps, active),
        level,
        settings.aniso_taps * sample_fetches(chain, names, minor, active),
    )


def mirror(chain, hit, settings, counts: dict | None = None):
    """The cone trace of a frame without a glossy lane (every alpha 0), in one read.

    A mirror's cone has half angle 0, so its first circle has radius r = 0 and sits on the
    hit, and the loop of :func:`trace` stops after it: the result is the hit pixel's colour
    read once (``chain`` has one level, so the read is the pixel itself, whatever the
    footprint or tap count), weighted by its coverage ``m`` (the visibility pyramid is not
    built for such a frame, V = 1). The arithmetic is the loop's first iteration, so the
    output is the loop's bit for bit; the taps, the reflector test and the depth read that
    the loop evaluates there and discards are not made. Returns what :func:`trace` returns;
    its fetches go into `counts` where given."""
    T = backend.types()
    names = ("r", "g", "b", "m")
    cr, cg, cb, cm = sample(chain, names, hit.x, hit.y, T.Float(0.0), hit.valid)
    # the loop's first circle: w = clip(V m, 0, 1 - acc_w) with V = 1 and acc_w = 0
    w = dr.select(hit.valid, dr.clip(cm, 0.0, 1.0), 0.0)
    inv_m = dr.select(cm > 0, dr.rcp(cm), 0.0)
    acc = [w * c * inv_m for c in (cr, cg, cb)]
    acc_w = w
    circles = dr.select(hit.valid, T.UInt32(1), T.UInt32(0))
    add_counts(counts, "circles", circles)
    add_counts(counts, "cone_taps", circles)
    add_counts(counts, "fetches_color", sample_fetches(chain, names, 0.0, hit.valid))
    inv_w = dr.select(acc_w > 0, dr.rcp(acc_w), 0.0) if settings.normalize else 1.0
    coverage = dr.select(acc_w > 0, 1.0, 0.0) if settings.normalize else acc_w
    return tuple(a * inv_w for a in acc), coverage, circles


@dr.syntax
def trace(chain, pyr, rays, hit, alpha, settings, gb, f, counts: dict | None = None):
    """Cone-trace the valid hits.

    Parameters
    ----------
    chain : Pyramid
        Pre-convolved colour, channels 'r', 'g', 'b' premultiplied by 'm' (geometry).
    pyr : Pyramid
        Hi-Z pyramid; its 'visibility' is used when present (else V = 1).
    rays, hit : the lanes' rays and their validated hits.
    alpha : Float, GGX alpha of each lane.
    settings : HZCTSettings
        ``cone_steps``, ``cone_angle``, ``first_circle``, ``footprint``,
        ``sigma_per_radius``, ``aniso_taps``, ``stop_at_reflector``, ``normalize``,
        ``visibility_depth``.
    gb, f : the G-buffer and the focal length (pixels), for the reflector test.
    counts : dict or None
        Where given, receives the work per lane (``ssct.work``): ``circles``, ``cone_taps``
        (colour lookups: ``aniso_taps`` per circle, or 1) and the fetches per buffer, counted
        in the loop as extra state.

    Returns (radiance: 3 Floats, coverage: Float, circles: UInt32).
    """
    T = backend.types()
    W, H = chain.width, chain.height
    settings = _Knobs(settings)  # a plain object: the symbolic loop does not traverse it
    sigmas = level_sigmas(chain.n_levels)
    has_vis = "visibility" in pyr.data
    tan_theta = dr.tan(half_angle(alpha, settings.cone_angle))
    k = inradius_ratio(tan_theta)
    ex, ey = hit.x - rays.x0, hit.y - rays.y0
    h0 = dr.sqrt(ex * ex + ey * ey)
    inv_h0 = dr.select(h0 > 0, dr.rcp(h0), 0.0)
    ux, uy = ex * inv_h0, ey * inv_h0  # unit screen direction P0 -> P1
    aniso = uv_scale = None
    n_taps = settings.aniso_taps if settings.footprint == "gaussian" and settings.aniso_taps > 1 else 1
    # work per lane (loop state, incremented on active lanes only)
    w_color, w_vis, w_depth, w_normal, w_taps = (T.UInt32(0) for _ in range(5))
    with_aniso = settings.footprint == "gaussian" and settings.aniso_taps > 1
    origin = None
    if settings.stop_at_reflector or with_aniso:
        # the origin's surface (its normal-depth texel, its view point), read once: every
        # circle's reflector test compares with it, and the anisotropy takes its normal
        origin = origin_surface(gb, rays, f, hit.valid)
        w_normal += lane_count(hit.valid)
    if with_aniso:
        # cos(theta_i) = r . n0 at the origin: the lobe's width across the plane of incidence
        n0 = origin[0]
        cos_i = dr.clip(n0[0] * rays.rx + n0[1] * rays.ry + n0[2] * rays.r_z, 0.0, 1.0)
        sin_i = dr.sqrt(dr.maximum(1.0 - cos_i * cos_i, 0.0))
        # taps at s_j in [-1, 1]: mean s_j^2 = (K + 1) / (3 (K - 1))
        taps = settings.aniso_taps
        aniso = (cos_i, sin_i * math.sqrt(3.0 * (taps - 1) / (taps + 1)))
    if settings.footprint == "log2":
        # Hermanns' shader measures the radius in uv units (x / W, y / H) times max(W, H)
        uv_scale = max(W, H) * dr.sqrt((ux / W) ** 2 + (uy / H) ** 2)

    q_hit = dr.gather(T.Float, gb.inv_depth, hit.pixel, hit.valid)  # inverse depth of the hit surface
    w_depth += lane_count(hit.valid)

    # ---- loop state --------------------------------------------------------
    if settings.first_circle == "hit":
        h = h0 / (1.0 - k)  # centre of the first circle on the hit
    elif settings.first_circle == "extend":
        h = h0 + 2.0 * tan_theta * h0  # ForkENGINE: h += opposite(h)
    else:
        h = T.Float(h0)  # the book: the triangle ends at the hit
    acc_w = T.Float(0.0)  # accumulated weight (coverage)
    acc_r, acc_g, acc_b = T.Float(0.0), T.Float(0.0), T.Float(0.0)  # weighted radiance
    circles = T.UInt32(0)  # circles read
    active = T.Bool(hit.valid)

    while active:
        # ---- inscribed circle of the triangle (apex P0, height h) -------------
        r = k * h
        # centre at distance h - r from P0, written from the hit (r = 0 reads the hit exactly)
        back = h0 - h + r
        cx, cy = hit.x - ux * back, hit.y - uy * back
        if settings.stop_at_reflector:
            # a circle centred on the reflector's own surface would read the reflector: the
            # pixel's normal-depth texel (the origin's is read once, before the loop), tested
            # from the second circle on (the first is on the hit), in a symbolic if that the
            # first iteration skips
            if circles > 0:
                w_normal += lane_count(active)
                active &= ~_reads_reflector(gb, rays, cx, cy, f, active, origin)
        # ---- pre-convolved colour and visibility under the circle ------------
        cr, cg, cb, cm, level, n_col = _circle(chain, settings, sigmas, cx, cy, r, ux, uy, aniso, uv_scale, active)
        w_color += n_col
        w_taps += lane_count(active, n_taps)
        vis = T.Float(1.0)
        if has_vis:
            # visibility interpolated like the colour (trilinear at the same level):
            # a nearest-cell lookup makes the weights, and the image, blocky
            vis = sample(pyr, ("visibility",), cx, cy, level, active)[0]
            w_vis += sample_fetches(pyr, ("visibility",), level, active)
            if settings.visibility_depth:
                vis = _depth_aware(pyr, vis, cx, cy, level, q_hit, active)
                w_depth += lane_count(active, 2)
        # ---- front-to-back accumulation -------------------------------------
        w = dr.select(active, dr.clip(vis * cm, 0.0, 1.0 - acc_w), 0.0)
        inv_m = dr.select(cm > 0, dr.rcp(cm), 0.0)
        acc_r += w * cr * inv_m
        acc_g += w * cg * inv_m
        acc_b += w * cb * inv_m
        acc_w += w
        h = h - 2.0 * r
        circles += dr.select(active, T.UInt32(1), T.UInt32(0))
        active &= (circles < settings.cone_steps) & (acc_w < 1.0 - 1e-6) & (h > 0.0) & (r > 0.0)

    for key, value in (
        ("circles", circles),
        ("cone_taps", w_taps),
        ("fetches_color", w_color),
        ("fetches_visibility", w_vis),
        ("fetches_depth", w_depth),
        ("fetches_normal", w_normal),
    ):
        add_counts(counts, key, value)
    # Hermanns (normalize): the colour divided by the accumulated weight
    inv_w = dr.select(acc_w > 0, dr.rcp(acc_w), 0.0) if settings.normalize else 1.0
    coverage = dr.select(acc_w > 0, 1.0, 0.0) if settings.normalize else acc_w
    return (acc_r * inv_w, acc_g * inv_w, acc_b * inv_w), coverage, circles
