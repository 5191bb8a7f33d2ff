"""Images and error maps as the viewer's layers (``assets/viewer.js`` decodes them).

* An HDR image is stored as IEEE half floats, RGB interleaved, row 0 at the top, the low
  bytes of every value before the high bytes (a byte shuffle that helps deflate), then
  zlib-deflated and base64-encoded. The page decodes it with the browser's
  ``DecompressionStream("deflate")``, so the values it shows on hover are the image's
  own values to half-float precision (relative error below 2**-11), and the exposure
  control applies the same display transform as :func:`harness.scoring.display.display`.
* An error map is stored as one byte per pixel: 0..254 along its fixed colour scale
  (:data:`MAP_SCALES`, 255 = not a reflective pixel, drawn hatched), deflated and
  base64-encoded; the page colours it with the scale's 255-entry lookup table. Beside it, its
  exact values as IEEE float32 (:func:`float_layer`: the four bytes of every value in four
  planes, lowest first, deflated, base64), which the readout and the histograms read: the colours
  come from the levels, the numbers from the floats.
"""

from __future__ import annotations

import base64
import math
import zlib

import numpy as np

from harness.scoring import metrics
from harness.scoring.display import DISPLAY, FLIP_ACES

#: The fixed scales of the maps the viewer shows (shared by every method, scene and run).
MAP_SCALES = {
    "flip_hdr": {"label": "HDR-FLIP error", "vmin": 0.0, "vmax": 1.0, "log10": False, "cmap": "magma"},
    "relmse": {"label": "relMSE (log10 scale)", "vmin": -4.0, "vmax": 1.0, "log10": True, "cmap": "viridis"},
    #: the fraction of a pixel's lobe whose hit is on screen (harness.scoring.verdict.lobe_share):
    #: red below the off-screen bound, green above the on-screen one
    "lobe_on_screen": {
        "label": "lobe on screen (fraction)",
        "vmin": 0.0,
        "vmax": 1.0,
        "log10": False,
        "cmap": "RdYlGn",
    },
    "temporal": {
        "label": "temporal error |dI − dR| (log10 scale)",
        "vmin": -4.0,
        "vmax": 0.0,
        "log10": True,
        "cmap": "inferno",
    },
}
MASKED = 255
LEVELS = 255
#: zlib level of the payloads: 6 makes a 320x180 half-float layer 0.7 % larger than 9, 3.5x faster
ZLIB_LEVEL = 6


def _b64(raw: bytes) -> str:
    return base64.b64encode(zlib.compress(raw, ZLIB_LEVEL)).decode("ascii")


def half_layer(img: np.ndarray) -> str:
    """An (H, W, 3) float image as the viewer's base64 payload (see the module docstring)."""
    a = np.ascontiguousarray(np.asarray(img, np.float32)[..., :3]).astype("<f2")
    b = a.view(np.uint8).reshape(-1, 2)
    return _b64(b[:, 0].tobytes() + b[:, 1].tobytes())


def quantize(values: np.ndarray, kind: str, mask: np.ndarray) -> np.ndarray:
    """An (H, W) map to uint8 levels 0..254 on its scale; 255 where `mask` is False or NaN."""
    sc = MAP_SCALES[kind]
    v = np.asarray(values, np.float64)
    if sc["log10"]:
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.log10(np.maximum(v, 1e-30))
    t = np.clip((v - sc["vmin"]) / (sc["vmax"] - sc["vmin"]), 0, 1)
    q = np.rint(np.nan_to_num(t, nan=0.0) * (LEVELS - 1)).astype(np.uint8)
    q[~np.asarray(mask, bool) | np.isnan(v)] = MASKED
    return q


def map_layer(values: np.ndarray, kind: str, mask: np.ndarray) -> str:
    return _b64(np.ascontiguousarray(quantize(values, kind, mask)).tobytes())


def float_layer(values: np.ndarray, mask: np.ndarray) -> str:
    """An (H, W) map's float32 values as the viewer's payload (0 where `mask` is False: the level
    payload marks those pixels), byte planes lowest first, deflated, base64."""
    v = np.where(np.asarray(mask, bool), np.asarray(values, np.float32), np.float32(0)).astype("<f4")
    b = np.ascontiguousarray(v).view(np.uint8).reshape(-1, 4)
    return _b64(b"".join(b[:, k].tobytes() for k in range(4)))


#: The viewer's other colour maps: false colour of an image's luminance (perceptual, sequential)
#: and the signed A - B difference (diverging, white at 0: blue where A < B, red where A > B).
VIEW_CMAPS = {"false": "viridis", "signed": "RdBu_r"}


def lut(kind: str) -> list:
    """The scale's colour map as 255 [r, g, b] entries (level 0 = vmin); `kind` a key of
    :data:`MAP_SCALES`, or of :data:`VIEW_CMAPS`."""
    import matplotlib  # deferred: matplotlib is slow to import

    cm = matplotlib.colormaps[MAP_SCALES[kind]["cmap"] if kind in MAP_SCALES else VIEW_CMAPS[kind]]
    rgb = cm(np.linspace(0, 1, LEVELS))[:, :3]
    return [[int(c * 255 + 0.5) for c in row] for row in rgb]


def grid_base(w: int) -> float:
    """The viewer's scale of an image `w` px wide in the grid of small canvases (336 px):
    a whole magnification up to 336 px, a whole reduction (1/n) beyond."""
    return float(max(1, 336 // w)) if w <= 336 else 1.0 / math.ceil(w / 336)


def main_base(w: int) -> float:
    """The viewer's scale of an image `w` px wide in its main canvas (660 px), as :func:`grid_base`."""
    return float(max(1, 660 // w)) if w <= 660 else 1.0 / math.ceil(w / 660)


def display_json() -> dict:
    """What every viewer needs beside its layers for its display modes: the false-colour and signed
    difference maps (``luts``), HDR-FLIP's ACES coefficients (``aces``) and the exposures HDR-FLIP
    compares at (``flip_exposures``, EV)."""
    f = metrics.FLIP_HDR
    n, lo, hi = int(f["numExposures"]), float(f["startExposure"]), float(f["stopExposure"])
    return {
        "luts": {k: lut(k) for k in VIEW_CMAPS},
        "aces": list(FLIP_ACES),
        "flip_exposures": [lo + (hi - lo) * k / max(1, n - 1) for k in range(n)],
    }


def viewer_json(w: int, h: int, kinds) -> dict:
    """The part of a viewer's JSON every page shares: its size, exposure, the grid's and main view's
    scales, the map kinds' scales (``kinds``) and the display modes' data (:func:`display_json`)."""
    return {
        "w": w,
        "h": h,
        "ev": float(DISPLAY["exposure_ev"]),
        "grid_base": grid_base(w),
        "main_base": main_base(w),
        "scales": scales_json(kinds),
        **display_json(),
    }


def scales_json(kinds) -> dict:
    """What the page needs to colour and read each map kind."""
    return {k: dict(MAP_SCALES[k], lut=lut(k)) for k in kinds}
