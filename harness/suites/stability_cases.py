"""The stiff and extreme cases of the stability suite (docs/stability.md).

Every case is an analytic Frame: a scene of rectangles from :mod:`harness.frames.synthetic`
ray cast exactly at the pixel centres (so the true mirror hit of every pixel is
known), or, where no geometry is wanted (a sky-only frame), an :class:`ssct.Frame`
built directly. Nothing here needs Mitsuba.

A :class:`StabilityCase` names what it stresses, how to build its Frame, which other case
its output must stay close to (continuity as roughness goes to 0), and which
methods cannot handle it *by design* (a documented limitation, e.g. HZCT fades
out camera-facing rays as in GPU Pro 5). :func:`cases` lists them all.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping

import numpy as np

from harness.frames.synthetic import AnalyticScene, Rect, look_at, roughness_halves
from ssct.frame import Camera, Frame

__all__ = [
    "StabilityCase",
    "Built",
    "cases",
    "case_names",
    "get_case",
    "ROUGHNESS_LEVELS",
    "HZCT_FACING",
    "SSLR_PAPER_STRIDE",
    "EXCUSABLE",
    "SEAM_ALPHAS",
    "SSLR_PAPER_SEAM",
]

#: The safety checks a case may excuse for a method (``StabilityCase.excused``): never finiteness,
#: ranges or determinism, only a documented jump of a published preset.
EXCUSABLE = ("continuity",)

X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)

#: The roughness sweep (GGX alpha) of the roughness cases.
ROUGHNESS_LEVELS = (0.0, 1e-6, 1e-3, 0.5, 1.0)

#: HZCT's documented limitation: camera-facing rays are faded out (GPU Pro 5).
HZCT_FACING = (
    "HZCT fades out camera-facing rays by design (GPU Pro 5: weight saturate(facing_fade * r_z), "
    "0 for rays towards the camera or parallel to the image plane); SSCT's fallback traces them"
)


#: The published SSLR's continuity miss at GGX alpha 1e-6 (what the method does as published, not a defect).
SSLR_PAPER_STRIDE = (
    "the published SSLR's stride is lerp(0.001, 0.1, alpha) uv: at alpha 1e-6 the samples move by 1e-4 "
    "of a step and a midpoint hit near (15, 27) can land in the neighbouring texel, a continuity jump "
    "of the method as published (docs/methods.md); the corrected sslr has none"
)

#: No screen-space tracer resolves a hit inside the ray's own pixel (it holds the origin's depth).
INSIDE_OWN_PIXEL = (
    "the only mirror hit lies inside the origin's own pixel, which holds the origin's own depth: "
    "no screen-space tracer can resolve it"
)


#: The roughness seam case's two GGX alphas (left half, right half of its mirror floor).
SEAM_ALPHAS = (0.05, 0.3)

#: The published SSLR reads across a roughness seam by design.
SSLR_PAPER_SEAM = (
    "the published SSLR's trace stride depends on each pixel's alpha (lerp(0.001, 0.1, alpha) uv) and "
    "its composite reads the blurred trace buffer at lod 2 mips alpha 5 min(d_uv, 1), up to the top of "
    "the chain: a rough pixel's result takes in the other half's traces from anywhere in its blur "
    "(Hermanns' published composite); the corrected sslr's trace does not depend on alpha"
)


@dataclasses.dataclass(frozen=True)
class Built:
    """A built case: its Frame and, when it is an analytic scene, the scene (for mirror hits);
    ``seam``: (the uniform Frame of the left half's roughness, that of the right half's, the seam
    column) for a frame of two roughness halves (the ``seam`` check)."""

    frame: Frame
    scene: AnalyticScene | None = None
    seam: tuple | None = None

    @functools.cached_property
    def mirror_hits(self):
        """``scene.mirror_hits(frame)`` (hit_px, visible, hit_z), computed once; None without a scene."""
        return None if self.scene is None else self.scene.mirror_hits(self.frame)


@dataclasses.dataclass(frozen=True)
class StabilityCase:
    """One stiff case of the stability suite, as defined (not yet built or run): what
    :func:`harness.suites.stability.run_suite` runs every method on. Not to be confused with
    :class:`harness.scoring.compare.ScoredCase` (a scored scene of a comparison).

    name : short identifier (used on the CLI, in stability.json and in test ids)
    title : one line: what the case stresses
    build : () -> Built
    continuity_with : name of the case this one's output must stay close to
        (the same scene at roughness 0, for the roughness -> 0 continuity check)
    limitations : method name (or "*": every method) -> note, for methods that cannot
        handle the case by design
    excused : method name -> the safety checks its limitation covers: a documented behaviour of a
        published preset, not a defect (only "continuity"); the check's result is kept and shown
        with the limitation's reason, and the case does not fail on it
    accuracy : overrides of the accuracy thresholds ("found", "exact"; harness.suites.stability)
    big : an expensive case (large resolution); the quick suite leaves it out
    """

    name: str
    title: str
    build: Callable[[], Built]
    continuity_with: str | None = None
    limitations: Mapping[str, str] = dataclasses.field(default_factory=dict)
    excused: Mapping[str, tuple] = dataclasses.field(default_factory=dict)
    accuracy: Mapping[str, float] = dataclasses.field(default_factory=dict)
    big: bool = False


# -- colour patterns (world space points (N, 3) -> radiance (N, 3)) ---------------------------------


def _bands(p: np.ndarray) -> np.ndarray:
    """Smooth colour bands whose colour tells the position (red with x, green with y, blue with z)."""
    return np.stack(
        [0.5 + 0.4 * np.sin(2.0 * p[:, 0]), 0.5 + 0.4 * np.cos(1.5 * p[:, 1]), 0.5 + 0.4 * np.sin(0.7 * p[:, 2] + 1.0)],
        axis=1,
    )


def _checker(p: np.ndarray, scale: float = 2.0) -> np.ndarray:
    c = ((np.floor(p[:, 0] * scale) + np.floor(p[:, 2] * scale)) % 2)[:, None]
    return 0.1 + 0.5 * c * np.ones((1, 3))


def _sky_gradient(dirs: np.ndarray) -> np.ndarray:
    """A sky colour by elevation of the view direction (dirs (..., 3), world space, y up)."""
    d = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    t = np.clip(d[..., 1], -1.0, 1.0)[..., None]
    return (np.array([0.6, 0.7, 0.9]) * (0.5 + 0.5 * t) + 0.1).astype(np.float32)


def _with_sky(built: Built) -> Built:
    """Paint the sky pixels of an analytic frame with a gradient (they show the sky, not black)."""
    f, scene = built.frame, built.scene
    sky = f.sky
    if not sky.any():
        return built
    dirs = f.camera.pixel_view_dirs() @ np.linalg.inv(f.camera.world_to_view)[:3, :3].T
    color = np.where(sky[..., None], _sky_gradient(dirs), f.color)
    return Built(f.replace(color=color), scene)


def _analytic(scene: AnalyticScene, sky: bool = False) -> Built:
    built = Built(scene.frame(), scene)
    return _with_sky(built) if sky else built


# -- scenes ------------------------------------------------------------------------------------------


def _floor_wall(
    width: int,
    height: int,
    roughness: float = 0.0,
    *,
    eye=(0.0, 1.0, 0.0),
    target=(0.0, 0.6, 4.0),
    fov_x: float = 60.0,
    wall_z: float = 6.0,
    near: float = 0.1,
    far: float = 100.0,
    extra: tuple = (),
) -> AnalyticScene:
    """The suite's own floor-and-wall scene (pinned here, so that the cases never change
    under it): a mirror checker floor (y = 0, z in [0, wall_z]) in front of a wall of
    colour bands (z = wall_z); floor rays reflect upwards and away onto the wall."""
    cam = Camera(width, height, fov_x, near, far, look_at(eye, target))
    return AnalyticScene(
        cam,
        (
            Rect((0, 0, wall_z / 2), X, Z, (50, wall_z / 2), color=_checker, reflective=True, roughness=roughness),
            Rect((0, 25, wall_z), X, Y, (50, 25), color=_bands),
        )
        + tuple(extra),
    )


def _roughness_case(r: float, width=48, height=32) -> Callable[[], Built]:
    return lambda: _analytic(_floor_wall(width, height, roughness=r))


def _roughness_seam(width=64, height=40) -> Built:
    """The floor-and-wall scene with GGX alpha SEAM_ALPHAS[0] on the left half of the floor and
    SEAM_ALPHAS[1] on the right half, beside the two uniform frames."""
    scenes = [_floor_wall(width, height, roughness=a) for a in SEAM_ALPHAS]
    left, right = (s.frame() for s in scenes)
    return Built(roughness_halves(left, *SEAM_ALPHAS), scenes[0], (left, right, width // 2))


def _grazing(width=64, height=32, roughness=0.0) -> Built:
    """The camera 1 degree above a mirror floor, looking down by 1 degree: floor rays
    leave at grazing angles towards a patterned wall far away."""
    eye = np.array([0.0, 0.05, 0.0])
    a = math.radians(1.0)
    cam = Camera(width, height, 60.0, 0.01, 1000.0, look_at(eye, eye + [0.0, -math.sin(a), math.cos(a)]))
    return _analytic(
        AnalyticScene(
            cam,
            (
                Rect((0, 0, 20), X, Z, (100, 20), color=_checker, reflective=True, roughness=roughness),
                Rect((0, 20, 40), X, Y, (100, 20), color=_bands),
            ),
        ),
        sky=True,
    )


def _mirror_facing_camera(width=48, height=36, roughness=0.0) -> Built:
    """A vertical mirror facing the camera, above a checker floor. Its reflected rays
    point back towards the camera (view-space r_z < 0) and land on the floor and a
    pole in front of the mirror, which are on screen."""
    cam = Camera(width, height, 70.0, 0.05, 100.0, look_at((0.0, 2.0, 0.0), (0.0, 0.4, 5.0)))
    return _analytic(
        AnalyticScene(
            cam,
            (
                Rect((0, 1.6, 5.0), X, Y, (3.0, 1.5), color=(0.05, 0.05, 0.05), reflective=True, roughness=roughness),
                Rect((0, 0, 4.0), X, Z, (8.0, 6.0), color=_checker),
                Rect((0.6, 0.8, 3.0), X, Y, (0.15, 0.8), color=(0.9, 0.3, 0.1)),
                Rect((0, 5, 10.0), X, Y, (20.0, 5.0), color=_bands),
            ),
        )
    )


def _parallel_to_image_plane(width=33, height=25, roughness=0.0) -> Built:
    """A mirror at 45 degrees about the vertical axis in front of the camera: the centre
    column's reflected rays run exactly parallel to the image plane (view-space
    r_z = 0, screen-space depth step 0) and hit a patterned wall on the left."""
    u = np.array([1.0, 0.0, -1.0]) / math.sqrt(2.0)  # in the mirror, horizontal
    cam = Camera(width, height, 90.0, 0.05, 100.0, np.eye(4))
    return _analytic(
        AnalyticScene(
            cam,
            (
                Rect(
                    (0, 0, 5.0), tuple(u), Y, (2.5, 3.0), color=(0.05, 0.05, 0.05), reflective=True, roughness=roughness
                ),
                Rect((-3.0, 0, 4.0), Z, Y, (4.0, 4.0), color=_bands),
                Rect((0, 0, 12.0), X, Y, (30.0, 30.0), color=(0.2, 0.25, 0.3)),
            ),
        )
    )


def _zero_length_rays(width=33, height=33, roughness=0.0) -> Built:
    """A mirror perpendicular to the view axis, centred in the image (odd resolution,
    so one pixel centre lies exactly on the axis): that pixel's reflected ray points
    straight back at the camera, its screen-space ray has zero length, and its
    neighbours' are sub-pixel. Around the mirror: sky."""
    cam = Camera(width, height, 50.0, 0.05, 100.0, np.eye(4))
    return _analytic(
        AnalyticScene(
            cam,
            (
                Rect((0, 0, 4.0), X, Y, (1.0, 1.0), color=(0.1, 0.1, 0.1), reflective=True, roughness=roughness),
                Rect((2.5, -1.5, 6.0), X, Y, (0.5, 0.5), color=(0.8, 0.4, 0.2)),
            ),
        ),
        sky=True,
    )


