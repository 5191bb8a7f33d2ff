"""HDR-FLIP on Dr.Jit (harness.scoring.flip) against the flip-evaluator package, pixel by pixel.

The test images are what the scoring sees: method outputs on a synthetic frame against another
method's, an HDR gradient over more stops than the pinned exposures, noise,
hard edges and masked-out (zero) regions.
"""

import numpy as np
import pytest

from harness.frames import synthetic
from harness.scoring import metrics
from harness.scoring import verdict as V
from harness.scoring.flip import FlipTarget, exposures, feature_filter, spatial_filters
from ssct import METHODS

pytestmark = pytest.mark.usefixtures("llvm_kernels")

P = metrics.FLIP_HDR
#: Where two nearly identical images have nearly equal edge magnitudes, dE_f = sqrt(k |e_r - e_t|)
#: turns a one-ulp difference of single precision into ~1e-4 of dE_f: a handful of pixels of an
#: image differ by up to a few 1e-5 from flip-evaluator's; the means agree to ~1e-8.
PIXEL_TOL, PIXEL_SHARE, PIXEL_MAX, MEAN_TOL = 1e-5, 0.995, 5e-5, 1e-6


def _package_map(ref, test):
    import flip_evaluator

    err, _, _ = flip_evaluator.evaluate(ref, test, "HDR", applyMagma=False, parameters=dict(P))
    return np.asarray(err, np.float32).reshape(ref.shape[:2])


def _pairs():
    """(name, reference, test, mask): HDR images as the scoring passes them (zero off the mask)."""
    out = []
    frame = synthetic.floor_and_wall(160, 96, roughness=0.1).frame()
    ref = frame.specular_albedo * METHODS["sssr"](frame).radiance  # a glossy image with its noise
    mask = frame.reflective
    for name in ("sslr", "hzct", "ssct"):
        out.append((name, ref, frame.specular_albedo * METHODS[name](frame).radiance, mask))
    rng = np.random.default_rng(7)
    H, W = 90, 140
    y, x = np.mgrid[0:H, 0:W]
    grad = np.exp2((x / W) * 12.0 - 6.0)[..., None] * np.array([1.0, 0.7, 0.4])  # 2^-6 .. 2^6
    edges = np.where(((x // 17) + (y // 11)) % 2 == 0, 3.0, 0.05)[..., None] * np.array([0.2, 1.0, 0.6])
    base = (grad + edges).astype(np.float32)
    noisy = (base * (1 + 0.2 * rng.standard_normal(base.shape))).clip(0).astype(np.float32)
    hole = np.ones((H, W), bool)
    hole[30:60, 50:100] = False
    out += [("hdr noise", base, noisy, hole), ("hdr shift", base, np.roll(base, 2, axis=1), hole)]
    return out


@pytest.mark.parametrize("case", range(5))  # 3 method images, 2 HDR patterns
def test_the_map_matches_flip_evaluator(case):
    name, ref, test, mask = _pairs()[case]
    r, t = (np.where(mask[..., None], a, 0).astype(np.float32) for a in (ref, test))
    want = _package_map(r, t)
    got = metrics.hdr_target(ref, mask).error_map(t)
    d = np.abs(got - want)
    assert got.shape == want.shape and got.dtype == np.float32
    assert want[mask].mean() > 1e-3, name  # a real difference, not a trivial 0
    assert abs(got[mask].mean() - want[mask].mean()) <= MEAN_TOL, name
    assert np.mean(d <= PIXEL_TOL) >= PIXEL_SHARE, (name, np.quantile(d, 0.999))
    assert d.max() <= PIXEL_MAX, (name, d.max())


def test_identical_images_score_zero_and_the_mean_is_flip_hdr():
    _, ref, test, mask = _pairs()[0]
    target = metrics.hdr_target(ref, mask)
    assert np.array_equal(target.error_map(np.where(mask[..., None], ref, 0)), np.zeros(mask.shape, np.float32))
    m = metrics.flip_hdr_map(test, ref, mask)
    assert np.isnan(m[~mask]).all()
    assert metrics.flip_hdr(test, ref, mask) == pytest.approx(float(m[mask].mean()), abs=1e-7)


def test_the_filters_are_normalised_as_the_paper_says():
    ycx, cz = spatial_filters(67.0)
    assert ycx.shape == cz.shape == (21, 2)  # radius ceil(3 sqrt(0.04 / (2 pi^2)) 67) = 10
    np.testing.assert_allclose(ycx.sum(axis=0), 1.0, atol=1e-6)
    assert np.hypot(*cz.sum(axis=0)) == pytest.approx(1.0, abs=1e-6)
    f = feature_filter(67.0)
    assert f.shape == (19, 3)  # sigma = 0.5 * 0.082 * 67 = 2.747, radius ceil(3 sigma) = 9
    assert f[:, 0].sum() == pytest.approx(1.0, abs=1e-6)
    for k in (1, 2):
        assert f[f[:, k] > 0, k].sum() == pytest.approx(1.0, abs=1e-6)
        assert f[f[:, k] < 0, k].sum() == pytest.approx(-1.0, abs=1e-6)
    np.testing.assert_allclose(exposures(-1.0, 3.0, 3), [-1.0, 1.0, 3.0])


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"count": 1}, "at least 2 exposures"),
        ({"start": 2.0, "stop": 1.0}, "start <= stop"),
        ({"tonemapper": "hable"}, "tone mapper 'hable'"),
    ],
)
def test_bad_settings_are_named(kwargs, words):
    args = dict(ppd=67.0, start=-1.0, stop=3.0, count=3) | kwargs
    with pytest.raises(Exception, match=words):
        FlipTarget(np.zeros((8, 8, 3), np.float32), **args)
    with pytest.raises(Exception, match=r"shape \(8, 9, 3\), the reference \(8, 8, 3\)"):
        FlipTarget(np.zeros((8, 8, 3), np.float32), ppd=67.0, start=-1.0, stop=3.0, count=3).error_map(
            np.zeros((8, 9, 3))
        )


def test_each_distinct_output_costs_one_map_per_seed():
    """Identical outputs share their FLIP maps and their score; a different output gets its own."""
    _, ref, test, mask = _pairs()[0]
    refs = type("R", (), {"reflection": ref, "reflection_seed2": ref * 1.01})()
    truth = V.Truth.of(refs, mask)
    a = V.score_output(test, truth, keys=V.HEADLINE)
    b = V.score_output(test.copy(), truth, keys=V.HEADLINE)
    assert truth.flip_evaluations == 2 and truth.outputs_scored == 2
    assert a.metrics == b.metrics and a.metrics is not b.metrics
    V.score_output(test * 1.5, truth, keys=V.HEADLINE)
    assert truth.flip_evaluations == 4 and truth.outputs_scored == 3
