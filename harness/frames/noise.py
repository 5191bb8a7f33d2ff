"""How noisy a reference render is: the relMSE of one seed against the other.

The one definition of the relMSE's ``eps`` and of its sum (:data:`RELMSE_EPS`, :func:`relmse_of`),
which the scoring's metric (:mod:`harness.scoring.metrics`) and the references' refinement
(:mod:`harness.frames.adaptive`) and meta.json (:mod:`harness.frames.cache`) all use: the
references do not depend on the scoring package, and both compute the same numbers.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RELMSE_EPS", "relmse_of", "pixel_noise", "reference_noise"]

#: The relMSE's eps: ``(x - r)^2 / (r^2 + eps)``.
RELMSE_EPS = 0.01


def relmse_of(x: np.ndarray, r: np.ndarray) -> float:
    """``mean (x - r)^2 / (r^2 + eps)`` of float64 arrays of one shape (the masked pixels' channels)."""
    return float(((x - r) ** 2 / (r * r + RELMSE_EPS)).mean())


def pixel_noise(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W) float64: ``mean_c (b - a)^2 / (a^2 + eps)`` on the pixels of ``mask``, 0 elsewhere;
    its mean over ``mask`` is the two-seed relMSE."""
    a64, b64 = np.asarray(a, np.float64), np.asarray(b, np.float64)
    n = ((b64 - a64) ** 2 / (a64**2 + RELMSE_EPS)).mean(axis=-1)
    return np.where(mask, n, 0.0)


def reference_noise(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> dict:
    """Noise between two reference renders that differ only in seed, on the pixels in ``mask``
    (the ``noise`` of a cache entry's meta.json, written by :mod:`harness.frames.cache`).

    ``relmse`` is the relMSE of ``b`` against ``a`` (``harness.scoring.metrics.relmse``, eps :data:`RELMSE_EPS`); for independent
    seeds its expectation is about twice the relMSE of one render against the noise-free truth,
    hence ``relmse_single``. ``mean_abs_diff`` is in radiance units and ``rel_mean_abs_diff``
    divides it by the mean reflection.
    """
    m = np.asarray(mask, dtype=bool)
    n = int(m.sum())
    if n == 0:
        return {
            "reflective_pixels": 0,
            "relmse": 0.0,
            "relmse_single": 0.0,
            "mean_abs_diff": 0.0,
            "rel_mean_abs_diff": 0.0,
            "mean_reflection": 0.0,
            "eps": RELMSE_EPS,
        }
    x, r = a[m].astype(np.float64), b[m].astype(np.float64)
    err = relmse_of(r, x)
    mad = float(np.mean(np.abs(r - x)))
    mean = float(np.mean(x))
    return {
        "reflective_pixels": n,
        "relmse": err,
        "relmse_single": err / 2,
        "mean_abs_diff": mad,
        "rel_mean_abs_diff": mad / mean if mean > 0 else 0.0,
        "mean_reflection": mean,
        "eps": RELMSE_EPS,
    }