def _near_plane(width=32, height=24, roughness=0.0) -> Built:
    """A small mirror 3*near in front of the camera, tilted 30 degrees back: its reflected rays
    run up and back, cross the near plane within a few near-distances and hit a ceiling
    behind it (not on screen). Floor and ceiling fill the rest of the view."""
    near = 0.01
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    cam = Camera(width, height, 70.0, near, 100.0, np.eye(4))
    return _analytic(
        AnalyticScene(
            cam,
            (
                Rect(
                    (0, 0, 3 * near),
                    X,
                    (0.0, c, s),
                    (1.2 * near, 1.2 * near),
                    color=(0.05, 0.05, 0.05),
                    reflective=True,
                    roughness=roughness,
                ),
                Rect((0, 0.05, 0), X, Z, (10.0, 10.0), color=_bands),
                Rect((0, -0.05, 0), X, Z, (10.0, 10.0), color=_checker_scaled(20.0)),
            ),
        )
    )


def _sky_only(width=24, height=16) -> Built:
    """Nothing but sky: every depth +inf, nothing reflective."""
    cam = Camera(width, height, 60.0, 0.1, 100.0, look_at((0, 1, 0), (0, 1.5, 5)))
    dirs = cam.pixel_view_dirs() @ np.linalg.inv(cam.world_to_view)[:3, :3].T
    H, W = height, width
    return Built(
        Frame(
            cam,
            _sky_gradient(dirs),
            np.full((H, W), np.inf, np.float32),
            np.zeros((H, W, 3)),
            np.zeros((H, W)),
            np.zeros((H, W, 3)),
            np.zeros((H, W), bool),
        )
    )


