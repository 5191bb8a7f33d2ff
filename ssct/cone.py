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
origin P0, height h = |P1 - P0| (P1 the hit) and base ``a = 2 tan(theta) h``.
Its inscribed circle has radius ``r = a (sqrt(a^2 + 4 h^2) - a) / (4 h)`` and
its centre at distance ``h - r`` from P0; the next circle fits in the
remaining triangle of height ``h - 2r``. A circle of radius r is read from the
pre-convolved colour at the Gaussian blur whose disc of radius r holds the same
fraction E: ``sigma = r / sqrt(-2 ln(1 - E))``.

For wide cones (alpha -> 1) the inscribed circle's radius tends to h/2, so
its centre sits half way back to the origin and its footprint covers the
reflecting pixel itself: the method then reads the reflector's own colour
(the stability report's roughness_1 row shows it). That is the book's
screen-space construction, measured here, not corrected.

Accumulation is front to back from the hit towards the origin: each circle
adds ``w = min(V * m, 1 - sum w)``, V the pre-integrated visibility of the
cell under the circle at its level, m the geometry coverage of the footprint,
until the weight is full or ``cone_steps`` circles were read. The result is
the radiance summed with those weights (misses count as 0) and the total
weight, which is the coverage.
"""
from __future__ import annotations

import math

import drjit as dr
import numpy as np

from . import backend
from .preconvolve import level_for_sigma, level_sigmas, sample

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


@dr.syntax
def trace(chain, pyr, rays, hit, alpha, cone_steps: int):
    """Cone-trace the valid hits.

    Parameters
    ----------
    chain : Pyramid
        Pre-convolved colour, channels 'r', 'g', 'b' premultiplied by 'm' (geometry).
    pyr : Pyramid
        Hi-Z pyramid; its 'visibility' is used when present (else V = 1).
    rays, hit : the lanes' rays and their validated hits.
    alpha : Float, GGX alpha of each lane.

    Returns (radiance: 3 Floats, coverage: Float, circles: UInt32).
    """
    T = backend.types()
    sigmas = level_sigmas(chain.n_levels)
    has_vis = "visibility" in pyr.data
    tan_theta = dr.tan(cone_half_angle(alpha))
    ex, ey = hit.x - rays.x0, hit.y - rays.y0
    h0 = dr.sqrt(ex * ex + ey * ey)
    inv_h0 = dr.select(h0 > 0, dr.rcp(h0), 0.0)
    ux, uy = ex * inv_h0, ey * inv_h0               # unit screen direction P0 -> P1

    # ---- loop state --------------------------------------------------------
    h = T.Float(h0)                                  # height of the remaining triangle, pixels
    acc_w = T.Float(0.0)                             # accumulated weight (coverage)
    acc_r, acc_g, acc_b = T.Float(0.0), T.Float(0.0), T.Float(0.0)   # weighted radiance
    circles = T.UInt32(0)                            # circles read
    active = T.Bool(hit.valid)

    while active:
        # ---- inscribed circle of the triangle (apex P0, height h, base a) ----
        a = 2.0 * tan_theta * h
        r = dr.select(h > 0, a * (dr.sqrt(a * a + 4.0 * h * h) - a) / (4.0 * h), 0.0)
        # centre at distance h - r from P0, i.e. (h0 - h + r) back from the hit
        # (written from the hit, so that r = 0 reads exactly the hit point)
        back = h0 - h + r
        cx, cy = hit.x - ux * back, hit.y - uy * back
        level = level_for_sigma(r * SIGMA_PER_RADIUS, sigmas)
        # ---- pre-convolved colour and visibility under the circle ------------
        cr, cg, cb, cm = sample(chain, ("r", "g", "b", "m"), cx, cy, level, active)
        vis = T.Float(1.0)
        if has_vis:
            # visibility interpolated like the colour (trilinear at the same level):
            # a nearest-cell lookup makes the weights, and the image, blocky
            vis = sample(pyr, ("visibility",), cx, cy, level, active)[0]
        # ---- front-to-back accumulation -------------------------------------
        w = dr.clip(vis * cm, 0.0, 1.0 - acc_w)
        inv_m = dr.select(cm > 0, dr.rcp(cm), 0.0)
        acc_r += w * cr * inv_m
        acc_g += w * cg * inv_m
        acc_b += w * cb * inv_m
        acc_w += w
        h = h - 2.0 * r
        circles += 1
        active = (circles < cone_steps) & (acc_w < 1.0 - 1e-6) & (h > 0.0) & (r > 0.0)

    return (acc_r, acc_g, acc_b), acc_w, circles
