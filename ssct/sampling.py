"""GGX sampling for stochastic SSR: seeded per-ray random numbers, per-pixel
stratification, the distribution of visible normals (Heitz 2018) and the
weights of the lobe estimator.

Conventions (Mitsuba's GGX, alpha as ``Frame.roughness`` holds it), in a
pixel's tangent frame (t, b, n) with wo the unit direction towards the camera:

* ``D(h) = alpha^2 / (pi (alpha^2 cos^2 + sin^2)^2)`` (cos, sin of h to n; the
  sin^2 term is formed from the tangent components, so it keeps its precision
  where h is close to n);
* ``G1(w) = 2 cos / (cos + sqrt(alpha^2 sin^2 + cos^2))`` for cos = w.n > 0, else 0;
  Mitsuba's roughconductor uses the separable ``G2 = G1(wo) G1(wi)``;
* VNDF sampling draws h with density ``G1(wo) max(0, wo.h) D(h) / wo.z`` and
  reflects, ``wi = 2 (wo.h) h - wo``; the Jacobian ``1 / (4 wo.h)`` gives the
  density of wi: ``pdf(wi) = G1(wo) D(h) / (4 wo.z)``.

The estimator's weight of a sampled wi is then (F constant over the lobe, it
cancels in the ratio)

    f cos / pdf = [D G1(wo) G1(wi) / (4 wo.z wi.z)] wi.z / [G1(wo) D / (4 wo.z)] = G1(wi),

so ``sum_k G1(wi_k) L_k / sum_k G1(wi_k)`` converges to ``int f cos L / int f cos``.

Random numbers: a 32-bit integer hash of (pixel, ray index, seed) (the
"lowbias32" finaliser, constants of Chris Wellons' hash prospector), so a seed
gives the same numbers on every run and backend. Rays of one pixel are
stratified on an ``nx x ny = rays_per_pixel`` grid of the unit square, jittered
inside each cell.
"""

from __future__ import annotations

import math

import drjit as dr

from . import backend

#: 2^-24: a 24-bit integer to a float in [0, 1).
_INV_2_24 = 1.0 / 16777216.0


def hash_u32(x):
    """A 32-bit integer finaliser (xor-shift-multiply, good avalanche); UInt32 in, UInt32 out."""
    T = backend.types()
    x = T.UInt32(x)
    x = x ^ (x >> 16)
    x = x * 0x7FEB352D
    x = x ^ (x >> 15)
    x = x * 0x846CA68B
    x = x ^ (x >> 16)
    return x


def uniform2(pixel, index, seed: int, stream: int = 0):
    """Two independent uniforms in [0, 1) per lane from (pixel, index, seed, stream)."""
    T = backend.types()
    s = hash_u32(T.UInt32(seed & 0xFFFFFFFF) * 0x9E3779B1 + T.UInt32(stream) * 0x85EBCA77)
    h1 = hash_u32(hash_u32(T.UInt32(pixel) ^ s) + T.UInt32(index) * 0xC2B2AE3D)
    h2 = hash_u32(h1 ^ 0x27D4EB2F)
    return T.Float(h1 >> 8) * _INV_2_24, T.Float(h2 >> 8) * _INV_2_24


def strata(n: int) -> tuple[int, int]:
    """Grid nx x ny == n with nx the largest divisor of n not above sqrt(n)."""
    nx = max(d for d in range(1, int(math.isqrt(n)) + 1) if n % d == 0)
    return nx, n // nx


def stratified2(pixel, index, n: int, seed: int):
    """Ray `index` (0 <= index < n) of a pixel: a jittered point of cell index of an
    nx x ny grid (``strata(n)``). The n rays of a pixel cover every cell once."""
    T = backend.types()
    nx, ny = strata(n)
    j1, j2 = uniform2(pixel, index, seed)
    k = T.UInt32(index)
    cx, cy = T.Float(k % nx), T.Float(k // nx)
    u1 = dr.minimum((cx + j1) * (1.0 / nx), 1.0 - _INV_2_24)
    u2 = dr.minimum((cy + j2) * (1.0 / ny), 1.0 - _INV_2_24)
    return u1, u2


def tangent_frame(n):
    """An orthonormal (t, b) completing the unit normal n (Duff et al. 2017: continuous
    except on the n.z = 0 sign flip, no division by anything below 1)."""
    sign = dr.select(n[2] >= 0, 1.0, -1.0)
    a = -dr.rcp(sign + n[2])
    b = n[0] * n[1] * a
    t = [1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]]
    bt = [b, sign + n[1] * n[1] * a, -n[1]]
    return t, bt


def to_local(v, t, b, n):
    return [sum(v[k] * t[k] for k in range(3)), sum(v[k] * b[k] for k in range(3)), sum(v[k] * n[k] for k in range(3))]


def to_view(v, t, b, n):
    return [v[0] * t[k] + v[1] * b[k] + v[2] * n[k] for k in range(3)]


def _normalize(v):
    ln2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    inv = dr.select(ln2 > 0, dr.rsqrt(dr.maximum(ln2, 1e-30)), 0.0)
    return [c * inv for c in v]


def sample_vndf(ve, alpha, u1, u2):
    """Heitz 2018: a half-vector (tangent frame) of the GGX distribution of normals
    visible from ve (unit, ve.z > 0), isotropic alpha > 0."""
    # the view direction in the hemisphere configuration (alpha stretched away)
    vh = _normalize([alpha * ve[0], alpha * ve[1], ve[2]])
    lensq = vh[0] * vh[0] + vh[1] * vh[1]
    inv = dr.select(lensq > 0, dr.rsqrt(dr.maximum(lensq, 1e-30)), 0.0)
    t1 = [dr.select(lensq > 0, -vh[1] * inv, 1.0), dr.select(lensq > 0, vh[0] * inv, 0.0), 0.0 * vh[0]]
    t2 = [vh[1] * t1[2] - vh[2] * t1[1], vh[2] * t1[0] - vh[0] * t1[2], vh[0] * t1[1] - vh[1] * t1[0]]
    # a point of the projected area: the unit disc, its far half squeezed by vh.z
    r = dr.sqrt(u1)
    s, c = dr.sincos(2.0 * math.pi * u2)
    p1, p2 = r * c, r * s
    w = 0.5 * (1.0 + vh[2])
    p2 = (1.0 - w) * dr.sqrt(dr.maximum(1.0 - p1 * p1, 0.0)) + w * p2
    p3 = dr.sqrt(dr.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    nh = [p1 * t1[k] + p2 * t2[k] + p3 * vh[k] for k in range(3)]
    # back to the ellipsoid configuration
    return _normalize([alpha * nh[0], alpha * nh[1], dr.maximum(nh[2], 0.0)])


def smith_g1(cos_w, sin2_w, alpha):
    """Smith G1 of GGX for a direction at cos_w (> 0, else 0) to the normal, sin2_w its sin^2."""
    root = dr.sqrt(alpha * alpha * dr.maximum(sin2_w, 0.0) + cos_w * cos_w)
    den = cos_w + root
    return dr.select((cos_w > 0) & (den > 0), 2.0 * cos_w / dr.maximum(den, 1e-30), 0.0)


def ggx_d(cos_h, sin2_h, alpha):
    """GGX normal distribution ``alpha^2 / (pi (alpha^2 cos^2 + sin^2)^2)`` (0 for cos_h <= 0)."""
    a2 = alpha * alpha
    den = a2 * cos_h * cos_h + dr.maximum(sin2_h, 0.0)
    return dr.select((cos_h > 0) & (den > 0), a2 / (math.pi * dr.maximum(den * den, 1e-37)), 0.0)