def _hits_on_sky(width=48, height=32, roughness=0.0) -> Built:
    """A mirror floor under an open sky, two poles on it: most reflected rays leave
    towards the sky (depth +inf, which is no surface to hit), a few hit the poles."""
    cam = Camera(width, height, 60.0, 0.05, 100.0, look_at((0, 1.0, 0), (0, 0.7, 5)))
    return _analytic(
        AnalyticScene(
            cam,
            (
                Rect((0, 0, 0), X, Z, (np.inf, np.inf), color=(0.02, 0.02, 0.02), reflective=True, roughness=roughness),
                Rect((-0.8, 1.0, 4.0), X, Y, (0.2, 1.0), color=(0.9, 0.2, 0.2)),
                Rect((1.2, 1.5, 7.0), X, Y, (0.3, 1.5), color=(0.2, 0.9, 0.3)),
            ),
        ),
        sky=True,
    )


def _depth_range(near: float, far: float, width=48, height=32, roughness=0.0) -> Built:
    """A huge depth range: the camera 10*near above a mirror floor, a thin post
    right in front of it (depth 5*near), a patterned wall at half the far plane."""
    h = 10.0 * near
    wall_z = 0.5 * far
    a = math.radians(2.0)
    eye = np.array([0.0, h, 0.0])
    cam = Camera(width, height, 60.0, near, far, look_at(eye, eye + [0.0, -math.sin(a), math.cos(a)]))
    return _analytic(
        AnalyticScene(
            cam,
            (
                Rect(
                    (0, 0, wall_z / 2),
                    X,
                    Z,
                    (far, wall_z / 2),
                    color=_checker_scaled(8.0 / far),
                    reflective=True,
                    roughness=roughness,
                ),
                Rect((0, wall_z, wall_z), X, Y, (far, wall_z), color=_bands_scaled(20.0 / far)),
                Rect((1.5 * near, h * 0.8, 5.0 * near), X, Y, (0.5 * near, h * 0.8), color=(0.9, 0.8, 0.1)),
            ),
        ),
        sky=True,
    )


