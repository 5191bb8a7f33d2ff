"""The hierarchical traversals' level rule after a crossing (``hiz_climb``).

'parent' goes up a level only where the crossed edge is also an edge of the parent cell;
'always' (the book, FidelityFX) goes up after every crossing. Staying on the sibling's level
never skips a cell the book's rule would visit, so both must find the same hits at the same t,
bit for bit, in fewer iterations; the published presets keep the book's rule.
"""

import numpy as np
import pyramid_numpy
import pytest

from harness.frames import synthetic
from ssct import HZCTSettings, SSSRSettings, backend, pyramid, raysetup, trace_closest, trace_hiz
from ssct.methods import PAPER


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_cell_exit_says_which_edges_the_parent_shares(direction):
    """Moving +x the edge ahead of cell c is c + 1, moving -x it is c: a parent edge iff even."""
    T = backend.types()
    W, H = 64, 8
    pyr = pyramid.build_hiz(T.Float(np.full(W * H, 5.0, np.float32)), W, H)
    n = W
    f = lambda v: T.Float(np.full(n, v, np.float32))  # noqa: E731
    x0 = np.arange(n, dtype=np.float32) + 0.5
    rays = raysetup.Rays(
        T.UInt32(np.zeros(n, np.uint32)),
        T.Float(x0),
        f(H / 2),
        f(0.1),
        f(direction),
        f(0.0),
        f(-1e-4),
        f(W),
        f(0.5),
        f(0.0),
        f(0.8),
        T.Bool(np.zeros(n, bool)),
    )
    k = trace_hiz.RayConsts(rays)
    for level in range(4):
        _, cx, cy, w, h = trace_hiz.probe_cell(pyr, rays, k, T.Float(np.zeros(n, np.float32)), level)
        t, leaves = trace_hiz.cell_exit(pyr, rays, k, cx, cy, w, h, level, parent=True)
        c = np.asarray(cx).astype(np.int64)
        edge = c + 1 if direction > 0 else c
        np.testing.assert_array_equal(np.asarray(leaves), edge % 2 == 0)
        # the t is cell_exit's own, with or without the parent test
        np.testing.assert_array_equal(np.asarray(t), np.asarray(trace_hiz.cell_exit(pyr, rays, k, cx, cy, w, h, level)))


def _traversals(pyr, gb):
    return {
        "hiz book": lambda r, climb: trace_hiz.trace(pyr, r, 1000, None, climb),
        "hiz thick": lambda r, climb: trace_hiz.trace(pyr, r, 1000, 0.02, climb),
        "closest": lambda r, climb: trace_closest.trace(pyr, gb, r, 1000, 0.02, None, climb),
    }


@pytest.mark.parametrize("scene", ["floor_and_wall", "looking_down"])
@pytest.mark.parametrize("kind", ["hiz book", "hiz thick", "closest"])
def test_staying_in_the_parent_finds_the_same_hits_in_fewer_iterations(scene, kind):
    frame = getattr(synthetic, scene)(160, 120).frame()
    gb, _, rays = pyramid_numpy.rays_for_frame(frame)
    pyr = pyramid.build_hiz(gb.depth, gb.width, gb.height, gb.q_lo, gb)
    run = _traversals(pyr, gb)[kind]
    book = [np.asarray(v) for v in run(rays, "always")]
    ours = [np.asarray(v) for v in run(rays, "parent")]
    assert book[0].sum() > 1000, "the frame should give hits"
    np.testing.assert_array_equal(ours[0], book[0])
    np.testing.assert_array_equal(ours[1][book[0]], book[1][book[0]])
    # measured 0.85-0.94 of the book's iterations on these frames
    assert ours[2].sum() <= 0.95 * book[2].sum(), (ours[2].sum(), book[2].sum())


def test_presets_keep_the_books_rule_and_a_bad_rule_is_named():
    assert HZCTSettings().hiz_climb == "parent" and SSSRSettings().hiz_climb == "parent"
    for name in ("hzct", "ssct", "sssr"):
        assert PAPER[name].hiz_climb == "always", name
    with pytest.raises(ValueError, match="hiz_climb must be one of 'parent', 'always', got 'up'"):
        HZCTSettings(hiz_climb="up")
    with pytest.raises(ValueError, match="SSSRSettings.hiz_climb"):
        SSSRSettings(hiz_climb="up")
