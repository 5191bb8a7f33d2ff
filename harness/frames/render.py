"""One cache entry's renders: the G-buffer, the references, the oracle and the ``full`` image.

=================== ==========================================================================
image               definition (every one at the exact pixel centres, unless noted)
=================== ==========================================================================
color (Frame)       Mitsuba ``direct`` (emission + direct light), box-filtered film, COLOR_SPP
specular_albedo     E(x): ``ssr_reflection`` white mode (lobe weight), spp samples
reflection          lobe integral of emission + direct light at each reflected ray's hit, spp
reflection_seed2    the same with seed + 1: the two give the reference noise; both are then
                    refined per pixel until that noise meets a target (harness.frames.adaptive)
oracle              the same integral, radiance read from the colour buffer where the hit is on
                    screen, 0 elsewhere (same seed as ``reflection``, so their difference is
                    low-noise): the masked oracle, the limit of methods that count misses as 0
visible_weight      the lobe weight of the samples whose hit is on screen (``visible`` mode, the
                    oracle's very samples); ``oracle / visible_weight * specular_albedo`` is the
                    ratio-estimator oracle (``References.ratio_oracle``), the limit of methods
                    that renormalise what they found
full                ``path`` max_depth 8 through the film (box filter), FULL_SPP; context only
=================== ==========================================================================

Emitters seen through the lobe are part of ``reflection`` (an SSR method finds
on-screen lights in the colour buffer too), while the colour buffer of a glossy
pixel already holds the glossy highlight of the lights on it: a colour +
reflection composite counts those lights twice; scoring the reflection alone
does not.

:func:`render_entry` renders all of them in this process, in the order of :func:`stages`;
:mod:`harness.frames.distributed` renders the same pieces as Dask tasks (:func:`render_full`,
:func:`frame_of`, :func:`masked`), bit for bit the same images. Every rendered buffer must pass
:func:`validate_buffer` (finite, >= 0, <= :data:`MAX_VALUE`) before anything is cached; the
cache itself (keys, entries, checksums) is :mod:`harness.frames.cache`.

Mitsuba is imported inside the functions only: the spp bounds (:data:`MAX_SPP`,
:func:`check_sampling`) are read by the CLI's argument parsers without it.
"""

from __future__ import annotations

import time

import numpy as np

from harness.errors import HarnessError
from harness.frames import gbuffer as gb
from harness.frames.adaptive import refine
from harness.frames.cache_guard import has_environment
from harness.frames.gbuffer import DEFAULT_COLOR_SPP
from harness.frames.integrators import make_integrator, render_pixel_centres
from harness.io.labels import roughness_label
from ssct.frame import Frame

__all__ = [
    "DEFAULT_SPP",
    "COLOR_SPP",
    "FULL_SPP",
    "FULL_MAX_DEPTH",
    "MAX_SPP",
    "MAX_VALUE",
    "check_sampling",
    "validate_buffer",
    "stages",
    "render_entry",
    "frame_of",
    "masked",
    "LOBE_IMAGES",
    "lobe_images",
    "ratio_oracle",
    "render_full",
    "converge",
]

#: Lobe samples per pixel of reflection / reflection_seed2 / oracle / visible_weight / specular_albedo.
#: Measured at 320x180, roughness 0.1 (two seeds on the reflective pixels): relMSE of one
#: render against the truth ~3e-5 (cornell) .. 1.3e-4 (window), mean |seed diff| 4-12 % of the
#: mean reflection, while the oracle alone misses 8.5e-4 (atrium) .. 1.2e-2 (window) relMSE:
#: the noise is 14x (atrium) to 400x (cornell) below what screen space cannot see.
DEFAULT_SPP = 512
#: spp of the colour buffer (``direct``; the G-buffer module's default) and of the ``full`` context image.
COLOR_SPP = DEFAULT_COLOR_SPP
FULL_SPP = 128
FULL_MAX_DEPTH = 8
#: Upper bound of the reference spp (the lobe renders; colour and full keep their own).
MAX_SPP = 65536
#: The largest value a cached buffer may hold. Squared at HDR-FLIP's highest exposure (+5 EV, x32),
#: it stays 3e5 times below float32's maximum (3.4e38), so no metric overflows; far above any
#: physical radiance a scene needs (a 1e30 emitter made every HDR-FLIP 0 and relMSE 2e50).
MAX_VALUE = 1e15


def check_sampling(spp, seed) -> None:
    """HarnessError unless ``spp`` is an integer in [1, MAX_SPP] and ``seed`` one in [0, 2^31)."""
    if not (isinstance(spp, (int, np.integer)) and 1 <= spp <= MAX_SPP):
        raise HarnessError(f"spp must be an integer in [1, {MAX_SPP}], got {spp!r}")
    if not (isinstance(seed, (int, np.integer)) and 0 <= seed < 2**31):
        raise HarnessError(f"seed must be an integer in [0, 2^31), got {seed!r}")


