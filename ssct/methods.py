"""The four methods (SSLR, HZCT, SSCT, SSSR) behind one interface: ``method(frame, settings) -> Reflection``.

``METHODS`` maps a name to a :class:`Method`; each has a settings dataclass
with the corrected defaults and a ``sweep()`` of its quality knobs for the
error-against-time plots. Every field is a :func:`ssct.knob.knob`: its default, its doc and the
range or choices ``__post_init__`` validates, which docs/methods.md's tables are generated from
(``python -m harness.report.knob_docs --write``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from .frame import Frame, Reflection
from .knob import check_bounds, check_choices, declared, knob
from .presets import PAPER_VALUES
from .probe import FALLBACKS, fallback_pass, resolve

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

# Choices two classes share (SSCT's from HZCT by inheritance, SSSR's own fields).
_HIZ_CLIMBS = ("parent", "always")
_RETRIES = ("none", "rejected", "unfinished", "missed")
_FALLBACK_MODES = ("hiz", "linear")

# Every knob below has the corrected default first; the published value of each (with its
# source) is in ssct/presets.py (``PAPER_VALUES``, ``PAPER_SOURCES``; ``PAPER`` below) and in
# docs/methods.md.


@dataclasses.dataclass(frozen=True)
class HitValidation:
    """The knobs every screen-space tracer shares: how a hit is validated (``ssct.validate``) and
    the resolution it traces at (``ssct.rescale``). The settings classes of SSLR, HZCT, SSCT and
    SSSR take them from here, and validate every range and choice declared here, so each is
    defined and documented once."""

    thickness: float = knob(
        0.02, "a hit must lie within this fraction of the depth behind the surface (inf: no test)", gt=0.0
    )
    border_fade: float = knob(
        0.0,
        "width of the border fade (fraction of the smaller side, or of the radius for 'radial')",
        ge=0.0,
        le=0.5,
    )
    border_fade_shape: str = knob(
        "rect",
        "'rect': distance to the nearest border; 'radial': 2|uv - 0.5| (ForkENGINE)",
        choices=("rect", "radial"),
    )
    self_hit: str = knob(
        "plane",
        "'plane': reject hits on the origin's own tangent plane; 'distance': < 1 px away; 'none'",
        choices=("plane", "distance", "none"),
    )
    backface: bool = knob(True, "reject hits on surfaces that face away from the ray")
    end_hit: bool = knob(
        True, "a ray running off to infinity inside the screen hits the surface of the last pixel it passes behind"
    )
    resolution_scale: float = knob(
        1.0, "trace at 1, 1/2 or 1/4 of the frame's resolution (ssct.rescale checks it when the method runs)"
    )
    fallback: str = knob(
        "auto",
        "what fills the lobe the screen did not give (ssct.probe): 'environment' (the scene's envmap or constant "
        "emitter), 'probe' (a probe rendered at a point), 'none'; 'auto': 'environment' where the frame has one",
        choices=FALLBACKS,
    )


#: The shared knobs every method's ``__post_init__`` validates (their ranges; their choices).
_COMMON = declared(HitValidation, "bounds")
_CHOICES = declared(HitValidation, "choices")


@dataclasses.dataclass(frozen=True)
class SSLRSettings(HitValidation):
    """SSLR (Killzone-style): linear march + binary refinement, glossy by a
    blurred trace buffer."""

    max_steps: int = knob(
        0,
        "linear march steps per ray (stride_mode 'px', 'uv_roughness'); 0: enough to cross the screen's "
        "diagonal at stride_px",
        ge=0,
    )
    stride_px: float = knob(
        1.0, "screen-space step length (stride_mode 'px'); the shortest stride of 'extent'", gt=0.0, unit="px"
    )
    stride_mode: str = knob(
        "extent",
        "'extent': extent_steps samples spread over each ray's screen extent (stride t_end / extent_steps, at "
        "least stride_px); 'px': constant stride_px; 'uv_roughness': Hermanns' lerp(0.001, 0.1, alpha) in uv units",
        choices=("extent", "px", "uv_roughness"),
    )
    extent_steps: int = knob(
        256,
        "samples per ray of stride_mode 'extent' (a bound that does not grow with the resolution)",
        ge=1,
    )
    glossy_first_stride: float = knob(
        2.0,
        "stride_mode 'extent' on a glossy pixel: the first stride in extent strides (t_end / extent_steps times "
        "this, at least stride_px), from which the steps grow (glossy_stride); 1: the mirror's first stride",
        ge=1.0,
    )
    glossy_stride: float = knob(
        0.1,
        "stride_mode 'extent' on a glossy pixel: each step grows to at most this fraction of the blur's sigma at "
        "the distance travelled (ssct.sslr.glossy_growth; the blur hides what a finer march finds); 0: the "
        "extent stride at every roughness",
        ge=0.0,
    )
    refine_steps: int = knob(
        8, "binary-search halvings after the first crossing (0: the midpoint of the last two samples)", ge=0
    )
    footprint: str = knob(
        "cone",
        "glossy blur: 'cone' (lobe footprint at the hit distance) or 'hermanns' (lod = 2 mips alpha 5 min(d_uv, 1))",
        choices=("cone", "hermanns"),
    )
    mask: bool = knob(True, "blur the trace buffer premultiplied by the hit mask (False: misses blur in as black)")

    def __post_init__(self):
        check_bounds(
            self,
            "max_steps",
            "stride_px",
            "refine_steps",
            "extent_steps",
            "glossy_first_stride",
            "glossy_stride",
            *_COMMON,
        )
        check_choices(self, "stride_mode", "footprint", *_CHOICES)


@dataclasses.dataclass(frozen=True)
class HZCTSettings(HitValidation):
    """HZCT (GPU Pro 5): Hi-Z traversal + cone tracing; camera-facing rays faded."""

    max_iterations: int = knob(
        256,
        "Hi-Z traversal iterations per ray (book: 64; 256 lets >= 99.5 % of rays end at 1080p, docs/performance.md)",
        ge=1,
    )
    thick_traversal: bool = knob(
        True,
        "rays pass behind surfaces more than `thickness` in front of them (published fix); False: the book's "
        "infinitely thick depth buffer",
    )
    hiz_climb: str = knob(
        "parent",
        "after crossing a cell the traversal goes up a level only where it also left the parent cell ('parent'; "
        "a crossing inside it stays on the sibling's level), or after every crossing ('always': the book)",
        choices=_HIZ_CLIMBS,
    )
    cone_steps: int = knob(7, "circles along the cone (book: 7)", ge=1)
    visibility: bool = knob(
        True, "weight cone circles by pre-integrated visibility (book); False: by geometry coverage only"
    )
    visibility_model: str = knob(
        "planar",
        "'planar' (1 on any plane, occluded fraction behind a step), 'hermanns' (z_i / max z_i), 'book' (GPU Pro "
        "5 as printed, saturated)",
        choices=("planar", "hermanns", "book"),
    )
    visibility_depth: bool = knob(
        True,
        "blend the visibility by where the hit lies in the cell's depth range (1 at its front; the book's min-max "
        "weight)",
    )
    cone_angle: str = knob(
        "ggx",
        "half angle: 'ggx' (2 atan(alpha), the GGX median) or 'hermanns' (alpha / 2 radians)",
        choices=("ggx", "hermanns"),
    )
    first_circle: str = knob(
        "hit",
        "'hit': first circle centred on the hit; 'extend': h += base (ForkENGINE); 'apex': the book's triangle",
        choices=("hit", "extend", "apex"),
    )
    footprint: str = knob(
        "gaussian",
        "circle -> blur: 'gaussian' (sigma = sigma_per_radius r) or 'log2' (mip = log2 r, GPU Pro 5)",
        choices=("gaussian", "log2"),
    )
    sigma_per_radius: float = knob(
        1.0,
        "Gaussian sigma per inscribed-circle radius (footprint 'gaussian'; calibrated against the oracle)",
        gt=0.0,
    )
    aniso_taps: int = knob(
        3, "taps per circle along the ray's screen direction, odd (1: a round footprint)", ge=1, le=9
    )
    stop_at_reflector: bool = knob(
        True, "stop before a circle that reads the reflector's own surface (what is left is missing coverage)"
    )
    normalize: bool = knob(
        False, "divide the radiance by the accumulated weight (ForkENGINE); False: coverage says what is missing"
    )
    facing_fade: float = knob(10.0, "camera-facing rays: weight saturate(facing_fade * r_z)", gt=0.0)

    def __post_init__(self):
        check_bounds(self, "max_iterations", "cone_steps", "facing_fade", "sigma_per_radius", "aniso_taps", *_COMMON)
        if self.aniso_taps % 2 == 0:
            raise ValueError(
                f"{type(self).__name__}.aniso_taps must be odd (a centre tap and pairs), got {self.aniso_taps}"
            )
        check_choices(self, "visibility_model", "hiz_climb", "cone_angle", "first_circle", "footprint", *_CHOICES)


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

    fallback_epsilon: float = knob(
        1e-4,
        "relative inverse-depth step per pixel (-dq/q0) at or below which a ray takes the fallback (Hermanns: "
        "1e-5 on the post-projective step)",
        ge=0.0,
    )
    fallback_steps: int = knob(0, "linear-march steps of the fallback; 0: enough to cross the screen's diagonal", ge=0)
    fallback_first_step: float = knob(1.0, "the fallback's first step, in fallback_step_unit", gt=0.0)
    fallback_step_unit: str = knob(
        "px",
        "'px': pixels; 'uv': uv units (x / W, y / H) along the ray, as Hermanns' shader steps",
        choices=("px", "uv"),
    )
    fallback_growth: float = knob(1.0, "step multiplier per fallback step (Hermanns: 1.5; 1 = constant steps)", ge=1.0)
    fallback_refine_steps: int = knob(30, "binary-search halvings of the fallback", ge=0)
    fallback_retry: str = knob(
        "unfinished",
        "rays away from the camera the fallback also marches: 'rejected' (validation rejects the traversal's "
        "hit), 'unfinished' (also out of iterations), 'missed' (also every traversal miss); 'none': Hermanns "
        "(only rays at or below fallback_epsilon)",
        choices=_RETRIES,
    )
    fallback_mode: str = knob(
        "hiz",
        "how the fallback traces: 'hiz' (closest-depth hierarchical traversal, any direction, ssct.trace_closest) "
        "or 'linear' (the linear march: fallback_steps, fallback_growth, ...)",
        choices=_FALLBACK_MODES,
    )
    fallback_iterations: int = knob(256, "iteration budget of the 'hiz' fallback traversal", ge=1)

    def __post_init__(self):
        super().__post_init__()
        check_bounds(
            self,
            "fallback_epsilon",
            "fallback_steps",
            "fallback_growth",
            "fallback_refine_steps",
            "fallback_first_step",
        )
        check_bounds(self, "fallback_iterations")
        check_choices(self, "fallback_step_unit", "fallback_retry", "fallback_mode")


@dataclasses.dataclass(frozen=True)
class SSSRSettings(HitValidation):
    """Stochastic SSR (Stachowiak 2015, FidelityFX SSSR): GGX-VNDF rays, traced as SSCT
    traces its mirror rays, resolved by a ratio estimator (``ssct.sssr``)."""

    rays_per_pixel: int = knob(4, "VNDF rays per glossy pixel (a mirror pixel traces 1), stratified", ge=1, le=4096)
    seed: int = knob(0, "random seed: the same seed gives bit-identical output", ge=0, le=2**32 - 1)
    resolve_radius: float = knob(
        4.0, "spatial resolve: neighbours drawn within this radius (0: no resolve)", ge=0.0, le=64.0, unit="px"
    )
    resolve_samples: int = knob(
        8, "spatial resolve: neighbours whose rays a pixel reuses (0: no resolve)", ge=0, le=256
    )
    roughness_threshold: float = knob(
        math.inf,
        "pixels with alpha at or above this trace nothing (FidelityFX: 0.2, then an environment map)",
        gt=0.0,
    )
    max_iterations: int = knob(
        256,
        "Hi-Z traversal iterations per ray (as HZCT's: with 64, 26 % of the rays on atrium at 1080p, alpha 0.1, "
        "ran out and were marched again from their start; with 256, 0.05 %, docs/performance.md)",
        ge=1,
    )
    thick_traversal: bool = knob(
        True, "min-max Hi-Z traversal (rays pass behind surfaces more than `thickness` in front)"
    )
    hiz_climb: str = knob(
        "parent",
        "as HZCTSettings.hiz_climb ('always': FidelityFX's one level up after every crossing)",
        choices=_HIZ_CLIMBS,
    )
    fallback_epsilon: float = knob(
        1e-4,
        "rays moving away by at most this relative 1/z step per pixel take the linear march (as SSCT; 0.03 "
        "measured 0.2238 / 0.2102 against the oracle on atrium / cornell at alpha 0.1, 1e-4 with fallback_retry "
        "'unfinished' 0.2281 / 0.2101 in about half the time)",
        ge=0.0,
    )
    fallback_steps: int = knob(0, "linear-march steps; 0: enough to cross the screen's diagonal", ge=0)
    fallback_first_step: float = knob(1.0, "first linear-march step", gt=0.0, unit="px")
    fallback_growth: float = knob(
        1.05,
        "step multiplier per linear-march step (1.05: log(D) steps across a screen's diagonal D instead of D; "
        "HDR-FLIP against the oracle at alpha 0.1 equal to 1.0's within the estimate's noise, docs/methods.md)",
        ge=1.0,
    )
    fallback_refine_steps: int = knob(30, "binary-search halvings of the linear march", ge=0)
    fallback_retry: str = knob(
        "unfinished",
        "traversal results marched again, as SSCTSettings.fallback_retry ('none', 'rejected', 'unfinished', 'missed')",
        choices=_RETRIES,
    )
    fallback_mode: str = knob(
        "linear",
        "how the fallback traces: 'linear' (the march, growth fallback_growth) or 'hiz' (the closest-depth "
        "traversal, ssct.trace_closest). Linear by default: at alpha 0.1 on atrium at 1080p the traversal took "
        "16.5 s against the march's 2.8 s for its 5.4M glossy rays (grazing rays crawl along their own surface) "
        "and lost 0.01 HDR-FLIP against the oracle (docs/performance.md)",
        choices=_FALLBACK_MODES,
    )
    fallback_iterations: int = knob(256, "iteration budget of the 'hiz' fallback traversal", ge=1)
    mirror_hits: bool = knob(
        True, "also trace glossy pixels' mirror rays for diagnostics['hit_px'] (untimed, not in the estimate)"
    )

    def __post_init__(self):
        check_bounds(
            self,
            "rays_per_pixel",
            "seed",
            "resolve_radius",
            "resolve_samples",
            "roughness_threshold",
            "max_iterations",
            "fallback_epsilon",
            "fallback_steps",
            "fallback_first_step",
            "fallback_growth",
            "fallback_refine_steps",
            *_COMMON,
        )
        for name in ("rays_per_pixel", "seed", "resolve_samples", "max_iterations"):
            if not isinstance(getattr(self, name), int) or isinstance(getattr(self, name), bool):
                raise ValueError(f"{type(self).__name__}.{name} must be an integer, got {getattr(self, name)!r}")
        check_bounds(self, "fallback_iterations")
        check_choices(self, "fallback_retry", "hiz_climb", "fallback_mode", *_CHOICES)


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
        env = resolve(frame, getattr(settings, "fallback", "none"))  # a plugin's settings may lack it
        if not hasattr(settings, "resolution_scale"):  # a plugin's settings without the knob
            out = self.run_fn(frame, settings)
        else:
            from .rescale import run_scaled  # deferred: start-up time: the kernels load with the first run

            out = run_scaled(self.run_fn, frame, settings)
        return out if env is None else fallback_pass(frame, out, env)

    def default_settings(self):
        return self.defaults if self.defaults is not None else self.settings_cls()

    def sweep(self) -> list:
        """Settings for an error-against-time sweep, cheapest first; the default is among them."""
        return self.sweep_fn()


# ---- the published presets ---------------------------------------------------------
# Each value is what the publication does: ssct/presets.py gives the source of every one.
SSLR_PAPER = SSLRSettings(**PAPER_VALUES["sslr"])
HZCT_PAPER = HZCTSettings(**PAPER_VALUES["hzct"])
SSCT_PAPER = SSCTSettings(**PAPER_VALUES["ssct"])
SSSR_PAPER = SSSRSettings(**PAPER_VALUES["sssr"])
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
    from .sssr import run_sssr  # deferred: start-up time: the kernels load with the first run

    return run_sssr(frame, settings)


def _run_sslr(frame, settings):
    from .pipeline import run_sslr  # deferred: start-up time: the kernels load with the first run

    return run_sslr(frame, settings)


def _run_hzct(frame, settings):
    from .pipeline import run_cone_method  # deferred: start-up time: the kernels load with the first run

    return run_cone_method(frame, settings, fallback=False)


def _run_ssct(frame, settings):
    from .pipeline import run_cone_method  # deferred: start-up time: the kernels load with the first run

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
        out[name] = Method(
            name, title, cls, run, lambda sweep=sweep, cls=cls: _fallback_points(sweep(), cls(), probe=True)
        )
        paper = PAPER[name]
        out[name + PAPER_SUFFIX] = Method(
            name + PAPER_SUFFIX,
            title + " (paper)",
            cls,
            run,
            lambda paper=paper: _fallback_points([paper], paper, probe=False),
            defaults=paper,
        )
    return out


def _fallback_points(points: list, default, probe: bool) -> list:
    """`points`, then `default` with ``fallback='none'`` where it may fall back (the screen's own
    share of the answer) and, with `probe`, with ``fallback='probe'``. A comparison runs each only
    on a frame where it does something else than the default and can run (harness.scoring.rounds)."""
    out = list(points)
    if default.fallback != "none":
        out.append(dataclasses.replace(default, fallback="none"))
    if probe:
        out.append(dataclasses.replace(default, fallback="probe"))
    return out


#: Every method by name: the corrected default (``hzct``) and the published preset (``hzct@paper``).
METHODS: dict[str, Method] = _registry()


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise KeyError(f"unknown method {name!r}; known: {', '.join(METHODS)}") from None
