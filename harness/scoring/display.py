"""The display transform and the false-colour maps: how every picture of the harness looks.

One display transform (exposure, clip, exact sRGB OETF; :data:`DISPLAY`) serves every LDR metric
(:mod:`harness.scoring.metrics`: LDR-FLIP, SSIM, PSNR) and every reflection picture of the reports;
the error maps use fixed, shared scales (:data:`ERROR_SCALES`), so pictures compare across
methods, scenes and runs.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DISPLAY", "ERROR_SCALES", "FLIP_ACES", "srgb_oetf", "aces_flip", "display", "colorize", "apply_colormap"]

#: The ACES fit HDR-FLIP tone maps with (``METRIC_CONFIG["flip_hdr"]["tonemapper"] == "aces"``):
#: Narkowicz's 2015 curve with FLIP's pre-exposure cancellation folded in (FLIP.h,
#: ``ToneMappingCoefficients``), y = (a x^2 + b x + c) / (d x^2 + e x + f), clamped to [0, 1].
#: HDR-FLIP exposes each image (x 2^EV at each of its exposures), applies this, clamps and
#: encodes with the sRGB OETF; the report's viewer draws the same curve (assets/viewer.js).
FLIP_ACES = (0.6 * 0.6 * 2.51, 0.6 * 0.03, 0.0, 0.6 * 0.6 * 2.43, 0.6 * 0.59, 0.14)

#: The one canonical display transform for every LDR metric and every reflection picture in the
#: report. A reflection alone is dim: ``specular_albedo`` of a dielectric is about 0.04-0.1, so the
#: reflection is about a tenth as bright as the frame it lies in (the test scenes: median 0.014,
#: 99th percentile 0.04 against a colour buffer with median 0.2). It is viewed 3 stops (x8)
#: brighter than the frame, the same for every scene and method, so that its structure is visible.
DISPLAY = {
    "exposure_ev": 3.0,
    "clip": [0.0, 1.0],
    "oetf": "sRGB, exact piecewise IEC 61966-2-1 (12.92 x below 0.0031308, else 1.055 x^(1/2.4) - 0.055)",
}

#: Fixed colour scales of the per-pixel error maps, shared by every method and scene.
ERROR_SCALES = {
    "flip_ldr": {"label": "LDR-FLIP error", "vmin": 0.0, "vmax": 1.0, "log10": False, "cmap": "magma"},
    "relmse": {"label": "log10 relMSE", "vmin": -4.0, "vmax": 1.0, "log10": True, "cmap": "viridis"},
}


def srgb_oetf(x):
    """The exact sRGB opto-electronic transfer function (IEC 61966-2-1).

    Parameters
    ----------
    x : ndarray
        Linear values in [0, 1].

    Returns
    -------
    y : ndarray
        Encoded values in [0, 1]: ``12.92 x`` for ``x <= 0.0031308``, else
        ``1.055 x^(1/2.4) - 0.055``.
    """
    x = np.asarray(x, dtype=np.float32)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.maximum(x, 0.0031308), 1.0 / 2.4) - 0.055).astype(
        np.float32
    )


def aces_flip(x):
    """HDR-FLIP's ACES tone curve (:data:`FLIP_ACES`) of linear values `x` (already exposed),
    clamped to [0, 1], in float64; the sRGB OETF comes after it."""
    a, b, c, d, e, f = FLIP_ACES
    x = np.maximum(np.asarray(x, np.float64), 0.0)
    return np.clip((x * (a * x + b) + c) / (x * (d * x + e) + f), 0.0, 1.0)


def display(img, exposure_ev: float | None = None):
    """The canonical display transform: exposure, clip to [0, 1], exact sRGB OETF.

    Every LDR metric (LDR-FLIP, SSIM, PSNR) and every reflection picture of the
    report uses this transform, pinned in ``METRIC_CONFIG["display"]``
    (+3 EV, i.e. x8).

    Parameters
    ----------
    img : (H, W, 3) ndarray
        Linear HDR RGB.
    exposure_ev : float, optional
        Only for context pictures that are not scored (the full frame is shown
        at 0 EV); None means the pinned exposure.

    Returns
    -------
    out : (H, W, 3) float32 ndarray
        sRGB-encoded values in [0, 1].
    """
    ev = DISPLAY["exposure_ev"] if exposure_ev is None else exposure_ev
    scale = np.float32(2.0**ev)
    lo, hi = DISPLAY["clip"]
    return srgb_oetf(np.clip(np.asarray(img, dtype=np.float32) * scale, lo, hi))


def colorize(values, kind: str, background=(40, 40, 40)):
    """Map an error map to uint8 RGB on its fixed, shared scale.

    Parameters
    ----------
    values : (H, W) ndarray
        An error map; NaN marks pixels outside the mask.
    kind : {"flip_ldr", "relmse"}
        Selects the scale in :data:`ERROR_SCALES` (relMSE is shown as log10).
    background : tuple of int
        Colour of the masked-out (NaN) pixels.

    Returns
    -------
    rgb : (H, W, 3) uint8 ndarray
    """
    scale = ERROR_SCALES[kind]
    v = np.asarray(values, dtype=np.float64)
    nan = np.isnan(v)
    if scale["log10"]:
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.log10(np.maximum(v, 1e-30))
    rgb = apply_colormap(v, scale["vmin"], scale["vmax"], scale["cmap"])
    rgb[nan] = background
    return rgb


def apply_colormap(values, vmin: float, vmax: float, cmap: str):
    """Values to uint8 RGB through a matplotlib colour map on [vmin, vmax] (clipped; NaN -> vmin)."""
    import matplotlib  # deferred: matplotlib is slow to import

    v = np.asarray(values, dtype=np.float64)
    t = np.clip((np.nan_to_num(v, nan=vmin) - vmin) / ((vmax - vmin) or 1.0), 0, 1)
    return (matplotlib.colormaps[cmap](t)[..., :3] * 255 + 0.5).astype(np.uint8)
