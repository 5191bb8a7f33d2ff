"""Pre-convolution: a Gaussian mip chain of (premultiplied) images, and its
trilinear lookup by blur radius.

Each level halves the previous one with the separable binomial kernel
``[1, 3, 3, 1] / 8`` centred on the 2x2 block (taps at -1.5, -0.5, +0.5, +1.5
texels of the finer level, clamped at the border; the weights sum to 1). Its
variance is 0.75 finer texels^2, so the blur of level m in level-0 pixels is

    sigma_0 = 0,   sigma_{m+1}^2 = sigma_m^2 + 0.75 * 4^m

A lookup asks for a blur ``sigma`` (pixels); the level is the piecewise-linear
inverse of that table, and the result blends the two nearest levels (each
sampled bilinearly). Channels that carry a mask are blurred premultiplied, so
what the mask excludes never bleeds into what it keeps.

Storage: the chain's channels are interleaved in packets of up to ``PACKET`` floats per
texel, in the order they are given (``ssct.pyramid.Pyramid.packs``), so that a lookup of
a texel's r, g, b and m is one packet gather instead of four gathers (the cone tracer
reads up to 24 texels per circle).
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

from . import backend
from .pyramid import PACK_SEP, Pyramid, level_extent, level_offset, level_sizes, packet_type

KERNEL = (1.0 / 8.0, 3.0 / 8.0, 3.0 / 8.0, 1.0 / 8.0)
KERNEL_OFFSETS = (-2, -1, 0, 1)  # finer texel = 2p + offset
KERNEL_VARIANCE = sum(w * (o + 0.5) ** 2 for w, o in zip(KERNEL, KERNEL_OFFSETS))  # 0.75
#: Channels per packet of a chain's interleaved buffers (a group of 3 is padded to 4).
PACKET = 4


def _packets(names) -> list:
    """The channels `names` in consecutive groups of at most PACKET, each with its packet
    width (1: a plain buffer; 2 or 4 floats, packet gathers need a power of two)."""
    groups = [list(names[i : i + PACKET]) for i in range(0, len(names), PACKET)]
    return [(g, 1 if len(g) == 1 else 2 if len(g) == 2 else 4) for g in groups]


def level_sigmas(n_levels: int) -> list[float]:
    """Gaussian blur (level-0 pixels) of each level of the chain."""
    s2, out = 0.0, [0.0]
    for m in range(n_levels - 1):
        s2 += KERNEL_VARIANCE * 4.0**m
        out.append(math.sqrt(s2))
    return out


def _downsample(src, w, h, nw, nh, axis):
    """One separable pass of the binomial kernel along `axis` (0 = x, 1 = y),
    halving that axis only (or keeping it when it is already 1 wide)."""
    T = backend.types()
    ow, oh = (nw, h) if axis == 0 else (w, nh)
    i = dr.arange(T.UInt32, ow * oh)
    x, y = T.Int32(i % ow), T.Int32(i // ow)
    n_src = w if axis == 0 else h
    acc = dr.zeros(T.Float, ow * oh)
    if n_src == 1:
        return dr.gather(T.Float, src, i)
    for wk, ok in zip(KERNEL, KERNEL_OFFSETS):
        if axis == 0:
            sx, sy = dr.clip(2 * x + ok + 1, 0, w - 1), y
        else:
            sx, sy = x, dr.clip(2 * y + ok + 1, 0, h - 1)
        acc += wk * dr.gather(T.Float, src, T.UInt32(sy * w + sx))
    return acc


@backend.frozen
def build(channels: dict[str, object], width: int, height: int) -> Pyramid:
    """Gaussian mip chains of flat level-0 images (one Float per channel), stored
    interleaved in packets (see the module docstring); frozen (``ssct.backend.frozen``).

    Each level's kernel also writes the level into its place in the packed buffers
    (a packet scatter next to its own store), so no concatenation pass re-reads the chain."""
    T = backend.types()
    sizes = level_sizes(width, height)
    offs = np.cumsum([0] + [w * h for w, h in sizes])[:-1]
    levels = [(int(o), w, h) for o, (w, h) in zip(offs, sizes)]
    if len(sizes) == 1:
        data = dict(channels)
        dr.eval(*data.values())
        return Pyramid(width, height, levels, data)
    total = levels[-1][0] + 1
    groups = [(PACK_SEP.join(g) if n > 1 else g[0], g, n) for g, n in _packets(list(channels))]
    data = {key: dr.empty(T.Float, n * total) for key, _, n in groups}
    packs = {name: (key, c, n) for key, g, n in groups if n > 1 for c, name in enumerate(g)}

    def store(values: dict, idx):
        for key, g, n in groups:
            if n == 1:
                dr.scatter(data[key], values[g[0]], idx)
            else:
                comps = [values[name] for name in g] + [0.0] * (n - len(g))
                dr.scatter(data[key], packet_type(n)(*comps), idx)

    cur = dict(channels)
    dr.eval(*cur.values())  # a packet scatter does not evaluate inputs still being scattered into
    store(cur, dr.arange(T.UInt32, width * height))
    for lvl in range(1, len(sizes)):
        (w, h), (nw, nh) = sizes[lvl - 1], sizes[lvl]
        # the horizontal pass is evaluated on its own: the vertical pass then reads
        # its 4 taps from memory instead of recomputing 4 horizontal taps for each
        tmps = {k: _downsample(c, w, h, nw, nh, axis=0) for k, c in cur.items()}
        dr.eval(*tmps.values())
        cur = {k: _downsample(tmp, nw, h, nw, nh, axis=1) for k, tmp in tmps.items()}
        store(cur, dr.arange(T.UInt32, nw * nh) + levels[lvl][0])
        dr.eval(*cur.values())
    dr.eval(*data.values())
    return Pyramid(width, height, levels, data, packs=packs)


def build_fetches(width: int, height: int, n_channels: int) -> int:
    """Fetches (``ssct.work``) of :func:`build` with `n_channels` channels: per level, the
    horizontal pass reads 4 taps per output texel (1 where the source is 1 wide), the
    vertical pass likewise."""
    sizes = level_sizes(width, height)
    n = 0
    for (w, h), (nw, nh) in zip(sizes, sizes[1:]):
        n += nw * h * (1 if w == 1 else 4) + nw * nh * (1 if h == 1 else 4)
    return n_channels * n


def level_for_sigma(sigma, sigmas: list[float]):
    """Continuous mip level whose blur is `sigma` pixels (piecewise-linear
    inverse of `sigmas`, clamped to [0, n_levels - 1])."""
    level = dr.zeros(type(sigma), dr.width(sigma))
    for m in range(len(sigmas) - 1):
        level += dr.clip((sigma - sigmas[m]) / (sigmas[m + 1] - sigmas[m]), 0.0, 1.0)
    return level


def _reads(chain: Pyramid, names) -> list:
    """The buffers a lookup of `names` reads, once each: [(key, packet width,
    [(position in names, component)])]; an unpacked channel is its own buffer of width 1."""
    reads: dict = {}
    for i, name in enumerate(names):
        key, comp, n = chain.packs.get(name, (name, 0, 1))
        reads.setdefault(key, (n, []))[1].append((i, comp))
    return [(key, n, comps) for key, (n, comps) in reads.items()]


def _fetch(chain: Pyramid, names, idx, active):
    """The values of `names` at flat texel `idx`: one gather per buffer, a packet gather
    for a packed one. Returns one Float per name."""
    T = backend.types()
    out = [None] * len(names)
    for key, n, comps in _reads(chain, names):
        if n == 1:
            texel = [dr.gather(T.Float, chain.data[key], idx, active)]
        else:
            texel = dr.gather(packet_type(n), chain.data[key], idx, active)
        for i, comp in comps:
            out[i] = texel[comp]
    return out


def _bilinear(chain: Pyramid, names, x, y, level, active):
    """Bilinear fetch at level-0 pixel coordinates (x, y) from a per-lane
    integer `level` (UInt32). Level-l texel i has its centre at pixel (i + 0.5) * 2^l.
    Works on a pre-convolution chain and on the Hi-Z atlas alike."""
    T = backend.types()
    off = level_offset(chain, level)
    w = level_extent(chain.width, level)
    h = level_extent(chain.height, level)
    s = dr.rcp(T.Float(T.UInt32(1) << level))
    u = dr.clip(x * s - 0.5, 0.0, T.Float(w - 1))
    v = dr.clip(y * s - 0.5, 0.0, T.Float(h - 1))
    x0, y0 = dr.floor(u), dr.floor(v)
    fx, fy = u - x0, v - y0
    ix0, iy0 = T.UInt32(x0), T.UInt32(y0)
    ix1, iy1 = dr.minimum(ix0 + 1, w - 1), dr.minimum(iy0 + 1, h - 1)
    stride = chain.row_stride or w  # the Hi-Z atlas has one row stride for all levels
    t00, t10, t01, t11 = (
        _fetch(chain, names, off + iy * stride + ix, active)
        for ix, iy in ((ix0, iy0), (ix1, iy0), (ix0, iy1), (ix1, iy1))
    )
    return [dr.lerp(dr.lerp(a, b, fx), dr.lerp(c, d, fx), fy) for a, b, c, d in zip(t00, t10, t01, t11)]


def _nearest0(chain: Pyramid, names, x, y, active):
    """The level-0 pixel under (x, y)."""
    T = backend.types()
    ix = dr.clip(T.Int32(dr.floor(x)), 0, chain.width - 1)
    iy = dr.clip(T.Int32(dr.floor(y)), 0, chain.height - 1)
    return _fetch(chain, names, T.UInt32(iy * chain.width + ix), active)


def sample_fetches(chain: Pyramid, names, level, active=True):
    """Per lane, the fetches (``ssct.work``) :func:`sample` makes for the channels `names` at
    `level`: per buffer it reads (a packet of channels counts once), a bilinear tap (4
    texels) at floor(level), the pixel itself (1) where that level is 0, and a second
    bilinear tap where the level has a fraction; a one-level chain reads the pixel only."""
    T = backend.types()
    act = T.Bool(active) if isinstance(active, bool) else active
    n_buffers = len(_reads(chain, names))
    if chain.n_levels == 1:
        return dr.select(act, T.UInt32(n_buffers), T.UInt32(0))
    lv = dr.clip(level, 0.0, float(chain.n_levels - 1))
    l0 = dr.floor(lv)
    n = T.UInt32(4 * n_buffers) + dr.select(T.UInt32(l0) == 0, T.UInt32(n_buffers), T.UInt32(0))
    n += dr.select(lv - l0 > 0, T.UInt32(4 * n_buffers), T.UInt32(0))
    return dr.select(act, n, T.UInt32(0))


def packed_level(buffer, names, width: int, height: int) -> Pyramid:
    """A one-level 'chain' (no blur), what mirror-only frames need, over `buffer`: the
    channels `names` (4) interleaved per pixel, as ``GBuffer.color_target`` holds (r, g, b, m)."""
    key = PACK_SEP.join(names)
    return Pyramid(
        width, height, [(0, width, height)], {key: buffer}, packs={n: (key, c, 4) for c, n in enumerate(names)}
    )


def sample(chain: Pyramid, names, x, y, level, active=True):
    """Trilinear lookup at continuous `level` (Float, clamped to the chain):
    bilinear in levels floor(level) and floor(level) + 1, blended linearly.
    Returns one Float per channel in `names`."""
    T = backend.types()
    if chain.n_levels == 1:
        # a one-level chain (no blur) clamps every level to 0, where the lookup is
        # the pixel itself: nothing else to read
        return _nearest0(chain, names, x, y, active)
    top = float(chain.n_levels - 1)
    lv = dr.clip(level, 0.0, top)
    l0 = dr.floor(lv)
    frac = lv - l0
    i0 = T.UInt32(l0)
    i1 = dr.minimum(i0 + 1, chain.n_levels - 1)
    a = _bilinear(chain, names, x, y, i0, active)
    # level 0 holds point samples (sigma_0 = 0): read the pixel itself there, so a
    # mirror lookup returns exactly the colour of the hit pixel
    a0 = _nearest0(chain, names, x, y, active & (i0 == 0))
    a = [dr.select(i0 == 0, v0, v) for v0, v in zip(a0, a)]
    b = _bilinear(chain, names, x, y, i1, active & (frac > 0))
    return [dr.select(frac > 0, dr.lerp(va, vb, frac), va) for va, vb in zip(a, b)]
