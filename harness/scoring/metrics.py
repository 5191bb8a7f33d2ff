"""Image error metrics for screen-space reflections against a path-traced reference.

Every metric compares a *test* image (``frame.specular_albedo * reflection.radiance``)
with a *reference* image (``References.reflection``, or the oracle), both linear
HDR RGB of shape ``(H, W, 3)``, over the reflective pixels only (a boolean
``(H, W)`` mask, ``frame.reflective``). All parameters are pinned in
:data:`METRIC_CONFIG`; numbers are only comparable under the same config, which
is why every report and ``results.json`` carries it.

Masking, per metric:

* relMSE, PSNR, ΔE ITP are per-pixel: they are computed on the masked pixels
  alone.
* HDR-FLIP, LDR-FLIP and SSIM look at neighbourhoods. They are evaluated on the
  full image with every non-reflective pixel set to 0 in *both* images, and the
  per-pixel map is then averaged over the reflective pixels only. Pixels outside
  the mask therefore contribute nothing (they are equal), but a reflective pixel
  next to the mask border sees black neighbours in both images.

Non-finite and negative test pixels are never scored: :func:`score` counts them
over the whole image and raises :class:`~harness.errors.HarnessError`. The
reference must be finite and non-negative (a single ``inf`` in the reference
makes HDR-FLIP report a perfect score).
"""

from __future__ import annotations

import copy
import functools
import importlib.metadata
import os

import numpy as np

from harness.errors import HarnessError
from harness.frames import noise
from harness.scoring.display import DISPLAY, ERROR_SCALES, display
from harness.scoring.flip import FlipTarget

__all__ = [
    "METRIC_CONFIG",
    "METRIC_KEYS",
    "RELMSE_FORMULA",
    "score",
    "relmse",
    "relmse_map",
    "flip_hdr",
    "flip_hdr_map",
    "hdr_target",
    "hdr_map",
    "flip_ldr",
    "flip_ldr_map",
    "ssim",
    "psnr",
    "delta_e_itp",
    "count_nonfinite",
    "error_maps",
    "metric_config",
    "MIN_SIDE",
]

#: The keys of :func:`score`'s result, in report order.
METRIC_KEYS = ("relmse", "flip_hdr", "flip_ldr", "ssim", "psnr", "delta_e_itp", "nonfinite")

RELMSE_EPS = noise.RELMSE_EPS  # one definition, shared with the references (harness.frames.noise)
RELMSE_FORMULA = (
    "relMSE = mean over reflective pixels p and channels c of "
    "(x[p,c] - r[p,c])^2 / (r[p,c]^2 + eps), eps = 0.01; "
    "x = specular_albedo * radiance (test), r = reference, linear HDR RGB"
)

#: FLIP's pixels per degree: the default viewing condition of FLIP (0.7 m from a
#: 0.7 m wide 4K monitor). FLIP depends strongly on it; never compare across values.
FLIP_PPD = 67.0
#: HDR-FLIP exposure range, pinned (FLIP's automatic range depends on the reference): 3 exposures
#: 2 stops apart, centred on the display exposure.
FLIP_HDR = {
    "ppd": FLIP_PPD,
    "startExposure": DISPLAY["exposure_ev"] - 2.0,
    "stopExposure": DISPLAY["exposure_ev"] + 2.0,
    "numExposures": 3,
    "tonemapper": "aces",
}  # the C++ side only honours lowercase tone-mapper names

SSIM = {
    "data_range": 1.0,
    "channel_axis": -1,
    "gaussian_weights": True,
    "sigma": 1.5,
    "use_sample_covariance": False,
}  # Wang et al. 2004 settings
#: The smallest image side SSIM can score: scikit-image's Gaussian window is
#: 2 * int(3.5 * sigma + 0.5) + 1 pixels wide (11 for sigma 1.5).
MIN_SIDE = 2 * int(3.5 * SSIM["sigma"] + 0.5) + 1

DELTA_E_ITP = {
    "luminance_cd_m2": 203.0,
    "primaries": "BT.709 -> BT.2020 (colour.matrix_RGB_to_RGB, CAT02)",
    "method": "ITU-R BT.2100-2 PQ",
}


