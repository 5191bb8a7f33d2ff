"""harness.scoring.metrics against analytic answers."""

import numpy as np
import pytest

from harness.errors import HarnessError
from harness.scoring import display as Dsp
from harness.scoring import metrics as M

H, W = 24, 40


def _ramp(seed=0):
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.05, 0.9, (H, W, 3)).astype(np.float32)
    img[:, :, 0] += np.linspace(0, 2.0, W, dtype=np.float32)  # some HDR values above 1
    return img


def _mask():
    m = np.zeros((H, W), bool)
    m[6:20, 5:35] = True
    return m


def test_identical_images_are_perfect():
    ref, mask = _ramp(), _mask()
    s = M.score(ref.copy(), ref, mask)
    assert set(s) == set(M.METRIC_KEYS)
    assert s["relmse"] == 0.0
    assert s["flip_hdr"] == 0.0 and s["flip_ldr"] == 0.0
    assert s["ssim"] == pytest.approx(1.0, abs=1e-6)
    assert s["psnr"] == float("inf")
    assert s["delta_e_itp"] == 0.0
    assert s["nonfinite"] == 0


def test_constant_offset_gives_closed_form_relmse():
    r, c = 0.3, 0.05
    ref = np.full((H, W, 3), r, np.float32)
    test = ref + np.float32(c)
    expected = c * c / (r * r + 0.01)
    assert M.relmse(test, ref, _mask()) == pytest.approx(expected, rel=1e-5)
    rmap = M.relmse_map(test, ref, _mask())
    assert np.allclose(rmap[_mask()], expected, rtol=1e-5)
    assert np.isnan(rmap[~_mask()]).all()


def test_constant_offset_psnr_closed_form():
    # below the clip, constant images give a constant display difference d: PSNR = 20 log10(1/d)
    k = 2.0 ** Dsp.DISPLAY["exposure_ev"]
    ref = np.full((H, W, 3), 0.2 / k, np.float32)
    test = np.full((H, W, 3), 0.4 / k, np.float32)
    d = float(Dsp.srgb_oetf(np.float32(0.4)) - Dsp.srgb_oetf(np.float32(0.2)))
    assert M.psnr(test, ref, _mask()) == pytest.approx(20 * np.log10(1 / d), rel=1e-4)


def test_srgb_oetf_is_exact():
    assert Dsp.srgb_oetf(np.float32(0.0)) == 0.0
    assert Dsp.srgb_oetf(np.float32(1.0)) == pytest.approx(1.0, abs=1e-6)
    assert Dsp.srgb_oetf(np.float32(0.0031308)) == pytest.approx(0.0031308 * 12.92, rel=1e-5)
    assert Dsp.srgb_oetf(np.float32(0.5)) == pytest.approx(1.055 * 0.5 ** (1 / 2.4) - 0.055, rel=1e-6)
    assert Dsp.display(np.full((1, 1, 3), 7.0))[0, 0, 0] == pytest.approx(1.0, abs=1e-6)  # clipped
    k = 2.0 ** Dsp.DISPLAY["exposure_ev"]
    assert Dsp.display(np.full((1, 1, 3), 0.5 / k))[0, 0, 0] == pytest.approx(Dsp.srgb_oetf(np.float32(0.5)), rel=1e-5)
    assert Dsp.display(np.full((1, 1, 3), 0.5), exposure_ev=0.0)[0, 0, 0] == pytest.approx(
        Dsp.srgb_oetf(np.float32(0.5)), rel=1e-5
    )


def test_errors_grow_with_the_error():
    ref, mask = _ramp(), _mask()
    small = M.score(ref * 1.05, ref, mask)
    big = M.score(ref * 1.5, ref, mask)
    for k in ("relmse", "flip_hdr", "flip_ldr", "delta_e_itp"):
        assert 0 < small[k] < big[k], k
    assert big["ssim"] < small["ssim"] < 1.0
    assert big["psnr"] < small["psnr"]


def test_mask_is_respected():
    ref, mask = _ramp(), _mask()
    test = ref.copy()
    test[~mask] = 100.0  # garbage where nothing is scored
    s = M.score(test, ref, mask)
    assert s["relmse"] == 0.0 and s["flip_hdr"] == 0.0 and s["flip_ldr"] == 0.0
    assert s["ssim"] == pytest.approx(1.0, abs=1e-6) and s["delta_e_itp"] == 0.0
    # an error inside the mask is seen, and a relMSE over one pixel is that pixel's
    one = np.zeros((H, W), bool)
    one[10, 10] = True
    test2 = ref.copy()
    test2[10, 10] += 0.1
    r = ref[10, 10].astype(np.float64)
    assert M.relmse(test2, ref, one) == pytest.approx(float(np.mean(0.01 / (r * r + 0.01))), rel=1e-4)
    assert M.flip_ldr(test2, ref, mask) > 0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, -0.5])
