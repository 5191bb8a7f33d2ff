"""The three methods behind one interface: ``method(frame, settings) -> Reflection``.

``METHODS`` maps a name to a :class:`Method`; each has a settings dataclass
with the paper's defaults and a ``sweep()`` of its quality knobs for the
error-against-time plots.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

from .frame import Frame, Reflection

__all__ = ["Method", "METHODS", "SSLRSettings", "HZCTSettings", "SSCTSettings", "get_method"]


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


@dataclasses.dataclass(frozen=True)
class SSLRSettings:
    """SSLR (Killzone-style): linear march + binary refinement, glossy by a
    blurred, mask-premultiplied trace buffer."""
    max_steps: int = 96           #: linear march steps per ray
    stride_px: float = 2.0        #: screen-space step length, pixels
    refine_steps: int = 8         #: binary-search halvings after the first crossing
    thickness: float = 0.02       #: a hit must lie within this fraction of the depth behind the surface
    border_fade: float = 0.05     #: fraction of the screen over which hits fade at the border
    resolution_scale: float = 1.0  #: trace at 1, 1/2 or 1/4 of the frame's resolution (ssct.rescale)

    def __post_init__(self):
        _check(self, max_steps=(1, None, True), stride_px=(0.0, None, False), refine_steps=(0, None, True), **_COMMON)


@dataclasses.dataclass(frozen=True)
class HZCTSettings:
    """HZCT (GPU Pro 5): Hi-Z traversal + cone tracing; camera-facing rays faded."""
    max_iterations: int = 64      #: Hi-Z traversal iterations per ray (book: 64)
    thick_traversal: bool = True  #: rays pass behind surfaces more than `thickness` in front of them (published fix); False: the book's infinitely thick depth buffer
    cone_steps: int = 7           #: circles along the cone (book: 7)
    visibility: bool = True       #: weight cone circles by pre-integrated visibility (book); False: by geometry coverage only
    thickness: float = 0.02       #: hit validation: fraction of the depth behind the surface
    border_fade: float = 0.05     #: fraction of the screen over which hits fade at the border
    facing_fade: float = 10.0     #: camera-facing rays: weight saturate(facing_fade * r_z)
    resolution_scale: float = 1.0  #: trace at 1, 1/2 or 1/4 of the frame's resolution (ssct.rescale)

    def __post_init__(self):
        _check(self, max_iterations=(1, None, True), cone_steps=(1, None, True), facing_fade=(0.0, None, False),
               **_COMMON)


@dataclasses.dataclass(frozen=True)
class SSCTSettings(HZCTSettings):
    """SSCT (Hermanns): HZCT plus a linear-march fallback for rays whose
    screen-space depth step is <= fallback_epsilon.

    The step is measured as the relative change of inverse depth per pixel,
    ``-dq / q0`` (scale-free). Hermanns compares the post-projective depth step
    over a view-space step of length `near` with 1e-5, which depends on the
    near and far planes. Both send every camera-facing and parallel ray to the
    fallback; they differ only for rays moving away very slowly (here: by less
    than fallback_epsilon of their depth per pixel). SSCT keeps camera-facing
    rays, so the inherited ``facing_fade`` has no effect here (as in Hermanns'
    code, where the fallback drops the mirror fade)."""
    fallback_epsilon: float = 1e-5    #: relative inverse-depth step per pixel (-dq/q0) at or below which a ray takes the fallback
    fallback_steps: int = 100         #: linear-march steps of the fallback (from 1 px)
    fallback_growth: float = 1.5      #: step multiplier per fallback step (Hermanns: 1.5; 1 = constant 1 px steps)
    fallback_refine_steps: int = 30   #: binary-search halvings of the fallback

    def __post_init__(self):
        super().__post_init__()
        _check(self, fallback_epsilon=(0.0, None, True), fallback_steps=(1, None, True),
               fallback_growth=(1.0, None, True), fallback_refine_steps=(0, None, True))


@dataclasses.dataclass(frozen=True)
class Method:
    name: str
    title: str
    settings_cls: type
    run_fn: Callable[[Frame, object], Reflection]
    sweep_fn: Callable[[], list]

    def __call__(self, frame: Frame, settings=None) -> Reflection:
        if settings is None:
            settings = self.settings_cls()
        if not isinstance(settings, self.settings_cls) or type(settings) is not self.settings_cls:
            raise TypeError(f"{self.name} takes {self.settings_cls.__name__}, got {type(settings).__name__}")
        from .rescale import run_scaled
        return run_scaled(self.run_fn, frame, settings)

    def default_settings(self):
        return self.settings_cls()

    def sweep(self) -> list:
        """Settings for an error-against-time sweep, cheapest first; the default is among them."""
        return self.sweep_fn()


def _sslr_sweep():
    return [SSLRSettings(resolution_scale=0.5)] + [
        SSLRSettings(max_steps=s, stride_px=st) for s, st in
        ((24, 4.0), (48, 3.0), (96, 2.0), (192, 1.5), (384, 1.0))]


def _hzct_sweep():
    return [HZCTSettings(resolution_scale=0.5), HZCTSettings(thick_traversal=False), HZCTSettings(visibility=False)] + [
        HZCTSettings(max_iterations=i, cone_steps=c) for i, c in
        ((16, 3), (32, 5), (64, 7), (128, 9))]


def _ssct_sweep():
    return [SSCTSettings(resolution_scale=0.5), SSCTSettings(thick_traversal=False), SSCTSettings(visibility=False),
            SSCTSettings(fallback_growth=1.2)] + [
        SSCTSettings(max_iterations=i, cone_steps=c, fallback_steps=f) for i, c, f in
        ((16, 3, 25), (32, 5, 50), (64, 7, 100), (128, 9, 200))]


def _run_sslr(frame, settings):
    from .pipeline import run_sslr
    return run_sslr(frame, settings)


def _run_hzct(frame, settings):
    from .pipeline import run_cone_method
    return run_cone_method(frame, settings, fallback=False)


def _run_ssct(frame, settings):
    from .pipeline import run_cone_method
    return run_cone_method(frame, settings, fallback=True)


METHODS: dict[str, Method] = {
    "sslr": Method("sslr", "SSLR", SSLRSettings, _run_sslr, _sslr_sweep),
    "hzct": Method("hzct", "HZCT", HZCTSettings, _run_hzct, _hzct_sweep),
    "ssct": Method("ssct", "SSCT", SSCTSettings, _run_ssct, _ssct_sweep),
}


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise KeyError(f"unknown method {name!r}; known: {', '.join(METHODS)}") from None
