"""HDR-FLIP on the kernels' Dr.Jit backend, with the reference side computed once per target.

HDR-FLIP (Andersson et al., "FLIP: A Difference Evaluator for Alternating Images", HPG 2020;
"Visualizing Errors in Rendered High Dynamic Range Images", Eurographics 2021) tone maps both
images at each exposure ``c_i = start + i (stop - start) / (n - 1)``, takes the LDR-FLIP map of
every pair and keeps, per pixel, the largest. LDR-FLIP, per exposure:

1. *colour*: both images go to YCxCz; each channel is filtered with the contrast sensitivity
   functions of the paper (sums of Gaussians in the frequency domain, separated into 1D filters
   as in the authors' ``misc/separatedConvolutions.pdf``), back to linear RGB, clamped to
   [0, 1], to L*a*b* with the Hunt adjustment; the HyAB distance ``dE_c``, raised to
   ``q_c = 0.7``, is remapped so that ``p_c * c_max`` lands on ``p_t = 0.95``;
2. *features*: the normalised luminance is filtered with the first and second derivatives of a
   Gaussian (``sigma = 0.5 * 0.082 * ppd`` pixels); ``dE_f = (max(|edge_r - edge_t|,
   |point_r - point_t|) / sqrt(2))^q_f`` with ``q_f = 0.5``;
3. ``FLIP = dE_c^(1 - dE_f)``.

Borders clamp to the edge. The arithmetic follows the reference implementation of the
``flip-evaluator`` package (single precision, the same filters and order of operations), which
``tests/test_flip.py`` checks this module against, pixel by pixel.

Every output of a case is scored against the same two reference renders, so
:class:`FlipTarget` computes the reference's half once (its filtered L*a*b* and its edge and
point magnitudes at every exposure) and :meth:`FlipTarget.error_map` computes only the test's
half: three kernels for all exposures at once, lanes ``(exposure, pixel)``.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

from harness.errors import HarnessError
from ssct import backend

__all__ = ["FlipTarget", "exposures", "spatial_filters", "feature_filter"]

_F = np.float32
PI = _F(3.14159265358979)
# the constants of the paper (Andersson et al. 2020, table 1)
Q_C, P_C, P_T, W_G = _F(0.7), _F(0.4), _F(0.95), _F(0.082)  # and q_f = 0.5: a square root
# CSF Gaussians per YCxCz channel: a1, b1, a2, b2 (Cz is a sum of two)
CSF_A1 = (_F(1.0), _F(1.0), _F(34.1))
CSF_B1 = (_F(0.0047), _F(0.0053), _F(0.04))
CSF_A2 = (_F(0.0), _F(0.0), _F(13.5))
CSF_B2 = (_F(1.0e-5), _F(1.0e-5), _F(0.025))
ILLUMINANT = (_F(0.950428545), _F(1.0), _F(1.088900371))  # D65 white in XYZ
INV_ILLUMINANT = (_F(1.052156925), _F(1.0), _F(0.918357670))
# linear sRGB <-> XYZ (D65)
RGB_TO_XYZ = (
    (_F(10135552.0) / _F(24577794.0), _F(8788810.0) / _F(24577794.0), _F(4435075.0) / _F(24577794.0)),
    (_F(2613072.0) / _F(12288897.0), _F(8788810.0) / _F(12288897.0), _F(887015.0) / _F(12288897.0)),
    (_F(1425312.0) / _F(73733382.0), _F(8788810.0) / _F(73733382.0), _F(70074185.0) / _F(73733382.0)),
)
XYZ_TO_RGB = (
    (_F(3.241003275), _F(-1.537398934), _F(-0.498615861)),
    (_F(-0.969224334), _F(1.875930071), _F(0.041554224)),
    (_F(0.055639423), _F(-0.204011202), _F(1.057148933)),
)
#: ACES fit (Narkowicz) with the 0.6 pre-exposure folded in: (x^2 c0 + x c1 + c2) / (x^2 c3 + x c4 + c5)
ACES = (
    _F(0.6) * _F(0.6) * _F(2.51),
    _F(0.6) * _F(0.03),
    _F(0.0),
    _F(0.6) * _F(0.6) * _F(2.43),
    _F(0.6) * _F(0.59),
    _F(0.14),
)
_LAB_DELTA = _F(6.0) / _F(29.0)
_LAB_CUBE = _LAB_DELTA * (_LAB_DELTA * _LAB_DELTA)
_LAB_FACTOR = _F(1.0) / (_F(3.0) * (_LAB_DELTA * _LAB_DELTA))
_LAB_TERM = _F(4.0) / _F(29.0)


# -- filters and constants (host side, float32 as the reference implementation) --------------


def _exp32(x):
    """exp of float32 values, correctly rounded to float32 (as a C library's expf)."""
    return np.exp(np.asarray(x, np.float64)).astype(_F)


def _gaussian(x2, a, b):
    """``a sqrt(pi / b) exp(-pi^2 x^2 / b)``: the CSF's Gaussian in the spatial domain."""
    return a * np.sqrt(PI / b) * _exp32(-(PI * PI) * x2 / b)


def _gaussian_sqrt(x2, a, b):
    """The square root of the weight of :func:`_gaussian`: one 1D half of a separated 2D Gaussian
    of a sum of two (the two halves of Cz are filtered apart and added)."""
    return np.sqrt(a * np.sqrt(PI / b)) * _exp32(-(PI * PI) * x2 / b)


def spatial_filters(ppd: float) -> tuple[np.ndarray, np.ndarray]:
    """The separated CSF filters, each (2r + 1, 2) float32: ``ycx`` (Y, Cx; each sums to 1) and
    ``cz`` (the two Gaussians of Cz, normalised together), r = ceil(3 sqrt(max b / (2 pi^2)) ppd)."""
    b_max = max(*CSF_B1, *CSF_B2)
    r = int(math.ceil(_F(3.0) * np.sqrt(b_max / (_F(2.0) * (PI * PI))) * _F(ppd)))
    x = (np.arange(2 * r + 1) - r).astype(_F) * (_F(1.0) / _F(ppd))
    x2 = x * x
    ycx = np.stack([_gaussian(x2, CSF_A1[0], CSF_B1[0]), _gaussian(x2, CSF_A1[1], CSF_B1[1])], axis=1)
    cz = np.stack([_gaussian_sqrt(x2, CSF_A1[2], CSF_B1[2]), _gaussian_sqrt(x2, CSF_A2[2], CSF_B2[2])], axis=1)
    ycx = ycx * (_F(1.0) / _sum32(ycx))
    s = _sum32(cz)
    cz = cz * (_F(1.0) / np.sqrt(s[0] * s[0] + s[1] * s[1]))
    return ycx.astype(_F), cz.astype(_F)


def feature_filter(ppd: float) -> np.ndarray:
    """(2r + 1, 3) float32: the Gaussian (sums to 1), its first and second derivatives (positive
    and negative weights each normalised to +1 and -1), sigma = 0.5 w ppd, r = ceil(3 sigma)."""
    sd = _F(0.5) * W_G * _F(ppd)
    r = int(math.ceil(_F(3.0) * sd))
    x = (np.arange(2 * r + 1) - r).astype(_F)
    g = _exp32(-(x * x) / (_F(2.0) * sd * sd))
    dg = (-x * g).astype(_F)
    ddg = ((x * x / (sd * sd) - _F(1.0)) * g).astype(_F)
    out = np.empty((2 * r + 1, 3), _F)
    out[:, 0] = g / _sum32(g)
    for k, d in ((1, dg), (2, ddg)):
        pos, neg = _sum32(np.where(d > 0, d, 0)), _sum32(np.where(d > 0, 0, -d))
        out[:, k] = np.where(d > 0, d / pos, d / neg)
    return out


def _sum32(a):
    """Sum along axis 0 in float32, in order (as a running float sum)."""
    s = np.zeros(a.shape[1:], _F)
    for v in a:
        s = (s + v).astype(_F)
    return s


def _lab_hunt_host(rgb):
    """L*a*b* with the Hunt adjustment of one linear RGB colour (numpy float32)."""
    xyz = [sum_ordered(RGB_TO_XYZ[i], rgb) for i in range(3)]
    f = []
    for c, inv in zip(xyz, INV_ILLUMINANT):
        c = _F(c * inv)
        f.append(_F(np.power(c, _F(1.0) / _F(3.0))) if c > _LAB_CUBE else _F(_LAB_FACTOR * c + _LAB_TERM))
    L = _F(116.0) * f[1] - _F(16.0)
    a, b = _F(500.0) * (f[0] - f[1]), _F(200.0) * (f[1] - f[2])
    return L, _F(_F(0.01) * L) * a, _F(_F(0.01) * L) * b


def sum_ordered(row, v):
    return _F(_F(_F(row[0] * v[0]) + _F(row[1] * v[1])) + _F(row[2] * v[2]))


def max_distance() -> float:
    """``c_max``: the HyAB distance (Hunt-adjusted) of pure green and pure blue, raised to q_c."""
    g = _lab_hunt_host([_F(0.0), _F(1.0), _F(0.0)])
    b = _lab_hunt_host([_F(0.0), _F(0.0), _F(1.0)])
    d = _F(abs(g[0] - b[0]) + np.sqrt(_F((g[1] - b[1]) ** 2) + _F((g[2] - b[2]) ** 2)))
    return float(_F(np.power(d, Q_C)))


def exposures(start: float, stop: float, n: int) -> np.ndarray:
    """The n exposures (stops) from `start` to `stop`, as float32 steps: ``start + i step``."""
    if n < 2 or not stop >= start:
        raise HarnessError(f"HDR-FLIP needs at least 2 exposures and start <= stop, got {n} from {start} to {stop}")
    step = _F((_F(stop) - _F(start)) / _F(n - 1))
    return np.array([_F(_F(start) + _F(i) * step) for i in range(n)], _F)


# -- the kernels ---------------------------------------------------------------------------


def _mat(m, v):
    return [v[0] * float(m[i][0]) + v[1] * float(m[i][1]) + v[2] * float(m[i][2]) for i in range(3)]


def _tone_ycxcz(planes, scale, T):
    """Exposed (``x * 2^c``), ACES tone mapped, clamped to [0, 1], then YCxCz: 3 Float planes."""
    c = [float(k) for k in ACES]
    rgb = []
    for p in planes:
        x = p * scale
        rgb.append(dr.clip(((x * x) * c[0] + x * c[1] + c[2]) / (x * x * c[3] + x * c[4] + c[5]), 0.0, 1.0))
    xyz = _mat(RGB_TO_XYZ, rgb)
    xyz = [v * float(k) for v, k in zip(xyz, INV_ILLUMINANT)]
    return [116.0 * xyz[1] - 16.0, 500.0 * (xyz[0] - xyz[1]), 200.0 * (xyz[1] - xyz[2])]


def _horizontal(ycxcz, geo, ycx, cz, feat, T):
    """The first (x) pass of both filters: YCx (2), Cz halves (2) and, on the normalised
    luminance, the x-derivative, x-second derivative and Gaussian (3)."""
    W, x, row = geo["W"], geo["x"], geo["row"]
    acc = [T.Float(0.0) for _ in range(7)]
    r = ycx.shape[0] // 2
    for i in range(-r, r + 1):
        q = row + T.UInt32(dr.clip(x + i, 0, W - 1))
        Y, Cx, Cz = (dr.gather(T.Float, p, q) for p in ycxcz)
        w1, w2 = ycx[i + r], cz[i + r]
        acc[0] += float(w1[0]) * Y
        acc[1] += float(w1[1]) * Cx
        acc[2] += float(w2[0]) * Cz
        acc[3] += float(w2[1]) * Cz
    rf = feat.shape[0] // 2
    for i in range(-rf, rf + 1):
        q = row + T.UInt32(dr.clip(x + i, 0, W - 1))
        yn = dr.gather(T.Float, ycxcz[0], q) * float(_F(1.0) / _F(116.0)) + float(_F(16.0) / _F(116.0))
        w = feat[i + rf]
        acc[4] += float(w[1]) * yn
        acc[5] += float(w[2]) * yn
        acc[6] += float(w[0]) * yn
    return acc


def _vertical(inter, geo, ycx, cz, feat, T):
    """The second (y) pass: the filtered colour as Hunt-adjusted L*a*b* (3) and the edge and
    point magnitudes (2)."""
    W, H, y, col = geo["W"], geo["H"], geo["y"], geo["col"]
    f = [T.Float(0.0) for _ in range(4)]
    r = ycx.shape[0] // 2
    for i in range(-r, r + 1):
        q = col + T.UInt32(dr.clip(y + i, 0, H - 1)) * W
        w1, w2 = ycx[i + r], cz[i + r]
        f[0] += float(w1[0]) * dr.gather(T.Float, inter[0], q)
        f[1] += float(w1[1]) * dr.gather(T.Float, inter[1], q)
        f[2] += float(w2[0]) * dr.gather(T.Float, inter[2], q)
        f[3] += float(w2[1]) * dr.gather(T.Float, inter[3], q)
    d = [T.Float(0.0) for _ in range(4)]  # dx, ddx, dy, ddy
    rf = feat.shape[0] // 2
    for i in range(-rf, rf + 1):
        q = col + T.UInt32(dr.clip(y + i, 0, H - 1)) * W
        w = feat[i + rf]
        g = dr.gather(T.Float, inter[6], q)
        d[0] += float(w[0]) * dr.gather(T.Float, inter[4], q)
        d[1] += float(w[0]) * dr.gather(T.Float, inter[5], q)
        d[2] += float(w[1]) * g
        d[3] += float(w[2]) * g
    # filtered YCxCz -> XYZ -> linear RGB, clamped -> XYZ -> L*a*b* -> Hunt
    Yn = (f[0] + 16.0) / 116.0
    xyz = [
        (Yn + f[1] / 500.0) * float(ILLUMINANT[0]),
        Yn * float(ILLUMINANT[1]),
        (Yn - (f[2] + f[3]) / 200.0) * float(ILLUMINANT[2]),
    ]
    rgb = [dr.clip(v, 0.0, 1.0) for v in _mat(XYZ_TO_RGB, xyz)]
    lab = [v * float(k) for v, k in zip(_mat(RGB_TO_XYZ, rgb), INV_ILLUMINANT)]
    lab = [dr.select(v > float(_LAB_CUBE), dr.cbrt(v), float(_LAB_FACTOR) * v + float(_LAB_TERM)) for v in lab]
    L = 116.0 * lab[1] - 16.0
    hunt = 0.01 * L
    out = [L, hunt * (500.0 * (lab[0] - lab[1])), hunt * (200.0 * (lab[1] - lab[2]))]
    edge = dr.sqrt(d[0] * d[0] + d[2] * d[2])
    point = dr.sqrt(d[1] * d[1] + d[3] * d[3])
    return out + [edge, point]


def _flip(ref, test, cmax):
    """Per lane: the LDR-FLIP value of a pair of :func:`_vertical` outputs."""
    dl = dr.abs(ref[0] - test[0])
    dab = dr.sqrt((ref[1] - test[1]) * (ref[1] - test[1]) + (ref[2] - test[2]) * (ref[2] - test[2]))
    c = dr.power(dl + dab, float(Q_C))
    pc = float(P_C * _F(cmax))
    c = dr.select(c < pc, c * float(P_T / _F(pc)), float(P_T) + ((c - pc) / (cmax - pc)) * float(_F(1.0) - P_T))
    fd = dr.sqrt(float(_F(1.0) / np.sqrt(_F(2.0))) * dr.maximum(dr.abs(ref[3] - test[3]), dr.abs(ref[4] - test[4])))
    e = 1.0 - fd
    return dr.select(c > 0.0, dr.power(c, e), dr.select(e == 0.0, 1.0, 0.0))


class FlipTarget:
    """One reference image prepared for HDR-FLIP against many test images.

    Parameters
    ----------
    reference : (H, W, 3) array
        Linear RGB, finite and >= 0.
    ppd : float
        Pixels per degree of visual angle.
    start, stop : float
        The first and last exposure, in stops.
    count : int
        The number of exposures (>= 2).
    tonemapper : str
        "aces" (the only one built here; FLIP's default).
    """

    def __init__(self, reference, *, ppd: float, start: float, stop: float, count: int, tonemapper: str = "aces"):
        if tonemapper.lower() != "aces":
            raise HarnessError(f"HDR-FLIP: tone mapper {tonemapper!r} is not built here; use 'aces'")
        ref = np.asarray(reference, np.float32)
        if ref.ndim != 3 or ref.shape[2] != 3:
            raise HarnessError(f"HDR-FLIP needs an (H, W, 3) reference, got shape {ref.shape}")
        self.shape = ref.shape
        self.exposures = exposures(start, stop, count)
        self.ycx, self.cz = spatial_filters(ppd)
        self.feat = feature_filter(ppd)
        self.cmax = max_distance()
        T = self._T = backend.types()
        H, W, _ = ref.shape
        n, e = H * W, self.exposures.size
        lane = dr.arange(T.UInt32, n * e)
        p = lane % n
        self._pixel = p
        self._scale = dr.gather(T.Float, T.Float(np.exp2(self.exposures).astype(_F)), lane // n)
        x, y = T.Int32(p % W), T.Int32(p // W)
        self._geo = {"W": W, "H": H, "x": x, "y": y, "row": lane - T.UInt32(x), "col": (lane // n) * n + T.UInt32(x)}
        self._ref = self._half(ref)
        dr.eval(*self._ref)

    def _planes(self, img):
        T = self._T
        return [dr.gather(T.Float, T.Float(np.ascontiguousarray(img[..., c]).ravel()), self._pixel) for c in range(3)]

    def _half(self, img):
        T = self._T
        ycxcz = _tone_ycxcz(self._planes(img), self._scale, T)
        dr.eval(*ycxcz)
        inter = _horizontal(ycxcz, self._geo, self.ycx, self.cz, self.feat, T)
        dr.eval(*inter)
        return _vertical(inter, self._geo, self.ycx, self.cz, self.feat, T)

    def error_map(self, test) -> np.ndarray:
        """(H, W) float32: the HDR-FLIP map of `test` (linear RGB, the reference's shape) against
        the reference: per pixel, the largest LDR-FLIP value over the exposures."""
        t = np.asarray(test, np.float32)
        if t.shape != self.shape:
            raise HarnessError(f"HDR-FLIP: test image has shape {t.shape}, the reference {self.shape}")
        err = _flip(self._ref, self._half(t), self.cmax)
        dr.eval(err)
        H, W, _ = self.shape
        per = np.asarray(err.numpy()).reshape(self.exposures.size, H, W)
        return np.maximum(per.max(axis=0), 0.0).astype(np.float32)
