"""Hi-Z pyramid and pre-integrated visibility against numpy references."""
import numpy as np
import pytest

from ssct import pyramid


def reduce_np(a: np.ndarray, op) -> np.ndarray:
    """One pyramid level in numpy: 2x2 blocks, plus the 3rd column/row of the
    last cell of an odd-sized axis (vectorised)."""
    h, w = a.shape
    nh, nw = max(h // 2, 1), max(w // 2, 1)

    def axis_blocks(n, nn):
        if n == 1:
            return [np.zeros(nn, int)]
        idx = [2 * np.arange(nn), 2 * np.arange(nn) + 1]
        if n % 2:
            extra = 2 * np.arange(nn) + 1
            extra[-1] = n - 1
            idx.append(extra)            # duplicates a covered texel except for the last cell
        return idx

    out = None
    for ys in axis_blocks(h, nh):
        for xs in axis_blocks(w, nw):
            v = a[np.ix_(ys, xs)]
            out = v if out is None else op(out, v)
    return out


def levels_np(a, op):
    out = [a]
    while out[-1].shape != (1, 1):
        out.append(reduce_np(out[-1], op))
    return out


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (7, 1), (3, 5), (13, 7), (1081, 1921)])
def test_hiz_matches_numpy_and_is_conservative(shape):
    rng = np.random.default_rng(shape[0] * 31 + shape[1])
    depth = rng.uniform(0.5, 50.0, shape).astype(np.float32)
    depth[rng.random(shape) < 0.1] = np.inf
    pyr = pyramid.build(depth, with_visibility=False)
    q = np.where(np.isfinite(depth), 1.0 / depth, 0.0).astype(np.float32)
    ref_near = levels_np(q, np.maximum)
    ref_far = levels_np(np.where(np.isfinite(depth), q, np.inf), np.minimum)
    assert pyr.n_levels == len(ref_near)
    for lvl in range(pyr.n_levels):
        np.testing.assert_array_equal(pyr.level_numpy("q_near", lvl), ref_near[lvl])
        np.testing.assert_array_equal(pyr.level_numpy("q_far", lvl), ref_far[lvl])
    # conservative: the cell of every pixel at every level bounds that pixel
    H, W = shape
    ys, xs = np.mgrid[0:H, 0:W]
    for lvl in range(pyr.n_levels):
        _, w, h = pyr.levels[lvl]
        cell = pyr.level_numpy("q_near", lvl)[np.minimum(ys >> lvl, h - 1), np.minimum(xs >> lvl, w - 1)]
        assert (cell >= q).all()


def test_visibility_bounded_flat_plane_and_step():
    rng = np.random.default_rng(3)
    depth = rng.uniform(1, 100, (37, 53)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = np.inf
    pyr = pyramid.build(depth, with_visibility=True)
    v = pyr.data["visibility"].numpy()
    assert np.isfinite(v).all() and v.min() >= 0.0 and v.max() <= 1.0

    flat = np.full((16, 16), 5.0, np.float32)
    pyr = pyramid.build(flat, with_visibility=True)
    for lvl in range(pyr.n_levels):
        np.testing.assert_allclose(pyr.level_numpy("visibility", lvl), 1.0)

    # a depth step: left half at z = 2, right half at z = 10. Cells straddling
    # the step are half on their front surface.
    step = np.full((16, 16), 10.0, np.float32)
    step[:, :8] = 2.0
    pyr = pyramid.build(step, with_visibility=True)
    np.testing.assert_allclose(pyr.level_numpy("visibility", 1), 1.0)     # no 2x2 cell straddles x = 8
    np.testing.assert_allclose(pyr.level_numpy("visibility", 4), 0.5)     # the root holds both halves


def test_visibility_of_a_gentle_slope_stays_near_one():
    """A plane whose depth varies within the band keeps (almost) full visibility,
    unlike the book's printed ratio, which divides by the tiny depth range."""
    z = np.linspace(5.0, 5.2, 32, dtype=np.float32)[None, :].repeat(32, 0)
    pyr = pyramid.build(z, with_visibility=True)
    for lvl in range(pyr.n_levels):
        assert pyr.level_numpy("visibility", lvl).min() > 0.6