def _version(pkg: str) -> str:
    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


METRIC_CONFIG = {
    "test_image": "specular_albedo * radiance",
    "mask": "frame.reflective; per-pixel metrics use the masked pixels only; FLIP and SSIM run on the full "
    "image with non-reflective pixels set to 0 in both images, and their maps are averaged over "
    "the reflective pixels",
    "relmse": {"eps": RELMSE_EPS, "formula": RELMSE_FORMULA},
    "flip_hdr": {
        "ppd": FLIP_HDR["ppd"],
        "start_exposure": FLIP_HDR["startExposure"],
        "stop_exposure": FLIP_HDR["stopExposure"],
        "num_exposures": FLIP_HDR["numExposures"],
        "tonemapper": FLIP_HDR["tonemapper"],
        "input": "linear HDR RGB (numpy arrays)",
        "implementation": "harness.scoring.flip (Dr.Jit, the kernels' backend), checked against "
        "flip-evaluator's HDR mode pixel by pixel (tests/test_flip.py)",
    },
    "flip_ldr": {"ppd": FLIP_PPD, "input": "display transform"},
    "display": DISPLAY,
    "ssim": dict(SSIM, input="display transform"),
    "psnr": {"data_range": 1.0, "input": "display transform", "note": "null in JSON = infinite (identical)"},
    "delta_e_itp": DELTA_E_ITP,
    "nonfinite": "pixels with any NaN, Inf or negative channel in the test image (whole image); "
    "any such pixel fails the run instead of being scored",
    "error_maps": ERROR_SCALES,
    "versions": {
        "flip-evaluator": _version("flip-evaluator"),
        "scikit-image": _version("scikit-image"),
        "colour-science": _version("colour-science"),
    },
}


# -- input checks -----------------------------------------------------------


def _check_pair(test, ref, mask):
    test = np.asarray(test)
    ref = np.asarray(ref)
    mask = np.asarray(mask)
    if test.ndim != 3 or test.shape[-1] != 3:
        raise HarnessError(f"test image must be (H, W, 3), got shape {test.shape}")
    if ref.shape != test.shape:
        raise HarnessError(f"test and reference differ in shape: test {test.shape}, reference {ref.shape}")
    if mask.shape != test.shape[:2]:
        raise HarnessError(f"mask must be (H, W) = {test.shape[:2]}, got shape {mask.shape}")
    if mask.dtype != np.bool_:
        raise HarnessError(f"mask must be a bool array, got dtype {mask.dtype}")
    if not mask.any():
        raise HarnessError(f"mask of shape {mask.shape} selects no pixel: nothing to score")
    bad = count_nonfinite(ref)
    if bad:
        raise HarnessError(
            f"reference has {bad} non-finite or negative pixels of {mask.size} "
            f"(shape {ref.shape}); references must be finite and >= 0"
        )
    return test.astype(np.float32, copy=False), ref.astype(np.float32, copy=False), mask


def count_nonfinite(img) -> int:
    """Count the pixels with any non-finite (NaN, Inf) or negative channel.

    Parameters
    ----------
    img : (H, W, C) or (H, W) ndarray

    Returns
    -------
    count : int
        Number of bad pixels (a pixel counts once however many channels are bad).
    """
    img = np.asarray(img)
    bad = ~np.isfinite(img) | (img < 0)
    if img.ndim == 3:
        bad = bad.any(axis=-1)
    return int(np.count_nonzero(bad))


def _masked_zero(img, mask):
    return np.where(mask[..., None], img, np.float32(0.0)).astype(np.float32)


# -- per-pixel metrics ------------------------------------------------------