def test_nonfinite_or_negative_pixels_raise(bad):
    ref, mask = _ramp(), _mask()
    test = ref.copy()
    test[0, 0, 1] = bad  # outside the mask: still fails the run
    test[12, 12, 0] = bad
    assert M.count_nonfinite(test) == 2
    with pytest.raises(HarnessError, match=r"ssct on cylinder.*2 of 960 pixels"):
        M.score(test, ref, mask, label="ssct on cylinder")
    with pytest.raises(HarnessError):
        M.flip_hdr(test, ref, mask)


def test_reference_must_be_finite():
    ref, mask = _ramp(), _mask()
    bad = ref.copy()
    bad[3, 3] = np.inf
    with pytest.raises(HarnessError, match="reference has 1 non-finite"):
        M.score(ref, bad, mask)


def test_shape_mismatch_names_the_shapes():
    ref, mask = _ramp(), _mask()
    with pytest.raises(HarnessError, match=r"test \(24, 39, 3\), reference \(24, 40, 3\)"):
        M.score(ref[:, :-1], ref, mask)
    with pytest.raises(HarnessError, match=r"mask must be \(H, W\) = \(24, 40\), got shape \(24, 39\)"):
        M.score(ref, ref, mask[:, :-1])
    with pytest.raises(HarnessError, match=r"\(H, W, 3\), got shape \(24, 40\)"):
        M.relmse(ref[..., 0], ref[..., 0], mask)
    with pytest.raises(HarnessError, match="selects no pixel"):
        M.score(ref, ref, np.zeros((H, W), bool))


def test_config_is_pinned_and_flip_honours_it():
    cfg = M.metric_config()
    assert cfg["relmse"]["eps"] == 0.01 and "eps" in cfg["relmse"]["formula"]
    hdr = cfg["flip_hdr"]
    assert hdr["tonemapper"] == hdr["tonemapper"].lower()
    assert (hdr["start_exposure"], hdr["stop_exposure"], hdr["num_exposures"]) == (1.0, 5.0, 3)
    assert cfg["display"]["exposure_ev"] == 3.0
    assert cfg["ssim"]["data_range"] == 1.0 and cfg["ssim"]["channel_axis"] == -1
    assert cfg["delta_e_itp"]["luminance_cd_m2"] == 203.0
    cfg["relmse"]["eps"] = 5  # a copy: the module's config is untouched
    assert M.METRIC_CONFIG["relmse"]["eps"] == 0.01


def test_colorize_uses_fixed_scale():
    v = np.array([[0.0, 1.0, np.nan]])
    rgb = Dsp.colorize(v, "flip_ldr")
    assert rgb.shape == (1, 3, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0, 2]) == (40, 40, 40)
    # the same value maps to the same colour whatever else is in the image
    a = Dsp.colorize(np.array([[1e-2, 1e-4]]), "relmse")
    b = Dsp.colorize(np.array([[1e-2, 10.0]]), "relmse")
    assert (a[0, 0] == b[0, 0]).all()


def test_score_subset():
    ref, mask = _ramp(), _mask()
    full = M.score(ref * 1.1, ref, mask)
    part = M.score(ref * 1.1, ref, mask, keys=("flip_hdr", "relmse"))
    assert list(part) == ["relmse", "flip_hdr", "nonfinite"]
    assert part["relmse"] == full["relmse"] and part["flip_hdr"] == full["flip_hdr"]
    with pytest.raises(HarnessError, match="unknown metric"):
        M.score(ref, ref, mask, keys=("flip",))


def test_too_small_for_ssim_is_a_harness_error():
    assert M.MIN_SIDE == 11
    img = np.full((10, 40, 3), 0.1, np.float32)
    with pytest.raises(HarnessError, match=r"at least 11x11 pixels.*got 40x10"):
        M.score(img, img, np.ones((10, 40), bool))
    img = np.full((11, 11, 3), 0.1, np.float32)
    assert M.score(img, img, np.ones((11, 11), bool))["ssim"] == pytest.approx(1.0)