def _checker_scaled(s: float):
    return lambda p: _checker(p, s)


def _bands_scaled(s: float):
    return lambda p: _bands(p * s)


def _hdr_sun(width=48, height=32, roughness=0.0) -> Built:
    """A small sun (radiance 1e6) on the wall behind a mirror floor."""
    sun = Rect((0.3, 1.0, 5.95), X, Y, (0.12, 0.12), color=(1e6, 1e6, 1e6))
    return _analytic(_floor_wall(width, height, roughness, extra=(sun,)))


def _thin_poles(width=64, height=40, roughness=0.0) -> Built:
    """Poles a fraction of a pixel to two pixels wide on a mirror floor: the depth
    buffer catches some and misses others; rays pass just behind them."""
    f = 0.5 * width / math.tan(math.radians(60.0) / 2.0)
    poles = []
    for k, px_width in enumerate((0.3, 0.6, 1.0, 1.5, 2.0)):
        z = 3.0 + 0.4 * k
        x = -1.2 + 0.6 * k
        poles.append(
            Rect((x, 0.6, z), X, Y, (0.5 * px_width * z / f, 0.6), color=(0.9, 0.9 - 0.15 * k, 0.2 + 0.15 * k))
        )
    return _analytic(_floor_wall(width, height, roughness, extra=tuple(poles)))


def _resolution(width: int, height: int, down_deg: float = 20.0) -> Callable[[], Built]:
    def build() -> Built:
        # Looking down 20 degrees: the centre pixel (all of a 1x1 or Nx1 frame) sees the mirror floor.
        return _analytic(_floor_wall(width, height, target=(0.0, 1.0 - math.tan(math.radians(down_deg)), 1.0)))

    return build


def _fmt(r: float) -> str:
    return "0" if r == 0 else (f"{r:g}" if r >= 1e-3 or r == 1 else f"{r:.0e}".replace("e-0", "e-"))


