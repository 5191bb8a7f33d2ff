"""Pre-convolution chain: normalised weights, the blur it claims, masks."""

import numpy as np
import pyramid_numpy
import pytest

from ssct import backend, preconvolve


def _chain(img: np.ndarray, **extra):
    T = backend.types()
    H, W = img.shape
    chans = {"v": T.Float(img.astype(np.float32).ravel())}
    chans.update({k: T.Float(v.astype(np.float32).ravel()) for k, v in extra.items()})
    return preconvolve.build(chans, W, H)


def test_kernel_weights_sum_to_one():
    assert sum(preconvolve.KERNEL) == pytest.approx(1.0)
    for shape in [(1, 1), (3, 5), (13, 7), (40, 64)]:
        c = _chain(np.full(shape, 3.25))
        np.testing.assert_allclose(pyramid_numpy.channel(c, "v").numpy(), 3.25, rtol=1e-6)


def test_level_sigma_matches_impulse_response():
    """The spatial spread of an impulse through the chain equals the tabulated sigma."""
    W = H = 128
    img = np.zeros((H, W))
    img[64, 64] = 1.0
    c = _chain(img)
    sig = preconvolve.level_sigmas(c.n_levels)
    for lvl in (1, 2, 3):
        a = pyramid_numpy.level_numpy(c, "v", lvl)
        h, w = a.shape
        s = 2**lvl
        x = (np.arange(w) + 0.5) * s  # texel centres in level-0 pixels
        px = a.sum(0) / a.sum()
        mean = (px * x).sum()
        var = (px * (x - mean) ** 2).sum()
        # texels integrate s pixels (box variance s^2/12 on top of the blur)... they point-sample here
        assert np.sqrt(var) == pytest.approx(sig[lvl], rel=0.15)


def test_premultiplied_mask_never_bleeds_black():
    """Blurring (colour * mask, mask) and dividing keeps the colour of the
    masked region exact next to masked-out black pixels."""
    H, W = 32, 32
    mask = np.zeros((H, W))
    mask[:, :16] = 1.0
    col = np.where(mask > 0, 2.0, 0.0)
    c = _chain(col * mask, m=mask)
    T = backend.types()
    x = T.Float(np.full(8, 8.5, np.float32))
    y = T.Float(np.linspace(4, 28, 8).astype(np.float32))
    for level in (0.0, 1.5, 3.0):
        v, m = preconvolve.sample(c, ("v", "m"), x, y, T.Float(np.full(8, level, np.float32)))
        np.testing.assert_allclose(v.numpy() / m.numpy(), 2.0, rtol=1e-5)


def test_level_zero_lookup_is_the_pixel_itself():
    rng = np.random.default_rng(0)
    img = rng.random((9, 11))
    c = _chain(img)
    T = backend.types()
    ys, xs = np.mgrid[0:9, 0:11]
    x = T.Float((xs + 0.3).ravel().astype(np.float32))
    y = T.Float((ys + 0.8).ravel().astype(np.float32))
    (v,) = preconvolve.sample(c, ("v",), x, y, T.Float(np.zeros(99, np.float32)))
    np.testing.assert_allclose(v.numpy(), img.ravel(), rtol=1e-6)
