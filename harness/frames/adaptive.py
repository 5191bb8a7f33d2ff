"""Adaptive refinement of the two reflection references until their noise meets a target.

The scores rank methods by their error against ``reflection``; a reference whose own noise is
larger than the gaps between methods cannot rank them. Every entry's two independent renders
(``reflection``, ``reflection_seed2``, ``spp`` samples each) are therefore refined until their
two-seed relMSE (``reflection_seed2`` against ``reflection``, the ``noise.relmse`` of the entry's
meta.json) is at most :data:`NOISE_TARGET`:

1. the per-pixel noise ``n_p = mean_c (b - a)^2 / (a^2 + eps)`` of the two renders is smoothed
   with a :data:`SMOOTH` x :data:`SMOOTH` box over the reflective pixels (so a pixel's own
   samples weigh 1/25 in what it is given, and a firefly is not chased by its own pixel alone);
2. each pixel is given ``N_p' = max(N_p, c sqrt(s_p))`` samples in all (``s_p`` the smoothed
   noise; the square-root rule minimises the total count for a given mean of ``s_p N_p / N_p'``),
   ``c`` found by bisection so that the predicted noise is :data:`AIM` x the target, in steps of
   :data:`STEP` samples and at most :data:`MAX_FACTOR` x ``spp`` per pixel;
3. both renders get the extra samples, each from its own seed stream (batches
   :data:`BATCH_OFFSET` + k of :func:`harness.frames.integrators.batch_seed`, never a batch of the
   first ``spp``), and each pixel's value becomes the mean of all its samples;
4. the noise is measured again, up to :data:`MAX_ROUNDS` rounds.

The oracle, the visible weight and the specular albedo keep ``spp``: they are diagnostics and
the class split, not targets. An entry whose noise is still over the target after the last
round is cached with ``adaptive.converged`` false; the compare flags it and ``check`` refuses it.
"""

from __future__ import annotations

import time

import numpy as np

from harness.frames.integrators import BATCH_LANES, batch_seed, film_size, make_integrator, pixel_centre_rays
from harness.frames.noise import pixel_noise

__all__ = [
    "NOISE_TARGET",
    "AIM",
    "SMOOTH",
    "STEP",
    "MAX_FACTOR",
    "MAX_ROUNDS",
    "BATCH_OFFSET",
    "ADAPTIVE_VERSION",
    "allocate",
    "render_pixel_counts",
    "refine",
]

#: The two-seed relMSE every reference is refined to (``noise.relmse`` of the entry's meta).
NOISE_TARGET = 1e-3
#: What a round aims for, as a fraction of the target (the prediction is itself noisy).
AIM = 0.75
#: Side of the box that smooths the per-pixel noise before the samples are allocated.
SMOOTH = 5
#: Samples are added in multiples of this.
STEP = 64
#: At most this many times ``spp`` samples per pixel.
MAX_FACTOR = 64
MAX_ROUNDS = 3
#: Batch index of the first extra batch of a seed (the first ``spp`` use batches 0, 1, ...).
BATCH_OFFSET = 1 << 24
#: Bump whenever the refinement changes what a reference holds (it is part of the cache key).
ADAPTIVE_VERSION = "adaptive-1"


