"""The tracing kernels' data layouts and lane independence.

The loops read interleaved copies of their inputs (packet gathers: the Hi-Z
traversal's (q_near, q_back) pairs, the marches' (q, dq/dx, dq/dy) per pixel, the
G-buffer's normal-depth texels, the pre-convolution chain's packed channels);
these must hold exactly the planar values. And every ray must be traced on its
own: the result of a ray may not depend on which other rays share its SIMD
packet, so any subset of the rays, of any (odd) size, traced alone gives
bit for bit the results of the whole set.
"""

import drjit as dr
import numpy as np
import pyramid_numpy
import pytest

from harness.frames import synthetic
from ssct import backend, buffers, preconvolve, pyramid, raysetup, trace_hiz, trace_linear
from ssct.buffers import GBuffer


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (7, 1), (13, 7), (61, 97)])
@pytest.mark.parametrize("with_back", [False, True])
def test_traversal_pair_buffer_holds_the_planes(shape, with_back):
    T = backend.types()
    rng = np.random.default_rng(shape[0] * 7 + shape[1])
    depth = rng.uniform(0.5, 50.0, shape).astype(np.float32)
    depth[rng.random(shape) < 0.1] = np.inf
    q_lo = T.Float(rng.uniform(0.0, 2.0, depth.size).astype(np.float32)) if with_back else None
    H, W = shape
    pyr = pyramid.build_hiz(T.Float(depth.ravel()), W, H, q_lo)
    pair = np.asarray(pyr.data[pyramid.TRAVERSAL_PAIR]).reshape(-1, 2)
    back = "q_back" if with_back else "q_far"
    for lvl, (off, w, h) in enumerate(pyr.levels):
        rows = off // W + np.arange(h)
        at = (rows[:, None] * W + np.arange(w)[None, :]).ravel()
        np.testing.assert_array_equal(pair[at, 0], pyramid_numpy.level_numpy(pyr, "q_near", lvl).ravel())
        np.testing.assert_array_equal(pair[at, 1], pyramid_numpy.level_numpy(pyr, back, lvl).ravel())


def test_packed_plane_lookup_equals_planar_lookup():
    T = backend.types()
    frame = synthetic.floor_and_wall(width=97, height=61).frame()
    gb = GBuffer.from_frame(frame)
    rng = np.random.default_rng(3)
    x = rng.uniform(-2.0, gb.width + 2.0, 5001).astype(np.float32)
    y = rng.uniform(-2.0, gb.height + 2.0, 5001).astype(np.float32)
    xs, ys = T.Float(x), T.Float(y)
    pix, ix, iy = buffers.pixel_xy(gb, xs, ys)
    packed = buffers.plane_pack(gb)
    a = np.asarray(buffers.plane_q_packed(packed, pix, ix, iy, xs, ys))
    planar = T.Array4f(*(dr.gather(T.Float, c, pix) for c in (gb.inv_depth, gb.dqdx, gb.dqdy)), 0.0)
    b = np.asarray(buffers.plane_q_at(planar, ix, iy, xs, ys))
    np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))
    # truncation in pixel_xy is floor wherever the clamp does not decide
    fx = np.clip(np.floor(x), 0, gb.width - 1).astype(np.int64)
    fy = np.clip(np.floor(y), 0, gb.height - 1).astype(np.int64)
    np.testing.assert_array_equal(np.asarray(pix), fy * gb.width + fx)


def test_gbuffer_targets_hold_the_planar_values():
    T = backend.types()
    gb = GBuffer.from_frame(synthetic.floor_and_wall(width=37, height=23).frame())
    pix = T.UInt32(np.random.default_rng(5).integers(0, gb.width * gb.height, 999).astype(np.uint32))
    active = T.Bool(np.arange(999) % 5 != 0)
    surf = buffers.surface_fetch(gb, pix, active)
    planar = [dr.gather(T.Float, c, pix, active) for c in (*gb.normal, gb.inv_depth)]
    for k in range(4):
        np.testing.assert_array_equal(np.asarray(surf[k]).view(np.uint32), np.asarray(planar[k]).view(np.uint32))
    texel = buffers.color_fetch(gb, pix, active)
    planar = [dr.gather(T.Float, c, pix, active) for c in (*gb.color, gb.geometry)]
    for k in range(4):
        np.testing.assert_array_equal(np.asarray(texel[k]).view(np.uint32), np.asarray(planar[k]).view(np.uint32))