def _geometry_cases() -> list[StabilityCase]:
    """The cases of geometry and range: grazing views, camera-facing and image-plane-parallel rays,
    zero-length rays, the near plane, sky, huge depth ranges, HDR, tiny and odd sizes, thin poles."""
    return [
        StabilityCase("grazing_1deg", "camera 1 degree above a mirror floor, looking down by 1 degree", _grazing),
        StabilityCase(
            "mirror_facing_camera",
            "a mirror facing the camera: reflected rays point back towards it",
            _mirror_facing_camera,
            limitations={"hzct": HZCT_FACING},
        ),
        StabilityCase(
            "mirror_facing_camera_r1e-6",
            "the mirror facing the camera at GGX alpha 1e-6",
            lambda: _mirror_facing_camera(roughness=1e-6),
            continuity_with="mirror_facing_camera",
            limitations={"hzct": HZCT_FACING, "sslr@paper": SSLR_PAPER_STRIDE},
            excused={"sslr@paper": ("continuity",)},
        ),
        StabilityCase(
            "parallel_to_image_plane",
            "reflected rays parallel to the image plane (screen-space depth step 0)",
            _parallel_to_image_plane,
            limitations={"hzct": HZCT_FACING},
        ),
        StabilityCase(
            "zero_length_rays",
            "a mirror perpendicular to the view axis: zero-length screen-space rays",
            _zero_length_rays,
        ),
        StabilityCase(
            "near_plane_crossing",
            "a mirror at 3*near tilted back: reflected rays cross the near plane",
            _near_plane,
            limitations={"hzct": HZCT_FACING},
        ),
        StabilityCase("sky_only", "nothing but sky: every depth +inf, nothing reflective", _sky_only),
        StabilityCase(
            "hits_on_sky", "mirror floor under an open sky: most rays head for the sky (depth +inf)", _hits_on_sky
        ),
        StabilityCase(
            "depth_near1e-3_far1e5",
            "near 1e-3, far 1e5: a post at 5e-3, a wall at 5e4",
            lambda: _depth_range(1e-3, 1e5),
        ),
        StabilityCase(
            "depth_near1e-4_far1e6",
            "near 1e-4, far 1e6: a post at 5e-4, a wall at 5e5",
            lambda: _depth_range(1e-4, 1e6),
        ),
        StabilityCase("hdr_sun", "a small sun of radiance 1e6 reflected in a mirror floor", _hdr_sun),
        StabilityCase(
            "hdr_sun_glossy",
            "the small sun of radiance 1e6 on a glossy floor (alpha 0.3)",
            lambda: _hdr_sun(roughness=0.3),
        ),
        StabilityCase("res_1x1", "a single pixel (reflective)", _resolution(1, 1), limitations={"*": INSIDE_OWN_PIXEL}),
        StabilityCase("res_1x64", "one column of 64 pixels", _resolution(1, 64)),
        StabilityCase("res_64x1", "one row of 64 pixels", _resolution(64, 1)),
        StabilityCase("res_3x5", "3x5 pixels (odd sizes: the Hi-Z must cover every texel)", _resolution(3, 5)),
        StabilityCase("thin_poles", "poles 0.3 to 2 pixels wide standing on a mirror floor", _thin_poles),
        StabilityCase(
            "roughness_seam",
            f"a floor of two roughness halves, GGX alpha {SEAM_ALPHAS[0]:g} | {SEAM_ALPHAS[1]:g}, "
            "against the uniform floors",
            _roughness_seam,
            limitations={"sslr@paper": SSLR_PAPER_SEAM},
        ),
    ]


def cases(big: bool = True) -> list[StabilityCase]:
    """All cases, in run order (a continuity case after the case it is compared to).
    ``big=False`` leaves out the expensive ones (the 1921x1081 frame)."""
    out: list[StabilityCase] = []
    for r in ROUGHNESS_LEVELS:
        out.append(
            StabilityCase(
                f"roughness_{_fmt(r)}",
                f"mirror floor and patterned wall, GGX alpha {r:g}",
                _roughness_case(r),
                continuity_with="roughness_0" if r == 1e-6 else None,
            )
        )
    out += _geometry_cases()
    if big:
        out.append(
            StabilityCase(
                "res_1921x1081",
                "1921x1081 (odd, just above full HD), mirror floor",
                _resolution(1921, 1081, down_deg=5.7),
                big=True,
            )
        )
    return out


def case_names(big: bool = True) -> list[str]:
    return [c.name for c in cases(big)]


def get_case(name: str) -> StabilityCase:
    for c in cases(big=True):
        if c.name == name:
            return c
    raise KeyError(f"unknown stability case {name!r}; known: {', '.join(case_names())}")