def relmse_map(test, ref, mask):
    """Per-pixel relative MSE, averaged over the three channels.

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB; ``ref`` must be finite and non-negative.
    mask : (H, W) bool ndarray
        Pixels to score.

    Returns
    -------
    map : (H, W) float64 ndarray
        ``mean_c (x - r)^2 / (r^2 + eps)`` on masked pixels, NaN elsewhere
        (``eps = 0.01``).

    Raises
    ------
    HarnessError
        On mismatched shapes (naming them), an empty mask or a bad reference.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    x, r = test.astype(np.float64), ref.astype(np.float64)
    m = ((x - r) ** 2 / (r * r + RELMSE_EPS)).mean(axis=-1)
    return np.where(mask, m, np.nan)


def relmse(test, ref, mask) -> float:
    """Relative mean squared error over the masked pixels.

    ``relMSE = mean_{p in mask, c} (x[p,c] - r[p,c])^2 / (r[p,c]^2 + eps)``
    with ``eps = 0.01``, accumulated in float64.

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB; ``ref`` must be finite and non-negative.
    mask : (H, W) bool ndarray

    Returns
    -------
    relmse : float
        0 for identical images.

    Examples
    --------
    A constant offset ``c`` on a constant reference ``r`` gives
    ``c^2 / (r^2 + 0.01)``.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    return _relmse(test, ref, mask)


def _relmse(test, ref, mask):
    return noise.relmse_of(test[mask].astype(np.float64), ref[mask].astype(np.float64))


def psnr(test, ref, mask) -> float:
    """Peak signal-to-noise ratio on the display transform, masked pixels only.

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB (the canonical display transform is applied here).
    mask : (H, W) bool ndarray

    Returns
    -------
    psnr : float
        ``10 log10(1 / MSE)`` in dB with ``data_range = 1``; ``inf`` for
        identical images.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    return _psnr_display(display(test), display(ref), mask)


def _psnr_display(td, rd, mask):
    mse = float(((td[mask].astype(np.float64) - rd[mask].astype(np.float64)) ** 2).mean())
    return float("inf") if mse == 0.0 else float(10.0 * np.log10(1.0 / mse))


@functools.lru_cache(maxsize=1)
def _bt709_to_bt2020():
    import colour  # deferred: colour is slow to import (about a second)

    return colour.matrix_RGB_to_RGB(colour.RGB_COLOURSPACES["ITU-R BT.709"], colour.RGB_COLOURSPACES["ITU-R BT.2020"])


def delta_e_itp(test, ref, mask) -> float:
    """Mean ΔE ITP (ITU-R BT.2124) over the masked pixels.

    The linear BT.709 radiance is scaled so that 1.0 maps to 203 cd/m² (the HDR
    reference white of BT.2408), converted to BT.2020 primaries and to ICtCp
    with the BT.2100 PQ transfer function (colour-science).

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB.
    mask : (H, W) bool ndarray

    Returns
    -------
    delta_e : float
        0 for identical images; about 1 is a just-noticeable difference.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    return _delta_e_itp(test, ref, mask)


def _delta_e_itp(test, ref, mask):
    import colour  # deferred: colour is slow to import (about a second)

    M = _bt709_to_bt2020()
    L = DELTA_E_ITP["luminance_cd_m2"]
    a = colour.RGB_to_ICtCp(test[mask].astype(np.float64) @ M.T * L, method=DELTA_E_ITP["method"])
    b = colour.RGB_to_ICtCp(ref[mask].astype(np.float64) @ M.T * L, method=DELTA_E_ITP["method"])
    return float(np.mean(colour.difference.delta_E_ITP(a, b)))


# -- neighbourhood metrics (full image, masked to 0, map averaged over mask) --


def _flip_ldr(ref, test):
    # flip-evaluator bundles libgomp, whose threads spin while they wait by default: on a shared
    # 2-core machine that made each FLIP call several times slower. Sleep instead (unless the user
    # chose a policy); it takes effect when libgomp loads, at the first import below.
    os.environ.setdefault("OMP_WAIT_POLICY", "passive")
    import flip_evaluator as flip  # deferred: libgomp reads OMP_WAIT_POLICY (set above) as it loads

    err, _mean, _used = flip.evaluate(ref, test, "LDR", applyMagma=False, parameters={"ppd": FLIP_PPD})
    return np.asarray(err, dtype=np.float32).reshape(ref.shape[:2])


