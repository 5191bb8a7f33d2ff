"""SSLR's glossy composite (Killzone Shadow Fall style): blur the ray-trace
buffer, not the scene.

The trace buffer holds, per pixel, the colour at its mirror hit and a hit mask
m (validity times fades). Its mip chain is blurred premultiplied, together
with the mask of traced pixels t and the hit distance:

    channels: r*m, g*m, b*m, m, t, d*m

so that misses never bleed black into hits and pixels that traced nothing
(non-reflective ones) do not count at all. Per reflective pixel the blur is
the lobe footprint at its hit distance (contact hardening): sigma =
footprint_sigma(d, alpha), with d the pixel's own hit distance, or its
neighbourhood's where it missed. Then

    radiance = blur(rgb*m) / blur(t),   coverage = blur(m) / blur(t)

i.e. the lobe average over the footprint with misses counting 0.
"""

from __future__ import annotations

import drjit as dr

from . import backend
from .cone import footprint_sigma
from .preconvolve import level_for_sigma, level_sigmas, sample, sample_fetches
from .work import add_counts

#: Level of the trace-buffer chain that supplies the hit distance of missed pixels.
MISS_DISTANCE_LEVEL = 3
#: Hermanns' MAX_RAY_LENGTH (SSLRReflectionPixelShader.glsl): rayLength = 5 min(d_uv, 1).
HERMANNS_MAX_RAY_LENGTH = 5.0


def glossy_growth(alpha, glossy_stride: float):
    """Per lane, the march's step growth on a glossy pixel (``SSLRSettings.glossy_stride``).

    The composite blurs a hit at screen distance d with sigma = d s(alpha)
    (``ssct.cone.footprint_sigma``, s its value at d = 1). Steps growing by
    ``g = 1 + glossy_stride * s(alpha)`` from the first stride s_0 (``glossy_first_stride`` extent strides) are, once they have
    grown, s_k = s_0 g^k ~ (g - 1) t_k = ``glossy_stride`` * sigma(t_k) at the distance t_k
    travelled: the march resolves what the blur can show, and it crosses a ray's extent in
    O(log) samples instead of ``extent_steps``. A mirror (alpha 0) has g = 1: the constant
    extent stride, bit for bit."""
    if glossy_stride <= 0:
        return 1.0
    return 1.0 + glossy_stride * footprint_sigma(1.0, alpha)


def glossy_march(alpha, settings) -> tuple:
    """Per lane, the extent march's schedule on a frame with glossy pixels
    (``stride_mode`` 'extent'): (the first stride in extent strides, the step growth).

    A glossy pixel starts from ``glossy_first_stride`` extent strides and grows by
    :func:`glossy_growth`; a mirror pixel keeps one extent stride and the constant stride, bit
    for bit. ``glossy_stride`` 0 is the extent stride at every roughness: (1, 1)."""
    if settings.glossy_stride <= 0:
        return 1.0, 1.0
    return dr.select(alpha > 0, settings.glossy_first_stride, 1.0), glossy_growth(alpha, settings.glossy_stride)


def trace_buffer_order(settings) -> tuple:
    """The trace buffer's channels in the order its chain packs them (4 floats to a packet,
    ``ssct.preconvolve.PACKET``), for the lookups of :func:`composite` under `settings`:

    * ``mask`` True: (rm, gm, bm, t) and (m, dm). The colour lookup reads both packets; the
      miss-distance lookup ('cone' footprint) reads (m, dm) alone.
    * ``mask`` False: (rm, gm, bm, m) and (t, dm). The colour lookup reads the first packet
      only."""
    if settings.mask:
        return ("rm", "gm", "bm", "t", "m", "dm")
    return ("rm", "gm", "bm", "m", "t", "dm")


@dr.syntax
def _blur_distance(chain, x, y, own_distance, own_hit, level):
    """The hit distance the blur takes at (x, y): the lane's own where it hit, else its
    neighbourhood's (``dm / m`` at `level`, 0 where nothing there hit), read in a symbolic
    ``if`` on the missed lanes only (a packet that hit throughout skips the read)."""
    d = backend.types().Float(own_distance)
    if ~own_hit:
        dm, m_n = sample(chain, ("dm", "m"), x, y, level)
        d = dr.select(m_n > 0, dm / m_n, 0.0)
    return d


def composite(chain, lanes_pixel, alpha, own_distance, own_hit, settings, own_distance_uv, counts=None):
    """Glossy lookup for the lanes (UInt32 pixel indices) into the trace-buffer chain.

    ``settings.footprint``: 'cone' (above) or 'hermanns': ForkENGINE's
    ``lod = 2 * mipCount * alpha * rayLength`` with ``rayLength = 5 * min(d_uv, 1)``,
    d_uv the pixel's own hit distance in uv units (0 where it missed), read as a
    level of the chain. ``settings.mask`` False reads the trace colour blurred
    as it is, misses and untraced pixels counting black (Hermanns' composite
    binds the mask but does not use it). Its fetches per lane (``ssct.work``) go into
    `counts` where given."""
    T = backend.types()
    W = chain.width
    x = T.Float(lanes_pixel % W) + 0.5
    y = T.Float(lanes_pixel // W) + 0.5
    sigmas = level_sigmas(chain.n_levels)
    every = dr.full(T.Bool, True, dr.width(lanes_pixel))  # every lane samples (work counts)
    if settings.footprint == "hermanns":
        ray_length = HERMANNS_MAX_RAY_LENGTH * dr.minimum(dr.select(own_hit, own_distance_uv, 0.0), 1.0)
        level = 2.0 * chain.n_levels * alpha * ray_length
    else:
        lvl_d = T.Float(min(MISS_DISTANCE_LEVEL, chain.n_levels - 1))
        d = _blur_distance(chain, x, y, own_distance, own_hit, lvl_d)
        add_counts(counts, "fetches_color", sample_fetches(chain, ("dm", "m"), lvl_d, ~own_hit))
        level = level_for_sigma(footprint_sigma(d, alpha), sigmas)
    if not settings.mask:
        rm, gm, bm, m = sample(chain, ("rm", "gm", "bm", "m"), x, y, level)
        add_counts(counts, "fetches_color", sample_fetches(chain, ("rm", "gm", "bm", "m"), level, every))
        return (rm, gm, bm), dr.clip(m, 0.0, 1.0)
    rm, gm, bm, m, t = sample(chain, ("rm", "gm", "bm", "m", "t"), x, y, level)
    add_counts(counts, "fetches_color", sample_fetches(chain, ("rm", "gm", "bm", "m", "t"), level, every))
    inv_t = dr.select(t > 0, dr.rcp(t), 0.0)
    return (rm * inv_t, gm * inv_t, bm * inv_t), dr.clip(m * inv_t, 0.0, 1.0)