# ---------------------------------------------------------------------------------------------
# validation and statistics of what is rendered, before it is cached


def validate_buffer(scene_name: str, buffer: str, a: np.ndarray) -> None:
    """HarnessError unless every value of ``a`` is finite, >= 0 and <= MAX_VALUE (names the scene,
    the buffer and how many pixels are bad)."""
    a = np.asarray(a)
    px = a.reshape(a.shape[0], a.shape[1], -1) if a.ndim >= 2 else a.reshape(1, -1, 1)
    n = px.shape[0] * px.shape[1]
    with np.errstate(invalid="ignore"):
        finite = np.isfinite(px)
        problems = [
            ("NaN or Inf", ~finite),
            ("negative", finite & (px < 0)),
            (f"above {MAX_VALUE:g}", finite & (px > MAX_VALUE)),
        ]
    found = [f"{int(m.any(axis=-1).sum())} of {n} pixels are {what}" for what, m in problems if m.any()]
    if found:
        raise HarnessError(
            f"scene {scene_name}: the {buffer} buffer is invalid ({'; '.join(found)}): references "
            f"must be finite, >= 0 and <= {MAX_VALUE:g}; nothing was cached"
        )


# ---------------------------------------------------------------------------------------------
# rendering


def stages(spp: int, environment: bool = False) -> list[tuple[str, int]]:
    """(name, cost weight) of an entry's renders in render order; weights only drive the progress
    bar. ``environment_weight`` only for a scene with a distant emitter (`environment`)."""
    return [
        ("gbuffer", 1),
        ("color", COLOR_SPP),
        ("specular_albedo", spp // 4 + 1),
        ("reflection", spp),
        ("reflection_seed2", spp),
        ("oracle", spp // 2 + 1),
        ("visible_weight", spp // 2 + 1),
        *([("environment_weight", spp // 4 + 1)] if environment else []),
        ("refine", spp),
        ("full", FULL_SPP * 3),
    ]


class _Progress:
    """One progress bar over the :func:`stages` of an entry, and the seconds of each stage."""

    def __init__(self, desc: str, spp: int, progress: bool, environment: bool = False):
        from tqdm import tqdm  # deferred: tqdm loads only when a progress bar is shown

        self.weights = dict(stages(spp, environment))
        self.seconds: dict[str, float] = {}
        self.bar = tqdm(
            total=float(sum(self.weights.values())),
            disable=None if progress else True,
            unit="u",
            desc=desc,
            bar_format="{l_bar}{bar}| {elapsed}<{remaining} {postfix}",
        )

    def run(self, name, fn, per_spp=None):
        """``fn(callback)``, timed; ``per_spp``: the callback advances the bar per finished spp."""
        self.bar.set_postfix_str(name)
        t0 = time.perf_counter()
        cb = None
        if per_spp:
            w = self.weights[name] / per_spp
            cb = lambda k: self.bar.update(k * w)
        out = fn(cb)
        self.seconds[name] = round(time.perf_counter() - t0, 3)
        if not per_spp:
            self.bar.update(self.weights[name])
        return out


def render_entry(scene, width, height, roughness, spp, seed, progress) -> tuple[Frame, dict, np.ndarray, dict]:
    """Render everything of one entry in this process; returns (frame, images, f0, meta parts)."""
    sky = has_environment(scene, width, height, roughness)
    bar = _Progress(f"{scene.name} {width}x{height} r={roughness_label(roughness)}", spp, progress, sky)
    try:
        t_all = time.perf_counter()
        mi_scene = scene.load(width, height, roughness)
        bar.seconds["load"] = round(time.perf_counter() - t_all, 3)
        g, frame = _render_frame(scene, mi_scene, spp, seed, bar)
        images = _render_lobes(mi_scene, frame, spp, seed, bar)
        refined = bar.run("refine", lambda cb: converge(scene, mi_scene, frame, images, spp, seed))
        images["full"] = bar.run("full", lambda cb: render_full(mi_scene, seed))
        bar.seconds["total"] = round(time.perf_counter() - t_all, 3)
    finally:
        bar.bar.close()
    return frame, masked(scene, frame, images), g.f0, {"render_seconds": bar.seconds, "adaptive": refined}


def converge(scene, mi_scene, frame: Frame, images: dict, spp: int, seed: int) -> dict:
    """Refine the two reflection renders of ``images`` in place until their noise meets
    :data:`harness.frames.adaptive.NOISE_TARGET` (:func:`harness.frames.adaptive.refine`; the
    refined images are validated like every render); returns the ``adaptive`` record of meta.json."""
    record = refine(mi_scene, frame.reflective, images, spp, seed)
    for k in ("reflection", "reflection_seed2"):
        validate_buffer(scene.name, k, images[k])
    return record


def _render_frame(scene, mi_scene, spp, seed, bar: _Progress):
    """The G-buffer and the Frame (colour and specular albedo validated)."""
    g = bar.run("gbuffer", lambda cb: gb.trace_gbuffer(mi_scene))
    color = bar.run("color", lambda cb: gb.render_color(mi_scene, COLOR_SPP, seed, sanitize=False))
    validate_buffer(scene.name, "color", color)
    albedo = bar.run(
        "specular_albedo",
        lambda cb: render_pixel_centres(mi_scene, make_integrator("white"), spp, seed, progress=cb),
        per_spp=spp,
    )
    validate_buffer(scene.name, "specular_albedo", albedo)
    return g, frame_of(scene, g, color, albedo)


def _render_lobes(mi_scene, frame: Frame, spp, seed, bar: _Progress) -> dict:
    """reflection, reflection_seed2, oracle and visible_weight (not yet validated nor masked)."""
    images: dict[str, np.ndarray] = {}
    refl = make_integrator("reflection")
    images["reflection"] = bar.run(
        "reflection", lambda cb: render_pixel_centres(mi_scene, refl, spp, seed, progress=cb), spp
    )
    images["reflection_seed2"] = bar.run(
        "reflection_seed2", lambda cb: render_pixel_centres(mi_scene, refl, spp, seed + 1, progress=cb), spp
    )
    images["oracle"] = bar.run(
        "oracle",
        lambda cb: render_pixel_centres(mi_scene, make_integrator("oracle", frame=frame), spp, seed, progress=cb),
        spp,
    )
    images["visible_weight"] = bar.run(
        "visible_weight",
        lambda cb: render_pixel_centres(mi_scene, make_integrator("visible", frame=frame), spp, seed, progress=cb),
        spp,
    )
    if frame.environment is not None:  # only a scene with a distant emitter has rays that leave it
        images["environment_weight"] = bar.run(
            "environment_weight",
            lambda cb: render_pixel_centres(mi_scene, make_integrator("escape"), spp, seed, progress=cb),
            spp,
        )
    return images


def frame_of(scene, g, color, albedo) -> Frame:
    """The Frame of a G-buffer, colour and specular albedo (HarnessError when it breaks the contract)."""
    try:
        return gb.frame_from(g, color, albedo)
    except ValueError as e:  # FrameError: a G-buffer that breaks the Frame contract
        raise HarnessError(f"scene {scene.name}: the G-buffer is invalid ({e}); nothing was cached") from None


def masked(scene, frame: Frame, images: dict) -> dict:
    """Validate every image (before masking: a bad value anywhere is a bad render), then zero the
    lobe images outside the reflective pixels."""
    for k, v in images.items():
        validate_buffer(scene.name, k, v)
    refl_mask = frame.reflective
    for k in lobe_images(frame.environment is not None):
        images[k] = np.where(refl_mask[..., None], images[k], 0.0).astype(np.float32)
    return images


def ratio_oracle(oracle, visible_weight, specular_albedo) -> np.ndarray:
    """The ratio-estimator oracle, (H, W, 3) float32: per pixel and channel ``oracle /
    visible_weight * specular_albedo`` (the lobe average of the colour buffer over the part of the
    lobe that reaches the screen, times the whole lobe weight) where ``visible_weight > 0``, and 0
    where no lobe sample reaches the screen (nothing there to renormalise; a method finds nothing
    there either). Computed in float64: the three images share their samples, so the quotient is
    at most the brightest colour its samples read."""
    o = np.asarray(oracle, np.float64)
    v = np.asarray(visible_weight, np.float64)
    a = np.asarray(specular_albedo, np.float64)
    safe = np.where(v > 0, v, 1.0)
    return np.where(v > 0, o / safe * a, 0.0).astype(np.float32)


#: The lobe images of every entry, which :func:`masked` zeroes outside the reflective pixels.
LOBE_IMAGES = ("reflection", "reflection_seed2", "oracle", "visible_weight")


def lobe_images(environment: bool) -> tuple:
    """The lobe images of an entry: :data:`LOBE_IMAGES`, and ``environment_weight`` where its scene
    has a distant emitter (`environment`)."""
    return LOBE_IMAGES + (("environment_weight",) if environment else ())


def render_full(mi_scene, seed: int) -> np.ndarray:
    """The ``full`` context image: ``path`` max_depth FULL_MAX_DEPTH through the film, FULL_SPP."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    img = mi.render(
        mi_scene, integrator=mi.load_dict({"type": "path", "max_depth": FULL_MAX_DEPTH}), spp=FULL_SPP, seed=int(seed)
    )
    return np.array(img, dtype=np.float32)[..., :3]