def flip_hdr(test, ref, mask) -> float:
    """HDR-FLIP averaged over the masked pixels, with a pinned exposure range.

    Runs HDR-FLIP (:mod:`harness.scoring.flip`, on the kernels' Dr.Jit backend; it matches
    ``flip_evaluator.evaluate(..., "HDR")``) over the full image with non-reflective pixels
    set to 0 in both images, then averages the error map over the reflective pixels. Exposures
    from +1 to +5 stops in 3 steps (centred on the display exposure), ACES tone
    mapper, 67 pixels per degree
    (``METRIC_CONFIG["flip_hdr"]``).

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB, non-negative.
    mask : (H, W) bool ndarray

    Returns
    -------
    flip : float
        In [0, 1]; 0 for identical images.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    _check_test(test)
    return _flip_hdr(test, ref, mask)


def _flip_hdr(test, ref, mask):
    return float(hdr_map(hdr_target(ref, mask), test, mask)[mask].mean())


def hdr_target(ref, mask) -> FlipTarget:
    """`ref` (non-reflective pixels set to 0) prepared for HDR-FLIP with the pinned settings
    (:data:`FLIP_HDR`): its :meth:`~harness.scoring.flip.FlipTarget.error_map` is the map of
    :func:`flip_hdr_map` over the full image."""
    return FlipTarget(
        _masked_zero(ref, mask),
        ppd=FLIP_HDR["ppd"],
        start=FLIP_HDR["startExposure"],
        stop=FLIP_HDR["stopExposure"],
        count=FLIP_HDR["numExposures"],
        tonemapper=FLIP_HDR["tonemapper"],
    )


def hdr_map(target: FlipTarget, test, mask) -> np.ndarray:
    """(H, W) float32: the HDR-FLIP map of `test` (non-reflective pixels set to 0) against a
    reference prepared by :func:`hdr_target`, NaN off `mask`."""
    return np.where(mask, target.error_map(_masked_zero(test, mask)), np.float32(np.nan))


def flip_hdr_map(test, ref, mask):
    """Per-pixel HDR-FLIP error with the pinned settings of :func:`flip_hdr`.

    Returns
    -------
    map : (H, W) float32 ndarray
        In [0, 1] on masked pixels (its mean there is :func:`flip_hdr`), NaN elsewhere.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    _check_test(test)
    return hdr_map(hdr_target(ref, mask), test, mask)