def _unpacked(chain):
    """The same chain with every channel in a plain buffer of its own."""
    data = {name: pyramid_numpy.channel(chain, name) for name in chain.packs}
    data.update({k: v for k, v in chain.data.items() if preconvolve.PACK_SEP not in k})
    return pyramid.Pyramid(chain.width, chain.height, chain.levels, data)


@pytest.mark.parametrize("n_channels", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("shape", [(1, 1), (13, 7), (61, 97)])
def test_packed_chain_lookups_equal_planar_lookups(n_channels, shape):
    """A lookup of any subset of the channels, in any order, at any level, reads from the
    packets exactly what planar buffers hold, and counts one fetch per buffer it reads."""
    T = backend.types()
    H, W = shape
    rng = np.random.default_rng(n_channels * 100 + W)
    names = [f"c{k}" for k in range(n_channels)]
    chain = preconvolve.build({n: T.Float(rng.random(W * H).astype(np.float32)) for n in names}, W, H)
    assert sorted(set(chain.packs) | {k for k in chain.data if preconvolve.PACK_SEP not in k}) == sorted(names)
    plain = _unpacked(chain)
    n = 777
    x = T.Float(rng.uniform(-1.0, W + 1.0, n).astype(np.float32))
    y = T.Float(rng.uniform(-1.0, H + 1.0, n).astype(np.float32))
    level = T.Float(rng.uniform(0.0, chain.n_levels, n).astype(np.float32))
    active = T.Bool(rng.random(n) < 0.9)
    for pick in (names, names[::-1], names[1::2] or names, [names[-1], names[0]]):
        a = preconvolve.sample(chain, tuple(pick), x, y, level, active)
        b = preconvolve.sample(plain, tuple(pick), x, y, level, active)
        for va, vb in zip(a, b):
            np.testing.assert_array_equal(np.asarray(va).view(np.uint32), np.asarray(vb).view(np.uint32))
        buffers_read = len({chain.packs.get(p, (p,))[0] for p in pick})
        f_packed = np.asarray(preconvolve.sample_fetches(chain, tuple(pick), level, active))
        f_plain = np.asarray(preconvolve.sample_fetches(plain, tuple(pick), level, active))
        np.testing.assert_array_equal(f_packed * len(set(pick)), f_plain * buffers_read)


def _kernels(gb, rays, pyr):
    """Each tracing kernel as rays -> tuple of numpy outputs."""

    def hiz(r, thick):
        return trace_hiz.trace(pyr, r, 64, 0.1 if thick else None)

    def sslr(r):
        return trace_linear.march(
            gb, r, first_step=1.0, growth=1.0, max_steps=200, edge_tries=0, refine_steps=8, thickness=0.1
        )

    def fallback(r):
        return trace_linear.march(
            gb, r, first_step=1.0, growth=1.5, max_steps=40, edge_tries=3, refine_steps=30, thickness=0.1
        )

    return {
        "hiz book": lambda r: hiz(r, False),
        "hiz thick": lambda r: hiz(r, True),
        "sslr march": sslr,
        "fallback march": fallback,
    }


@pytest.mark.parametrize("name", ["hiz book", "hiz thick", "sslr march", "fallback march"])
def test_rays_are_traced_independently_of_their_packet(name):
    T = backend.types()
    frame = synthetic.floor_and_wall(width=97, height=61).frame()
    gb, _, rays = pyramid_numpy.rays_for_frame(frame)
    pyr = pyramid.build_hiz(gb.depth, gb.width, gb.height, gb.q_lo)
    run = _kernels(gb, rays, pyr)[name]
    n = dr.width(rays.x0)
    full = [np.asarray(v) for v in run(rays)]
    assert full[0].any(), "the frame should give hits"
    rng = np.random.default_rng(11)
    # odd-sized subsets (shuffled, so rays meet other packet neighbours), a pair and single rays
    subsets = [rng.permutation(n)[:k] for k in (n // 3 | 1, 17, 2)] + [[int(i)] for i in rng.integers(0, n, 5)]
    for sub in subsets:
        lanes = T.UInt32(np.asarray(sub, dtype=np.uint32))
        part = [np.asarray(v) for v in run(raysetup.take(rays, lanes))]
        for a, b in zip(full, part):
            np.testing.assert_array_equal(a[np.asarray(sub)], b)


def test_march_refinement_stops_where_float32_does():
    """The refinement stops a lane once a halving moves neither end of its interval (an ulp of t):
    30 and 60 allowed halvings give the same hits, t and halvings, every found lane halves at least
    once and below 30 times (a 1-4 px step reaches an ulp in about 20), and lanes that found
    nothing take none."""
    frame = synthetic.floor_and_wall(width=97, height=61).frame()
    gb, _, rays = pyramid_numpy.rays_for_frame(frame)

    def march(refine):
        out = trace_linear.march(
            gb, rays, first_step=1.0, growth=1.5, max_steps=40, edge_tries=3, refine_steps=refine, thickness=0.1
        )
        return [np.asarray(v) for v in out]

    found, t, steps, halvings = march(30)
    assert found.any()
    for a, b in zip((found, t, steps, halvings), march(60)):
        np.testing.assert_array_equal(a, b)
    assert halvings[found].min() >= 1 and halvings[found].max() < 30
    assert not halvings[~found].any()
    assert march(4)[3][found].max() == 4  # a budget below the ulp's stops at the budget


def test_packet_type_names_a_bad_width():
    T = backend.types()
    assert pyramid.packet_type(2) is T.Array2f and pyramid.packet_type(4) is T.Array4f
    with pytest.raises(ValueError, match="2 or 4 floats, got 3"):
        pyramid.packet_type(3)


@pytest.mark.parametrize("mask", [True, False])
def test_trace_buffer_packs_each_composite_lookup_into_the_fewest_packets(mask):
    """SSLR's chain order (sslr.trace_buffer_order): the colour lookup reads one packet without
    the mask (r, g, b, m) and two with it (r, g, b, m, t); the miss-distance lookup (d, m) one."""
    from ssct import SSLRSettings, sslr

    T = backend.types()
    W, H = 16, 8
    order = sslr.trace_buffer_order(SSLRSettings(mask=mask))
    assert sorted(order) == sorted(("rm", "gm", "bm", "m", "t", "dm"))
    chain = preconvolve.build({k: T.Float(np.ones(W * H, np.float32)) for k in order}, W, H)
    one = T.Float(np.array([1.0], np.float32))  # level 1, a whole level: 4 texels per packet
    colour = ("rm", "gm", "bm", "m", "t") if mask else ("rm", "gm", "bm", "m")
    assert np.asarray(preconvolve.sample_fetches(chain, colour, one))[0] == 4 * (2 if mask else 1)
    if mask:
        assert np.asarray(preconvolve.sample_fetches(chain, ("dm", "m"), one))[0] == 4


def test_coherent_order_groups_each_block_by_direction():
    """raysetup.coherent_order: a permutation of the lanes that keeps every block of
    COHERENT_BLOCK lanes in its place and sorts it by the sector of the screen direction."""
    T = backend.types()
    frame = synthetic.floor_and_wall(width=97, height=61).frame()
    _, _, rays = pyramid_numpy.rays_for_frame(frame)
    n = dr.width(rays.x0)
    rng = np.random.default_rng(3)
    lanes_np = rng.permutation(n).astype(np.uint32)[: n - 5]  # any subset, in any order
    # give the rays unrelated directions, as SSSR's stochastic rays have
    angle = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
    rays.dx, rays.dy = T.Float(np.cos(angle)), T.Float(np.sin(angle))
    out = np.asarray(raysetup.coherent_order(rays, T.UInt32(lanes_np)))
    B, S = raysetup.COHERENT_BLOCK, raysetup.DIRECTION_SECTORS
    assert np.array_equal(np.sort(out), np.sort(lanes_np))
    sector = np.clip(np.floor((np.arctan2(np.sin(angle), np.cos(angle)) + np.pi) * (S / (2 * np.pi))), 0, S - 1)
    for b in range(0, len(out), B):
        assert set(out[b : b + B]) == set(lanes_np[b : b + B])
        assert np.all(np.diff(sector[out[b : b + B]]) >= 0)
    assert len(out) > B, "the test needs more than one block"
