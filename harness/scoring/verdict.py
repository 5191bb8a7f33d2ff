"""One truth for every score: the error against the Mitsuba reference, split by screen-space
class, with a 95 % interval, and ranks that tie inside it.

Every output (a method's ``specular_albedo * radiance``, the oracle, an external engine's image)
is scored against the two independent reference renders of its case (``reflection`` r1 and
``reflection_seed2`` r2, :mod:`harness.frames.cache`) over the reflective pixels:

* **relMSE** is the cross term ``mean_{p,c} (t - r1)(t - r2) / (rbar^2 + eps)``, ``rbar = (r1 +
  r2) / 2``. For independent, unbiased r1 and r2 its numerator is an unbiased estimate of
  ``(t - truth)^2``: the reference's own noise does not inflate it (the one-seed relMSE has
  ``+ Var(r)``). A pixel's value can be negative; the mean over many pixels is not, up to noise.
* **HDR-FLIP** is the mean of the two FLIP maps (against r1 and against r2), pixel by pixel.

Both are pixel means over the reflective pixels, so the **classes** split them exactly: each
reflective pixel has the fraction ``f`` of its lobe weight whose hit is visible on screen
(``visible_weight / specular_albedo``, both rendered with the same lobe samples), and falls in
*on screen* (f >= :data:`ON_SCREEN`), *off screen* (f < :data:`OFF_SCREEN`) or *partial*. A
class's metric is the mean over its pixels, and the total is ``sum_k fraction_k * metric_k``.
Where the references hold the environment's share ``e`` of each lobe (``environment_weight``: a
scene with a distant emitter), *off screen* is split once more (:data:`OFF_SCREEN_SPLIT`): *leaves
the scene* (e >= :data:`LEAVES_SCENE`: most of the lobe sees the sky, which a fallback can give)
and *hidden* (the rest: geometry behind what is on screen or off the frame).
Every method, preset, plugin and external engine is scored against the same reference, so the
on-screen error is the part of the error a method cannot blame on what the screen lacks, and
there is no second target to beat.

**Intervals** come from a paired bootstrap over :data:`TILE` x :data:`TILE` pixel tiles
(:data:`RESAMPLES` resamples, fixed seed; each resample also draws, per tile, which reference
seed's FLIP map it uses). The resamples are the same for every output of a case, so the
difference of two outputs' resamples is the bootstrap of their difference: two outputs **tie**
when the 95 % interval of their difference contains 0 (:func:`tied`, :func:`tie_ranks`). Over
several cases the mean of the per-case differences is used (the cases are independent).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from harness.errors import HarnessError
from harness.scoring import metrics

__all__ = [
    "CLASSES",
    "OFF_SCREEN_SPLIT",
    "LEAVES_SCENE",
    "ON_SCREEN",
    "OFF_SCREEN",
    "TILE",
    "RESAMPLES",
    "CONFIDENCE",
    "HEADLINE",
    "VERDICT_CONFIG",
    "Truth",
    "Score",
    "lobe_share",
    "relmse_cross_map",
    "score_output",
    "output_digest",
    "interval",
    "difference_interval",
    "tied",
    "tie_ranks",
]

#: The screen-space classes of a reflective pixel, by the fraction of its lobe that is on screen.
CLASSES = ("on_screen", "partial", "off_screen")
ON_SCREEN = 0.95  #: f >= this: on screen
OFF_SCREEN = 0.05  #: f < this: off screen
#: The two parts of *off screen* where the references hold the environment's share of the lobe.
OFF_SCREEN_SPLIT = ("leaves_scene", "hidden")
LEAVES_SCENE = 0.5  #: an off-screen pixel whose lobe leaves the scene for at least this share
#: Side of the bootstrap's pixel tiles (errors are correlated over a few pixels; tiles keep that).
TILE = 16
RESAMPLES = 1000
CONFIDENCE = 0.95
_SEED = 33_2026
#: The metrics that carry classes and intervals (every sweep point is scored with these).
HEADLINE = ("relmse", "flip_hdr")
VERDICT_CONFIG = {
    "target": "references.reflection and reflection_seed2 (two independent Mitsuba renders)",
    "relmse": "cross term mean((t - r1)(t - r2) / (((r1 + r2) / 2)^2 + eps)): unbiased for the error against the truth",
    "flip_hdr": "mean of the HDR-FLIP maps against r1 and against r2",
    "other metrics": "against r1",
    "classes": {
        "fraction": "visible_weight / specular_albedo (channel means): the lobe weight whose hit is on screen",
        "on_screen": f"f >= {ON_SCREEN}",
        "partial": f"{OFF_SCREEN} <= f < {ON_SCREEN}",
        "off_screen": f"f < {OFF_SCREEN}",
        "leaves_scene": f"off screen, and e >= {LEAVES_SCENE} of the lobe leaves the scene "
        "(environment_weight / specular_albedo; only where the scene has a distant emitter)",
        "hidden": f"off screen, and e < {LEAVES_SCENE}: hidden on screen or off the frame",
        "total": "sum over classes of fraction * class mean (both metrics are pixel means)",
    },
    "interval": {
        "confidence": CONFIDENCE,
        "method": f"paired bootstrap over {TILE}x{TILE} pixel tiles, {RESAMPLES} resamples, the reference "
        "seed of each tile's FLIP map drawn per resample",
        "tie": "two outputs tie when the interval of their difference (same resamples) contains 0",
    },
}


def lobe_share(weight, specular_albedo, mask) -> np.ndarray:
    """(H, W) float64: the fraction of each reflective pixel's lobe weight that a part of the lobe
    holds (``visible_weight``: the hits visible on screen; ``environment_weight``: the rays that
    leave the scene), ``mean_c weight / mean_c specular_albedo`` clipped to [0, 1] (the two share
    their samples, so only rounding takes it past 1); 0 where the albedo is 0 or off ``mask``."""
    v = np.asarray(weight, np.float64).mean(axis=-1)
    a = np.asarray(specular_albedo, np.float64).mean(axis=-1)
    ok = np.asarray(mask, bool) & (a > 0)
    return np.where(ok, np.clip(v / np.where(ok, a, 1.0), 0.0, 1.0), 0.0)


def relmse_cross_map(test, r1, r2, mask) -> np.ndarray:
    """(H, W) float64: ``mean_c (t - r1)(t - r2) / (rbar^2 + eps)`` on ``mask``, NaN elsewhere."""
    t, a, b = (np.asarray(x, np.float64) for x in (test, r1, r2))
    rbar = 0.5 * (a + b)
    m = ((t - a) * (t - b) / (rbar * rbar + metrics.RELMSE_EPS)).mean(axis=-1)
    return np.where(mask, m, np.nan)


@dataclasses.dataclass
class Truth:
    """The reference side of one case: both seeds, the reflective mask, the classes (None without
    a visible weight: synthetic stand-ins) and the bootstrap's resamples."""

    r1: np.ndarray
    r2: np.ndarray
    mask: np.ndarray
    classes: dict | None  #: class name -> (H, W) bool: CLASSES partition ``mask``, OFF_SCREEN_SPLIT off_screen
    fraction: (
        np.ndarray | None
    )  #: (H, W) :func:`lobe_share` of the visible weight, the map the classes cut; None without
    tiles: np.ndarray  #: (H, W) int64 tile index of each pixel
    weights: np.ndarray  #: (RESAMPLES, tiles) how often each tile is drawn
    second: np.ndarray  #: (RESAMPLES, tiles) bool: the resample reads the tile's r2 FLIP map
    #: what scoring has computed against this truth, built on first use: the two seeds' HDR-FLIP
    #: targets, and by the output's digest each distinct output's two FLIP maps and its Scores
    targets: tuple | None = dataclasses.field(default=None, repr=False)
    maps: dict = dataclasses.field(default_factory=dict, repr=False)  #: digest -> (map vs r1, map vs r2)
    scores: dict = dataclasses.field(default_factory=dict, repr=False)  #: (digest, keys) -> Score
    outputs_scored: int = 0  #: score_output calls, identical outputs included

    @classmethod
    def of(cls, refs, mask, where: str = "case") -> Truth:
        """The Truth of a case's References (``reflection``, ``reflection_seed2``, and
        ``visible_weight`` / ``specular_albedo`` for the classes, ``environment_weight`` for the
        split of *off screen*) on ``mask``."""
        mask = np.asarray(mask, bool)
        r1 = np.asarray(refs.reflection, np.float32)
        r2 = np.asarray(refs.reflection_seed2, np.float32)
        if r1.shape != r2.shape or r1.shape[:2] != mask.shape:
            raise HarnessError(f"{where}: reference seeds {r1.shape} and {r2.shape} do not fit the mask {mask.shape}")
        classes = f = None
        vis = getattr(refs, "visible_weight", None)
        if vis is not None:
            f = lobe_share(vis, refs.specular_albedo, mask)
            on = mask & (f >= ON_SCREEN)
            off = mask & (f < OFF_SCREEN)
            classes = {"on_screen": on, "partial": mask & ~on & ~off, "off_screen": off}
            env = getattr(refs, "environment_weight", None)
            if env is not None:
                leaves = lobe_share(env, refs.specular_albedo, mask) >= LEAVES_SCENE
                classes.update(leaves_scene=off & leaves, hidden=off & ~leaves)
        H, W = mask.shape
        ty, tx = np.meshgrid(np.arange(H) // TILE, np.arange(W) // TILE, indexing="ij")
        tiles = (ty * ((W + TILE - 1) // TILE) + tx).astype(np.int64)
        n_tiles = int(tiles.max()) + 1
        rng = np.random.default_rng(_SEED)
        draws = rng.integers(0, n_tiles, size=(RESAMPLES, n_tiles))
        weights = np.zeros((RESAMPLES, n_tiles), np.float64)
        np.add.at(weights, (np.arange(RESAMPLES)[:, None], draws), 1.0)
        second = rng.random((RESAMPLES, n_tiles)) < 0.5
        return cls(r1, r2, mask, classes, f, tiles, weights, second)

    def flip_maps(self, test, digest: bytes) -> tuple[np.ndarray, np.ndarray]:
        """The (H, W) float64 HDR-FLIP maps of `test` against r1 and against r2 (computed once per
        distinct output, by its `digest`)."""
        if digest not in self.maps:
            if self.targets is None:
                self.targets = (metrics.hdr_target(self.r1, self.mask), metrics.hdr_target(self.r2, self.mask))
            self.maps[digest] = tuple(metrics.hdr_map(t, test, self.mask).astype(np.float64) for t in self.targets)
        return self.maps[digest]

    @property
    def flip_evaluations(self) -> int:
        """HDR-FLIP maps computed: one per distinct output and reference seed."""
        return 2 * len(self.maps)

    def fractions(self) -> dict | None:
        """{class: its share of the reflective pixels}, None without classes."""
        if self.classes is None:
            return None
        n = max(int(self.mask.sum()), 1)
        return {k: float(v.sum()) / n for k, v in self.classes.items()}

    def resampled(self, first: np.ndarray, second: np.ndarray, sel: np.ndarray) -> np.ndarray:
        """(RESAMPLES,) bootstrap means of a per-pixel map over the pixels ``sel``: ``first`` where a
        resample reads r1's map, ``second`` where r2's (the same array for a map of both); NaN in
        a resample that drew none of ``sel``'s tiles."""
        n_tiles = self.weights.shape[1]
        t = self.tiles[sel]
        count = np.bincount(t, minlength=n_tiles).astype(np.float64)
        s1 = np.bincount(t, weights=np.asarray(first, np.float64)[sel], minlength=n_tiles)
        s2 = s1 if second is first else np.bincount(t, weights=np.asarray(second, np.float64)[sel], minlength=n_tiles)
        num = (self.weights * np.where(self.second, s2, s1)).sum(axis=1)
        den = self.weights @ count
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


@dataclasses.dataclass
class Score:
    """One output scored against a case's Truth."""

    metrics: dict  #: the totals: HEADLINE (two seeds) and the other requested metrics (against r1)
    classes: dict | None  #: {class: {"fraction", "metrics": {HEADLINE}, "interval": {...}}}, None without
    interval: dict  #: {metric: [lo, hi]} of the totals
    samples: dict  #: {(metric, "total" or class): (RESAMPLES,) bootstrap means}
    maps: dict  #: {"flip_hdr": (H, W) float32 two-seed mean map, "relmse": (H, W) cross-term map}

    def sample(self, metric: str, scope: str = "total") -> np.ndarray | None:
        return self.samples.get((metric, scope))


def interval(samples) -> list | None:
    """The central :data:`CONFIDENCE` interval [lo, hi] of bootstrap samples (None without any)."""
    s = np.asarray(samples, np.float64)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return None
    a = (1.0 - CONFIDENCE) / 2.0
    lo, hi = np.quantile(s, [a, 1.0 - a])
    return [float(lo), float(hi)]


def difference_interval(a, b) -> list | None:
    """The interval of the difference ``a - b`` of two outputs' paired bootstrap samples."""
    if a is None or b is None:
        return None
    return interval(np.asarray(a, np.float64) - np.asarray(b, np.float64))


def tied(a, b) -> bool | None:
    """Whether two outputs tie: the interval of their paired difference contains 0 (None when
    either has no samples)."""
    iv = difference_interval(a, b)
    return None if iv is None else bool(iv[0] <= 0.0 <= iv[1])


def tie_ranks(values: dict, samples: dict) -> dict:
    """Competition ranks (1 = best, lower value better) of ``values`` {name: float}; an entry
    shares the rank of the first entry of its group (the lowest value not yet tied) when
    :func:`tied` says their difference is inside the noise, else starts a new group. Entries
    without samples never tie. None values are ranked last, all alike."""
    have = sorted(((k, v) for k, v in values.items() if v is not None), key=lambda kv: kv[1])
    out, lead, r = {}, None, 0
    for i, (k, _v) in enumerate(have):
        if lead is None or not tied(samples.get(k), samples.get(lead)):
            r, lead = i + 1, k
        out[k] = r
    for k, v in values.items():
        if v is None:
            out[k] = len(have) + 1
    return out


def output_digest(test) -> bytes:
    """The digest of an output image (its float32 bytes and shape): equal outputs score alike."""
    a = np.ascontiguousarray(np.asarray(test, np.float32))
    return hashlib.blake2b(a.tobytes(), digest_size=16).digest() + str(a.shape).encode()


def score_output(test, truth: Truth, *, keys=metrics.METRIC_KEYS, label: str = "test image") -> Score:
    """Score ``test`` (H, W, 3) against ``truth``: :data:`HEADLINE` against both seeds (totals,
    classes, intervals), the other ``keys`` against r1 (:func:`harness.scoring.metrics.score`).

    Each distinct output is scored once per truth: its HDR-FLIP maps (one per reference seed,
    :meth:`Truth.flip_maps`) and its Score are kept by :func:`output_digest`, so a sweep point or
    a preset whose image equals another's costs no FLIP evaluation (``Truth.flip_evaluations``).

    Raises
    ------
    HarnessError
        As :func:`harness.scoring.metrics.score`: a non-finite or negative test pixel, a shape
        that differs from the references' (naming both), an unknown key.
    """
    truth.outputs_scored += 1
    digest = output_digest(test)
    key = (digest, tuple(keys))
    if key not in truth.scores:
        truth.scores[key] = _score(test, digest, truth, keys, label)
    s = truth.scores[key]
    return dataclasses.replace(s, metrics=dict(s.metrics), interval=dict(s.interval))


def _score(test, digest, truth, keys, label) -> Score:
    mask = truth.mask
    other = [k for k in keys if k not in HEADLINE]
    base = metrics.score(
        test, truth.r1, mask, label=label, keys=[k for k in other if k != "nonfinite"] or ["nonfinite"]
    )
    f1, f2 = truth.flip_maps(test, digest)
    flip = 0.5 * (f1 + f2)
    rel = relmse_cross_map(test, truth.r1, truth.r2, mask)
    totals = {"relmse": float(rel[mask].mean()), "flip_hdr": float(flip[mask].mean())}
    out = {k: (totals[k] if k in totals else base[k]) for k in metrics.METRIC_KEYS if k in set(keys) | {"nonfinite"}}
    samples = {
        ("relmse", "total"): truth.resampled(rel, rel, mask),
        ("flip_hdr", "total"): truth.resampled(f1, f2, mask),
    }
    classes = None
    if truth.classes is not None:
        classes = {}
        for name, frac in truth.fractions().items():
            sel = truth.classes[name]
            entry = {"fraction": frac, "pixels": int(sel.sum()), "metrics": None, "interval": None}
            if sel.any():
                samples[("relmse", name)] = truth.resampled(rel, rel, sel)
                samples[("flip_hdr", name)] = truth.resampled(f1, f2, sel)
                entry["metrics"] = {"relmse": float(rel[sel].mean()), "flip_hdr": float(flip[sel].mean())}
                entry["interval"] = {k: interval(samples[(k, name)]) for k in HEADLINE}
            classes[name] = entry
    iv = {k: interval(samples[(k, "total")]) for k in HEADLINE}
    maps = {"flip_hdr": flip.astype(np.float32), "relmse": rel}
    return Score(out, classes, iv, samples, maps)
