"""The four methods (SSLR, HZCT, SSCT, SSSR) behind one interface: ``method(frame, settings) -> Reflection``.

``METHODS`` maps a name to a :class:`Method`; each has a settings dataclass
with the paper's defaults and a ``sweep()`` of its quality knobs for the
error-against-time plots.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from .frame import Frame, Reflection

__all__ = [
    "Method",
    "METHODS",
    "PAPER",
    "PAPER_SUFFIX",
    "HitValidation",
    "SSLRSettings",
    "HZCTSettings",
    "SSCTSettings",
    "SSSRSettings",
    "get_method",
]


def _check(settings, **rules) -> None:
    """Raise ValueError naming the field for a setting outside its range.
    rules: field -> (low, high, inclusive low?) with None for an open side."""
    for name, (lo, hi, lo_incl) in rules.items():
        v = getattr(settings, name)
        bad = (lo is not None and (v < lo if lo_incl else v <= lo)) or (hi is not None and v > hi)
        if bad or v != v:
            side = f"{'>=' if lo_incl else '>'} {lo}" if lo is not None else ""
            rng = " and ".join(x for x in (side, f"<= {hi}" if hi is not None else "") if x)
            raise ValueError(f"{type(settings).__name__}.{name} must be {rng}, got {v!r}")


_COMMON = dict(thickness=(0.0, None, False), border_fade=(0.0, 0.5, True))
_CHOICES = dict(border_fade_shape=("rect", "radial"), self_hit=("plane", "distance", "none"))


def _choose(settings, **choices) -> None:
    """Raise ValueError naming the field for a string setting outside its choices."""
    for name, allowed in choices.items():
        v = getattr(settings, name)
        if v not in allowed:
            raise ValueError(
                f"{type(settings).__name__}.{name} must be one of {', '.join(map(repr, allowed))}, got {v!r}"
            )


# Every knob below has the corrected default first; the published value of each
# (with its source) is in ``PAPER`` at the end of this module and in docs/methods.md.


@dataclasses.dataclass(frozen=True)
class HitValidation:
    """The knobs every screen-space tracer shares: how a hit is validated (``ssct.validate``) and
    the resolution it traces at (``ssct.rescale``). The settings classes of SSLR, HZCT, SSCT and
    SSSR take them from here, so each is defined and documented once."""

    thickness: float = 0.02  #: a hit must lie within this fraction of the depth behind the surface (inf: no test)
    border_fade: float = 0.0  #: width of the border fade (fraction of the smaller side, or of the radius for 'radial')
    border_fade_shape: str = "rect"  #: 'rect': distance to the nearest border; 'radial': 2|uv - 0.5| (ForkENGINE)
    self_hit: str = "plane"  #: 'plane': reject hits on the origin's own tangent plane; 'distance': < 1 px away; 'none'
    backface: bool = True  #: reject hits on surfaces that face away from the ray
    end_hit: bool = (
        True  #: a ray running off to infinity inside the screen hits the surface of the last pixel it passes behind
    )
    resolution_scale: float = 1.0  #: trace at 1, 1/2 or 1/4 of the frame's resolution (ssct.rescale)


@dataclasses.dataclass(frozen=True)
class SSLRSettings(HitValidation):
    """SSLR (Killzone-style): linear march + binary refinement, glossy by a
    blurred trace buffer."""

    max_steps: int = 0  #: linear march steps per ray (stride_mode 'px', 'uv_roughness'); 0: enough to cross the screen's diagonal at stride_px
    stride_px: float = 1.0  #: screen-space step length, pixels (stride_mode 'px'); the shortest stride of 'extent'
    stride_mode: str = "extent"  #: 'extent': extent_steps samples spread over each ray's screen extent (stride t_end / extent_steps, at least stride_px); 'px': constant stride_px; 'uv_roughness': Hermanns' lerp(0.001, 0.1, alpha) in uv units
    extent_steps: int = 256  #: samples per ray of stride_mode 'extent' (a bound that does not grow with the resolution)
    glossy_first_stride: float = 2.0  #: stride_mode 'extent' on a glossy pixel: the first stride in extent strides (t_end / extent_steps times this, at least stride_px), from which the steps grow (glossy_stride); 1: the mirror's first stride
    glossy_stride: float = 0.1  #: stride_mode 'extent' on a glossy pixel: each step grows to at most this fraction of the blur's sigma at the distance travelled (ssct.sslr.glossy_growth; the blur hides what a finer march finds); 0: the extent stride at every roughness
    refine_steps: int = 8  #: binary-search halvings after the first crossing (0: the midpoint of the last two samples)
    footprint: str = "cone"  #: glossy blur: 'cone' (lobe footprint at the hit distance) or 'hermanns' (lod = 2 mips alpha 5 min(d_uv, 1))
    mask: bool = True  #: blur the trace buffer premultiplied by the hit mask (False: misses blur in as black)

    def __post_init__(self):
        _check(
            self,
            max_steps=(0, None, True),
            stride_px=(0.0, None, False),
            refine_steps=(0, None, True),
            extent_steps=(1, None, True),
            glossy_first_stride=(1.0, None, True),
            glossy_stride=(0.0, None, True),
            **_COMMON,
        )
        _choose(self, stride_mode=("extent", "px", "uv_roughness"), footprint=("cone", "hermanns"), **_CHOICES)


@dataclasses.dataclass(frozen=True)
class HZCTSettings(HitValidation):
    """HZCT (GPU Pro 5): Hi-Z traversal + cone tracing; camera-facing rays faded."""

    max_iterations: int = 256  #: Hi-Z traversal iterations per ray (book: 64; 256 lets >= 99.5 % of rays end at 1080p, docs/performance.md)
    thick_traversal: bool = True  #: rays pass behind surfaces more than `thickness` in front of them (published fix); False: the book's infinitely thick depth buffer
    hiz_climb: str = "parent"  #: after crossing a cell the traversal goes up a level only where it also left the parent cell ('parent'; a crossing inside it stays on the sibling's level), or after every crossing ('always': the book)
    cone_steps: int = 7  #: circles along the cone (book: 7)
    visibility: bool = (
        True  #: weight cone circles by pre-integrated visibility (book); False: by geometry coverage only
    )
    visibility_model: str = "planar"  #: 'planar' (1 on any plane, occluded fraction behind a step), 'hermanns' (z_i / max z_i), 'book' (GPU Pro 5 as printed, saturated)
    visibility_depth: bool = True  #: blend the visibility by where the hit lies in the cell's depth range (1 at its front; the book's min-max weight)
    cone_angle: str = "ggx"  #: half angle: 'ggx' (2 atan(alpha), the GGX median) or 'hermanns' (alpha / 2 radians)
    first_circle: str = (
        "hit"  #: 'hit': first circle centred on the hit; 'extend': h += base (ForkENGINE); 'apex': the book's triangle
    )
    footprint: str = (
        "gaussian"  #: circle -> blur: 'gaussian' (sigma = sigma_per_radius r) or 'log2' (mip = log2 r, GPU Pro 5)
    )
    sigma_per_radius: float = (
        1.0  #: Gaussian sigma per inscribed-circle radius (footprint 'gaussian'; calibrated against the oracle)
    )
    aniso_taps: int = 3  #: taps per circle along the ray's screen direction, odd (1: a round footprint)
    stop_at_reflector: bool = (
        True  #: stop before a circle that reads the reflector's own surface (what is left is missing coverage)
    )
    normalize: bool = (
        False  #: divide the radiance by the accumulated weight (ForkENGINE); False: coverage says what is missing
    )
    facing_fade: float = 10.0  #: camera-facing rays: weight saturate(facing_fade * r_z)

    def __post_init__(self):
        _check(
            self,
            max_iterations=(1, None, True),
            cone_steps=(1, None, True),
            facing_fade=(0.0, None, False),
            sigma_per_radius=(0.0, None, False),
            aniso_taps=(1, 9, True),
            **_COMMON,
        )
        if self.aniso_taps % 2 == 0:
            raise ValueError(
                f"{type(self).__name__}.aniso_taps must be odd (a centre tap and pairs), got {self.aniso_taps}"
            )
        _choose(
            self,
            visibility_model=("planar", "hermanns", "book"),
            hiz_climb=("parent", "always"),
            cone_angle=("ggx", "hermanns"),
            first_circle=("hit", "extend", "apex"),
            footprint=("gaussian", "log2"),
            **_CHOICES,
        )


@dataclasses.dataclass(frozen=True)
class SSCTSettings(HZCTSettings):
    """SSCT (Hermanns): HZCT plus a linear-march fallback for rays whose
    screen-space depth step is <= fallback_epsilon.

    The step is measured as the relative change of inverse depth per pixel,
    ``-dq / q0`` (scale-free). Hermanns compares the post-projective depth step
    over a view-space step of length `near` with 1e-5, which depends on the
    near and far planes. Both send every camera-facing and parallel ray to the
    fallback; they differ only for rays moving away very slowly. Here 1e-4 (a
    depth change under 4 % across a 320x180 screen's diagonal): rays just above
    1e-5 are nearly parallel to the image plane, where the Hi-Z traversal misses
    hits (window at alpha 0: 42 of them, docs/methods.md). SSCT keeps
    camera-facing rays, so the inherited ``facing_fade`` has no effect here (as
    in Hermanns' code, where the fallback drops the mirror fade).

    ``fallback_retry`` also marches rays away from the camera whose traversal
    did not end in a hit validation accepts: 'unfinished' (the default) takes
    the rejected hits and the rays that ran out of ``max_iterations``."""

    fallback_epsilon: float = 1e-4  #: relative inverse-depth step per pixel (-dq/q0) at or below which a ray takes the fallback (Hermanns: 1e-5 on the post-projective step)
    fallback_steps: int = 0  #: linear-march steps of the fallback; 0: enough to cross the screen's diagonal
    fallback_first_step: float = 1.0  #: the fallback's first step, in fallback_step_unit
    fallback_step_unit: str = (
        "px"  #: 'px': pixels; 'uv': uv units (x / W, y / H) along the ray, as Hermanns' shader steps
    )
    fallback_growth: float = 1.0  #: step multiplier per fallback step (Hermanns: 1.5; 1 = constant steps)
    fallback_refine_steps: int = 30  #: binary-search halvings of the fallback
    fallback_retry: str = "unfinished"  #: rays away from the camera the fallback also marches: 'rejected' (validation rejects the traversal's hit), 'unfinished' (also out of iterations), 'missed' (also every traversal miss); 'none': Hermanns (only rays at or below fallback_epsilon)
    fallback_mode: str = "hiz"  #: how the fallback traces: 'hiz' (closest-depth hierarchical traversal, any direction, ssct.trace_closest) or 'linear' (the linear march: fallback_steps, fallback_growth, ...)
    fallback_iterations: int = 256  #: iteration budget of the 'hiz' fallback traversal

    def __post_init__(self):
        super().__post_init__()
        _check(
            self,
            fallback_epsilon=(0.0, None, True),
            fallback_steps=(0, None, True),
            fallback_growth=(1.0, None, True),
            fallback_refine_steps=(0, None, True),
            fallback_first_step=(0.0, None, False),
        )
        _check(self, fallback_iterations=(1, None, True))
        _choose(
            self,
            fallback_step_unit=("px", "uv"),
            fallback_retry=("none", "rejected", "unfinished", "missed"),
            fallback_mode=("hiz", "linear"),
        )


@dataclasses.dataclass(frozen=True)
class SSSRSettings(HitValidation):
    """Stochastic SSR (Stachowiak 2015, FidelityFX SSSR): GGX-VNDF rays, traced as SSCT
    traces its mirror rays, resolved by a ratio estimator (``ssct.sssr``)."""

    rays_per_pixel: int = 4  #: VNDF rays per glossy pixel (a mirror pixel traces 1), stratified
    seed: int = 0  #: random seed: the same seed gives bit-identical output
    resolve_radius: float = 4.0  #: spatial resolve: neighbours drawn within this radius, pixels (0: no resolve)
    resolve_samples: int = 8  #: spatial resolve: neighbours whose rays a pixel reuses (0: no resolve)
    roughness_threshold: float = (
        math.inf
    )  #: pixels with alpha at or above this trace nothing (FidelityFX: 0.2, then an environment map)
    max_iterations: int = 256  #: Hi-Z traversal iterations per ray (as HZCT's: with 64, 26 % of the rays on atrium at 1080p, alpha 0.1, ran out and were marched again from their start; with 256, 0.05 %, docs/performance.md)
    thick_traversal: bool = True  #: min-max Hi-Z traversal (rays pass behind surfaces more than `thickness` in front)
    hiz_climb: str = "parent"  #: as HZCTSettings.hiz_climb ('always': FidelityFX's one level up after every crossing)
    fallback_epsilon: float = 1e-4  #: rays moving away by at most this relative 1/z step per pixel take the linear march (as SSCT; 0.03 measured 0.2238 / 0.2102 against the oracle on atrium / cornell at alpha 0.1, 1e-4 with fallback_retry 'unfinished' 0.2281 / 0.2101 in about half the time)
    fallback_steps: int = 0  #: linear-march steps; 0: enough to cross the screen's diagonal
    fallback_first_step: float = 1.0  #: first linear-march step, pixels
    fallback_growth: float = 1.05  #: step multiplier per linear-march step (1.05: log(D) steps across a screen's diagonal D instead of D; HDR-FLIP against the oracle at alpha 0.1 equal to 1.0's within the estimate's noise, docs/methods.md)
    fallback_refine_steps: int = 30  #: binary-search halvings of the linear march
    fallback_retry: str = "unfinished"  #: traversal results marched again, as SSCTSettings.fallback_retry ('none', 'rejected', 'unfinished', 'missed')
    fallback_mode: str = "linear"  #: how the fallback traces: 'linear' (the march, growth fallback_growth) or 'hiz' (the closest-depth traversal, ssct.trace_closest). Linear by default: at alpha 0.1 on atrium at 1080p the traversal took 16.5 s against the march's 2.8 s for its 5.4M glossy rays (grazing rays crawl along their own surface) and lost 0.01 HDR-FLIP against the oracle (docs/performance.md)
    fallback_iterations: int = 256  #: iteration budget of the 'hiz' fallback traversal
    mirror_hits: bool = (
        True  #: also trace glossy pixels' mirror rays for diagnostics['hit_px'] (untimed, not in the estimate)
    )

    def __post_init__(self):
        _check(
            self,
            rays_per_pixel=(1, 4096, True),
            seed=(0, 2**32 - 1, True),
            resolve_radius=(0.0, 64.0, True),
            resolve_samples=(0, 256, True),
            roughness_threshold=(0.0, None, False),
            max_iterations=(1, None, True),
            fallback_epsilon=(0.0, None, True),
            fallback_steps=(0, None, True),
            fallback_first_step=(0.0, None, False),
            fallback_growth=(1.0, None, True),
            fallback_refine_steps=(0, None, True),
            **_COMMON,
        )
        for name in ("rays_per_pixel", "seed", "resolve_samples", "max_iterations"):
            if not isinstance(getattr(self, name), int) or isinstance(getattr(self, name), bool):
                raise ValueError(f"{type(self).__name__}.{name} must be an integer, got {getattr(self, name)!r}")
        _check(self, fallback_iterations=(1, None, True))
        _choose(
            self,
            fallback_retry=("none", "rejected", "unfinished", "missed"),
            hiz_climb=("parent", "always"),
            fallback_mode=("hiz", "linear"),
            **_CHOICES,
        )


@dataclasses.dataclass(frozen=True)
class Method:
    """A method under one name: its settings class, the preset it runs by default
    (``defaults``; None: the class defaults) and its sweep.

    The estimators differ in what they do with the part of a lobe the screen does not hold,
    which is what the harness's *partial* and *off screen* classes measure:

    * SSLR (the trace buffer's mirror hits blurred over the footprint, misses weighing 0 in
      ``blur(rgb m) / blur(t)``) and SSSR (its resolve divides by the weight of **all** its
      rays, ``sum w V L / sum w``, misses keeping their weight, ``ssct.sssr``) count what they
      do not find as 0;
    * HZCT and SSCT renormalise what they found to the whole lobe: one mirror hit gives its
      cone the full weight of the lobe, filled from the colour around the hit (``ssct.cone``),
      and with ``normalize`` (SSCT as published) the radiance is divided by the accumulated
      weight outright.
    """

    name: str
    title: str
    settings_cls: type
    run_fn: Callable[[Frame, object], Reflection]
    sweep_fn: Callable[[], list]
    defaults: object = None

    def __call__(self, frame: Frame, settings=None) -> Reflection:
        if settings is None:
            settings = self.default_settings()
        if not isinstance(settings, self.settings_cls) or type(settings) is not self.settings_cls:
            raise TypeError(f"{self.name} takes {self.settings_cls.__name__}, got {type(settings).__name__}")
        if not hasattr(settings, "resolution_scale"):  # a plugin's settings without the knob
            return self.run_fn(frame, settings)
        from .rescale import run_scaled

        return run_scaled(self.run_fn, frame, settings)

    def default_settings(self):
        return self.defaults if self.defaults is not None else self.settings_cls()

    def sweep(self) -> list:
        """Settings for an error-against-time sweep, cheapest first; the default is among them."""
        return self.sweep_fn()


# ---- the published presets ---------------------------------------------------------
# Each value is what the publication does; docs/methods.md cites the source of every one.
# SSLR: Hermanns' SSLR (ForkENGINE SSLRRayTracePixelShader.glsl, SSLRReflectionPixelShader.glsl),
# the SSLR the paper measured.
SSLR_PAPER = SSLRSettings(
    max_steps=200,
    stride_mode="uv_roughness",
    refine_steps=0,
    thickness=math.inf,
    footprint="hermanns",
    mask=False,
    border_fade=0.0,
    self_hit="none",
    backface=False,
    end_hit=False,
)
# HZCT: GPU Pro 5 ch. II.4 where the book prints it; the cone angle, which the book derives from a
# specular-power mapping it does not print, and the fade widths from Hermanns' HZCT (ForkENGINE).
HZCT_PAPER = HZCTSettings(
    max_iterations=64,
    thick_traversal=False,
    hiz_climb="always",
    cone_steps=7,
    visibility=True,
    visibility_model="book",
    visibility_depth=False,
    cone_angle="hermanns",
    first_circle="apex",
    footprint="log2",
    aniso_taps=1,
    stop_at_reflector=False,
    normalize=False,
    thickness=math.inf,
    border_fade=0.2,
    border_fade_shape="radial",
    self_hit="none",
    backface=False,
    end_hit=False,
    facing_fade=10.0,
)
# SSCT: Hermanns' shader (ForkENGINE SSCTReflectionPixelShader.glsl, SSCTVisibilityMapPixelShader.glsl).
SSCT_PAPER = SSCTSettings(
    **{**dataclasses.asdict(HZCT_PAPER), "visibility_model": "hermanns", "first_circle": "extend", "normalize": True},
    fallback_epsilon=1e-5,
    fallback_steps=100,
    fallback_growth=1.5,
    fallback_refine_steps=30,
    fallback_first_step=0.001,
    fallback_mode="linear",
    fallback_step_unit="uv",
    fallback_retry="none",
)
# SSSR: FidelityFX SSSR v1.3's sample defaults where they apply (sample/src/DX12/Sources/UI.cpp:406-413,
# ffx-sssr/ffx_sssr.h FFX_SSSR_ValidateHit; docs/methods.md). One ray per pixel where FidelityFX shoots one
# per 2x2 quad and copies it; its spatial denoiser (ffx-dnsr) is not Stachowiak's resolve: no resolve.
SSSR_PAPER = SSSRSettings(
    rays_per_pixel=1,
    resolve_radius=0.0,
    resolve_samples=0,
    roughness_threshold=0.2,
    max_iterations=128,
    hiz_climb="always",
    fallback_mode="linear",
    thickness=0.015,
    border_fade=0.05,
    self_hit="distance",
)
PAPER = {"sslr": SSLR_PAPER, "hzct": HZCT_PAPER, "ssct": SSCT_PAPER, "sssr": SSSR_PAPER}
#: Suffix of a published preset's name: ``hzct@paper``.
PAPER_SUFFIX = "@paper"


def _sslr_sweep():
    return (
        [SSLRSettings(resolution_scale=0.5)]
        + [
            SSLRSettings(stride_mode="px", max_steps=s, stride_px=st)
            for s, st in ((24, 4.0), (48, 3.0), (96, 2.0), (192, 1.5), (0, 1.0), (0, 0.5))
        ]
        + [SSLRSettings(extent_steps=n) for n in (64, 128, 256, 512)]
        + [SSLRSettings(glossy_stride=g) for g in (0.0, 0.25, 0.5, 1.0)]
        + [SSLRSettings(glossy_first_stride=1.0)]
        + [SSLRSettings(footprint="hermanns"), SSLRSettings(mask=False)]
    )


def _cone_knobs(cls):
    """A few corrections set back to their published values (every knob alone: ``ssct-harness ablation``)."""
    return [cls(thick_traversal=False), cls(visibility_model="hermanns"), cls(first_circle="extend"), cls(aniso_taps=1)]


def _hzct_sweep():
    return (
        [HZCTSettings(resolution_scale=0.5)]
        + _cone_knobs(HZCTSettings)
        + [HZCTSettings(max_iterations=i, cone_steps=c) for i, c in ((16, 3), (32, 5), (64, 7), (128, 9), (256, 7))]
    )


def _ssct_sweep():
    return (
        [
            SSCTSettings(resolution_scale=0.5),
            SSCTSettings(fallback_growth=1.5, fallback_steps=100),
            SSCTSettings(fallback_growth=1.2),
            SSCTSettings(fallback_growth=1.02),
            SSCTSettings(fallback_retry="none"),
            SSCTSettings(fallback_mode="linear"),
            SSCTSettings(fallback_retry="missed"),
        ]
        + _cone_knobs(SSCTSettings)
        + [
            SSCTSettings(max_iterations=i, cone_steps=c, fallback_steps=f)
            for i, c, f in ((16, 3, 25), (32, 5, 50), (64, 7, 100), (128, 9, 0), (256, 7, 0))
        ]
    )


def _sssr_sweep():
    """Rays per pixel 1, 2, 4, 8, 16 with the spatial resolve, and 1, 4 and 16 without it."""
    return [
        SSSRSettings(rays_per_pixel=n, resolve_radius=rr, resolve_samples=rs)
        for n, rr, rs in (
            (1, 0.0, 0),
            (1, 4.0, 8),
            (2, 4.0, 8),
            (4, 0.0, 0),
            (4, 4.0, 8),
            (8, 4.0, 8),
            (16, 0.0, 0),
            (16, 4.0, 8),
        )
    ]


def _run_sssr(frame, settings):
    from .sssr import run_sssr

    return run_sssr(frame, settings)


def _run_sslr(frame, settings):
    from .pipeline import run_sslr

    return run_sslr(frame, settings)


def _run_hzct(frame, settings):
    from .pipeline import run_cone_method

    return run_cone_method(frame, settings, fallback=False)


def _run_ssct(frame, settings):
    from .pipeline import run_cone_method

    return run_cone_method(frame, settings, fallback=True)


def _registry() -> dict:
    base = {
        "sslr": ("SSLR", SSLRSettings, _run_sslr, _sslr_sweep),
        "hzct": ("HZCT", HZCTSettings, _run_hzct, _hzct_sweep),
        "ssct": ("SSCT", SSCTSettings, _run_ssct, _ssct_sweep),
        "sssr": ("SSSR", SSSRSettings, _run_sssr, _sssr_sweep),
    }
    out = {}
    for name, (title, cls, run, sweep) in base.items():
        out[name] = Method(name, title, cls, run, sweep)
        paper = PAPER[name]
        out[name + PAPER_SUFFIX] = Method(
            name + PAPER_SUFFIX, title + " (paper)", cls, run, lambda paper=paper: [paper], defaults=paper
        )
    return out


#: Every method by name: the corrected default (``hzct``) and the published preset (``hzct@paper``).
METHODS: dict[str, Method] = _registry()


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise KeyError(f"unknown method {name!r}; known: {', '.join(METHODS)}") from None