def flip_ldr_map(test, ref, mask):
    """Per-pixel LDR-FLIP error on the canonical display transform.

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB.
    mask : (H, W) bool ndarray

    Returns
    -------
    map : (H, W) float32 ndarray
        FLIP error in [0, 1] on masked pixels, NaN elsewhere. The images are
        evaluated whole with non-reflective pixels set to 0 in both.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    _check_test(test)
    return _flip_ldr_display(display(test), display(ref), mask)


def _flip_ldr_display(td, rd, mask):
    err = _flip_ldr(_masked_zero(rd, mask), _masked_zero(td, mask))
    return np.where(mask, err, np.float32(np.nan))


def flip_ldr(test, ref, mask) -> float:
    """LDR-FLIP on the canonical display transform, averaged over the masked pixels.

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB.
    mask : (H, W) bool ndarray

    Returns
    -------
    flip : float
        In [0, 1]; 0 for identical images.
    """
    return float(np.nanmean(flip_ldr_map(test, ref, mask)[mask]))


def ssim(test, ref, mask) -> float:
    """SSIM on the canonical display transform, averaged over the masked pixels.

    scikit-image ``structural_similarity`` with Wang et al.'s settings (Gaussian
    window, sigma 1.5, population covariance), ``data_range=1``,
    ``channel_axis=-1``, evaluated on the full image with non-reflective pixels
    set to 0 in both images; the SSIM map is averaged over channels and over the
    reflective pixels.

    Parameters
    ----------
    test, ref : (H, W, 3) ndarray
        Linear HDR RGB.
    mask : (H, W) bool ndarray

    Returns
    -------
    ssim : float
        At most 1; 1 for identical images.
    """
    test, ref, mask = _check_pair(test, ref, mask)
    return _ssim_display(display(test), display(ref), mask)


def _ssim_display(td, rd, mask):
    from skimage.metrics import structural_similarity  # deferred: scikit-image loads scipy; only SSIM needs it

    H, W = mask.shape
    if min(H, W) < MIN_SIDE:
        raise HarnessError(
            f"SSIM needs images of at least {MIN_SIDE}x{MIN_SIDE} pixels (its Gaussian window), "
            f"got {W}x{H} (H, W) = {(H, W)}"
        )
    _, smap = structural_similarity(_masked_zero(rd, mask), _masked_zero(td, mask), full=True, **SSIM)
    return float(smap.mean(axis=-1)[mask].mean())


def _check_test(test, label: str = "test image"):
    bad = count_nonfinite(test)
    if bad:
        raise HarnessError(
            f"{label}: {bad} of {test.shape[0] * test.shape[1]} pixels are NaN, Inf or "
            f"negative (shape {test.shape}); not scored"
        )


# -- everything at once -----------------------------------------------------


def score(test, ref, mask, *, label: str = "test image", keys=METRIC_KEYS) -> dict:
    """All metrics of a test image against a reference, on the masked pixels.

    Parameters
    ----------
    test : (H, W, 3) ndarray
        Linear HDR RGB, normally ``frame.specular_albedo * reflection.radiance``.
    ref : (H, W, 3) ndarray
        Linear HDR RGB reference; must be finite and non-negative.
    mask : (H, W) bool ndarray
        Reflective pixels.
    label : str, optional
        Names the run in error messages, e.g. ``"ssct on cylinder (roughness 0.1)"``.
    keys : sequence of str, optional
        The metrics to compute, a subset of :data:`METRIC_KEYS` (default: all);
        ``nonfinite`` is always checked and returned.

    Returns
    -------
    metrics : dict
        Keys ``relmse, flip_hdr, flip_ldr, ssim, psnr, delta_e_itp, nonfinite``
        (or the requested subset, in that order; floats, ``nonfinite`` an int,
        always 0 since a bad pixel raises). The display transform is computed
        once and shared by the LDR metrics.

    Raises
    ------
    HarnessError
        If the test image has any NaN, Inf or negative pixel (anywhere in the
        image), naming `label` and the count; on mismatched shapes, naming them;
        on an empty mask or a non-finite reference; on an unknown key.
    """
    unknown = [k for k in keys if k not in METRIC_KEYS]
    if unknown:
        raise HarnessError(f"unknown metric(s) {', '.join(map(repr, unknown))}; known: {', '.join(METRIC_KEYS)}")
    test, ref, mask = _check_pair(test, ref, mask)
    _check_test(test, label)
    want = set(keys) | {"nonfinite"}
    disp = {}

    def shown():
        if not disp:
            disp["t"], disp["r"] = display(test), display(ref)
        return disp["t"], disp["r"]

    compute = {
        "relmse": lambda: _relmse(test, ref, mask),
        "flip_hdr": lambda: _flip_hdr(test, ref, mask),
        "flip_ldr": lambda: float(_flip_ldr_display(*shown(), mask)[mask].mean()),
        "ssim": lambda: _ssim_display(*shown(), mask),
        "psnr": lambda: _psnr_display(*shown(), mask),
        "delta_e_itp": lambda: _delta_e_itp(test, ref, mask),
        "nonfinite": lambda: 0,
    }
    return {k: compute[k]() for k in METRIC_KEYS if k in want}


def error_maps(test, ref, mask) -> dict:
    """The per-pixel error maps shown in the report.

    Returns
    -------
    maps : dict
        ``{"flip_ldr": (H, W), "relmse": (H, W)}``, NaN outside the mask; draw
        them with :func:`colorize` on the fixed scales of :data:`ERROR_SCALES`.
    """
    return {"flip_ldr": flip_ldr_map(test, ref, mask), "relmse": relmse_map(test, ref, mask)}


def metric_config() -> dict:
    """A deep copy of :data:`METRIC_CONFIG` (safe to store and modify)."""
    return copy.deepcopy(METRIC_CONFIG)