def _smoothed(noise: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The box mean of ``noise`` over the reflective pixels of each SMOOTH x SMOOTH window."""
    from scipy.ndimage import uniform_filter  # deferred: scipy is slow to import (about 0.25 s)

    m = mask.astype(np.float64)
    num = uniform_filter(noise * m, SMOOTH, mode="constant")
    den = uniform_filter(m, SMOOTH, mode="constant")
    # the box sums of non-negative values can round to just below 0
    return np.where(mask & (den > 0), np.maximum(num, 0.0) / np.where(den > 0, den, 1.0), 0.0)


def allocate(noise: np.ndarray, counts: np.ndarray, mask: np.ndarray, spp: int, target: float) -> np.ndarray:
    """(H, W) int64: the samples each pixel should have in all, ``>= counts``, so that the noise
    predicted from the smoothed ``noise`` (measured with ``counts``) is AIM x ``target``; the
    largest allocation MAX_FACTOR x spp allows where that cannot be met."""
    s = _smoothed(noise, mask)[mask]
    n0 = counts[mask].astype(np.float64)
    cap = float(MAX_FACTOR * spp)
    aim = AIM * target

    def given(c):
        want = np.ceil(c * np.sqrt(s) / STEP) * STEP
        return np.clip(np.maximum(n0, want), n0, np.maximum(cap, n0))

    def predicted(c):
        return float(np.mean(s * n0 / given(c)))

    lo, hi = 0.0, 1.0
    while predicted(hi) > aim and hi < 1e12:
        hi *= 4.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if predicted(mid) > aim else (lo, mid)
    out = counts.astype(np.int64).copy()
    out[mask] = given(hi).astype(np.int64)
    return out


def render_pixel_counts(scene, integrator, pixels: np.ndarray, counts: np.ndarray, seed: int, batch_lanes: int):
    """The sums (len(pixels), 3) float64 of ``counts[i]`` integrator samples at the centre of the
    row-major pixel ``pixels[i]``. The samples are laid out pixel after pixel (``counts[i]``
    consecutive lanes each) and cut into batches of ``batch_lanes`` lanes (a pixel may straddle
    two); batch k is seeded ``batch_seed(seed, BATCH_OFFSET + k)`` and its lanes are summed per
    pixel in lane order. Deterministic for given arguments."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    sensor = scene.sensors()[0]
    W, H = film_size(sensor)
    counts = np.asarray(counts, np.int64)
    ends = np.cumsum(counts)  # the lanes of pixel i are [ends[i] - counts[i], ends[i])
    total = int(ends[-1]) if len(ends) else 0
    sums = np.zeros((len(pixels), 3), np.float64)
    sampler = mi.load_dict({"type": "independent"})
    for k, start in enumerate(range(0, total, batch_lanes)):
        n = min(batch_lanes, total - start)
        owner = np.searchsorted(ends, np.arange(start, start + n, dtype=np.int64), side="right")
        pix = mi.UInt32(pixels[owner].astype(np.uint32))
        ray = pixel_centre_rays(sensor, pix, W, H)
        sampler.seed(batch_seed(seed, BATCH_OFFSET + k), n)
        L, _, _ = integrator.sample(scene, sampler, ray, None, dr.full(mi.Bool, True, n))
        L = mi.Color3f(L)
        dr.eval(L)
        for c, channel in enumerate((L.x, L.y, L.z)):
            sums[:, c] += np.bincount(owner, weights=channel.numpy().astype(np.float64), minlength=len(pixels))
    return sums


def refine(mi_scene, mask: np.ndarray, images: dict, spp: int, seed: int, *, target: float = NOISE_TARGET):
    """Refine ``images["reflection"]`` (seed ``seed``) and ``images["reflection_seed2"]`` (seed
    ``seed + 1``) in place until their two-seed relMSE on ``mask`` is at most ``target`` (see the
    module docstring); returns the record cached as meta.json's ``adaptive``: target, converged,
    rounds, noise_before, noise_after, mean_spp and max_spp (over the reflective pixels),
    samples_added (per render) and seconds."""
    t0 = time.perf_counter()
    mask = np.asarray(mask, bool)
    H, W = mask.shape
    a = images["reflection"].astype(np.float64)
    b = images["reflection_seed2"].astype(np.float64)
    counts = np.where(mask, spp, 0).astype(np.int64)
    noise = pixel_noise(a, b, mask)
    before = float(noise[mask].mean()) if mask.any() else 0.0
    now, rounds, added = before, 0, 0
    integ = make_integrator("reflection")
    while now > target and rounds < MAX_ROUNDS and mask.any():
        want = allocate(noise, counts, mask, spp, target)
        extra = (want - counts).ravel()
        pixels = np.flatnonzero(extra > 0)
        if len(pixels) == 0:
            break  # every pixel is at its cap
        for img, s in ((a, seed), (b, seed + 1)):
            flat = img.reshape(-1, 3)
            sums = render_pixel_counts(mi_scene, integ, pixels, extra[pixels], s + rounds * 2, BATCH_LANES)
            c_old = counts.ravel()[pixels][:, None].astype(np.float64)
            flat[pixels] = (flat[pixels] * c_old + sums) / (c_old + extra[pixels][:, None])
        counts = want
        added += int(extra.sum())
        rounds += 1
        noise = pixel_noise(a, b, mask)
        now = float(noise[mask].mean())
    images["reflection"] = a.astype(np.float32)
    images["reflection_seed2"] = b.astype(np.float32)
    spp_px = counts[mask] if mask.any() else np.zeros(1)
    return {
        "version": ADAPTIVE_VERSION,
        "target": target,
        "converged": bool(now <= target),
        "rounds": rounds,
        "noise_before": before,
        "noise_after": now,
        "mean_spp": float(spp_px.mean()),
        "max_spp": int(spp_px.max()),
        "samples_added": added,
        "seconds": round(time.perf_counter() - t0, 3),
    }
