"""Frames out to any engine, and its reflections back in: ``export`` and ``compare --external``.

Export (:func:`export_files`): one folder per case, ``<scene>_r<roughness>/`` (:func:`case_dirname`):

=====================  ===========  =================================================================
file                   channels     content
=====================  ===========  =================================================================
color.exr              R, G, B      the colour buffer (emission + direct light), linear, float32
depth.exr              Z            view-space z (> 0, along +z forward), +inf on sky
normal.exr             R, G, B      unit view-space normal (x, y, z); 0 on sky
roughness.exr          Y            GGX alpha in [0, 1]
specular_albedo.exr    R, G, B      E(x), the glossy lobe's directional albedo
reflective.exr         Y            1 where the pixel has a glossy lobe (scored), else 0
camera.json                         size, fov, near, far, world-to-view, OpenGL and Direct3D
                                    projections, the pixel-centre rule (:func:`camera_json`)
README.txt                          the same conventions in words
=====================  ===========  =================================================================

Every EXR is float32, scanline, row 0 at the top, written by :mod:`harness.io.exr` (Mitsuba's Bitmap).

Import (:func:`load_external`): ``DIR/<case>/radiance.exr`` (R, G, B: incident radiance over the
lobe, 0 where nothing was found; scored as ``specular_albedo * radiance`` like every method),
optional ``coverage.exr`` (one channel in [0, 1]; without it, 1 where radiance > 0) and optional
``timings.json`` (``{"total_ms": 1.9, "passes_ms": {"trace": 1.2, "resolve": 0.7}}``, the passes
optional and summing to the total). Every file of every case is read and checked before anything
renders: a missing case, a wrong size or channel count, channels that are not float (UINT), a
NaN, Inf or negative pixel, an unreadable, truncated or oversized file (only regular files are
read: :mod:`harness.io.bounded`), malformed timings (a time that is negative or not finite,
nesting or integers past the bounds) raise HarnessError naming the file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.io.bounded import LIMITS, read_json
from harness.io.digest import frame_digest
from harness.io.exr import exr_bytes, read_exr, rgb
from harness.io.labels import SCENE_ROUGHNESS, roughness_alpha, roughness_label

__all__ = [
    "EXPORT_FORMAT",
    "case_dirname",
    "camera_json",
    "export_files",
    "ExternalSettings",
    "ExternalMethod",
    "load_external",
    "parse_external",
]

EXPORT_FORMAT = "ssct-harness-export-1"


def case_dirname(scene: str, roughness) -> str:
    """``cylinder_r0.1`` (``materials_rscene`` for the scene's own materials): the folder of one case
    in an export and in an external method's results."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", str(scene)) or "scene"
    return f"{name}_r{roughness_label(roughness)}"


def _case_roughness(roughness) -> float | str:
    """A case's roughness as camera.json and the case keys hold it: the float alpha or ``"scene"``."""
    a = roughness_alpha(roughness)
    return SCENE_ROUGHNESS if a is None else a


# -- export -------------------------------------------------------------------------------------------

_GL_FLIP = np.diag([1.0, 1.0, -1.0, 1.0])

PIXEL_CENTRES = (
    "Pixel (row i, column j), row 0 at the top, has its centre at (x, y) = (j + 0.5, i + 0.5) "
    "in pixels from the image's top-left corner. A view-space point (X, Y, Z) (+x right, +y up, "
    "+z forward) projects to x = W/2 + f X/Z, y = H/2 - f Y/Z with f = focal_px = (W/2) / tan(fov/2). "
    "From either projection: x = (x_ndc + 1) W/2, y = (1 - y_ndc) H/2."
)


def camera_json(camera, *, scene: str = "", roughness: float | None = None, frame_digest: str | None = None) -> dict:
    """camera.json of an export: every matrix row-major (a list of rows) for column vectors, p' = M p."""
    W, H, n, f = camera.width, camera.height, camera.near, camera.far
    fx = camera.focal_px
    sx, sy = 2.0 * fx / W, 2.0 * fx / H  # square pixels: the same focal length on both axes
    w2v = np.asarray(camera.world_to_view, np.float64)
    gl = np.array([[sx, 0, 0, 0], [0, sy, 0, 0], [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)], [0, 0, -1, 0]])
    d3d = np.array([[sx, 0, 0, 0], [0, sy, 0, 0], [0, 0, f / (f - n), -n * f / (f - n)], [0, 0, 1, 0]])
    return {
        "format": EXPORT_FORMAT,
        "scene": scene,
        "roughness": roughness,
        "width": W,
        "height": H,
        "fov": camera.fov_x,
        "fov_axis": "x",
        "fov_y": math.degrees(2 * math.atan(0.5 * H / fx)),
        "focal_px": fx,
        "near": n,
        "far": f,
        "world_to_view": w2v.tolist(),
        "view_space": "+x right, +y up, +z forward (left-handed, as Direct3D's view space); depth.exr holds z",
        "matrices": "row-major lists of rows, for column vectors: p' = M p (HLSL mul(M, p) with row_major "
        "matrices; GLSL mat4 is column-major: upload with transpose = GL_TRUE)",
        "pixel_centers": PIXEL_CENTRES,
        "opengl": {
            "world_to_view": (_GL_FLIP @ w2v).tolist(),
            "projection": gl.tolist(),
            "conventions": "right-handed eye space looking down -z (the world_to_view above with z negated); "
            "clip = projection @ eye; z_ndc in [-1, 1] (near -> -1, far -> 1), window depth "
            "(z_ndc + 1) / 2; gl_FragCoord.xy = (x, H - y): OpenGL's rows count from the bottom, "
            "so flip images read from a GL framebuffer to put row 0 at the top",
        },
        "direct3d": {
            "world_to_view": w2v.tolist(),
            "projection": d3d.tolist(),
            "conventions": "left-handed view space looking down +z; clip = projection @ view; z_ndc in [0, 1] "
            "(near -> 0, far -> 1) = far/(far-near) (1 - near/z); SV_Position.xy = (x, y), "
            "row 0 at the top",
        },
        "files": {
            "color.exr": "R, G, B: colour buffer (emission + direct light), linear radiance",
            "depth.exr": "Z: view-space z, +inf on sky",
            "normal.exr": "R, G, B = view-space normal x, y, z (unit, facing the camera; 0 on sky)",
            "roughness.exr": "Y: GGX alpha",
            "specular_albedo.exr": "R, G, B: E(x), the glossy lobe's directional albedo",
            "reflective.exr": "Y: 1 on scored (glossy) pixels, 0 elsewhere",
        },
        "results": {
            "radiance.exr": "R, G, B, width x height: incident radiance averaged over the lobe, 0 where "
            "nothing was found (not multiplied by specular_albedo; the harness does that)",
            "coverage.exr": "optional, one channel in [0, 1]: the share of the lobe found",
            "timings.json": 'optional: {"total_ms": 1.9, "passes_ms": {"trace": 1.2, "resolve": 0.7}}',
        },
        "frame_digest": frame_digest,
    }


README = """\
ssct-harness export: one frame of {scene} (roughness {roughness}: {roughness_meaning}), {W}x{H} pixels

The G-buffer a screen-space reflection method reads. Trace it in your engine or program, write
radiance.exr (and, optionally, coverage.exr and timings.json) into a folder of the same name
(DIR/{case}/), and score it beside the built-in methods:

    ssct-harness compare --scenes {scene} --resolution {W}x{H} --roughness {roughness} --external NAME=DIR

Images: OpenEXR, float32, scanline, {W} columns by {H} rows, row 0 at the TOP of the image.
Pixel (row i, column j) has its centre at (j + 0.5, i + 0.5) pixels from the top-left corner.

View space: x to the right, y up, z forward (away from the camera), so the camera looks along +z
(a left-handed frame, as Direct3D's view space; OpenGL's eye space is the same with z negated).
A view-space point (X, Y, Z) lands at pixel coordinates

    x = W/2 + f X / Z,   y = H/2 - f Y / Z,   f = (W/2) / tan(fov/2) = {f:.6g} pixels,

where fov = {fov:.6g} degrees is the HORIZONTAL field of view; pixels are square. camera.json
holds the same camera as matrices: world_to_view, and for OpenGL and for Direct3D a view matrix
and a projection matrix (row-major lists of rows, for column vectors p' = M p), with
x = (x_ndc + 1) W/2 and y = (1 - y_ndc) H/2 in both. Near {near:.6g}, far {far:.6g} (view z).

Files:
  color.exr            R, G, B   the colour buffer your method reflects (emission + direct light)
  depth.exr            Z         view-space z (> 0), +inf where the pixel sees the sky
  normal.exr           R, G, B   the view-space unit normal (x, y, z), facing the camera; 0 on sky
  roughness.exr        Y         GGX alpha per pixel (0 = mirror), the texture values for a textured alpha
  specular_albedo.exr  R, G, B   E(x): the glossy lobe's directional albedo
  reflective.exr       Y         1 on the pixels that are scored (glossy surfaces), 0 elsewhere

What to write back (in DIR/{case}/):
  radiance.exr   R, G, B, {W}x{H}: the incident radiance averaged over the reflection lobe as your
                 method finds it on screen, 0 where it finds nothing. Do not multiply by
                 specular_albedo: the harness scores specular_albedo * radiance on reflective pixels.
                 Every pixel must be finite and >= 0.
  coverage.exr   optional, one channel in [0, 1]: how much of the lobe was found (default: 1 where
                 radiance > 0, else 0).
  timings.json   optional: {{"total_ms": 1.9, "passes_ms": {{"trace": 1.2, "resolve": 0.7}}}}, the time
                 of one frame (passes optional; they must add up to the total).
"""


def export_files(frame, *, scene: str, roughness) -> dict[str, bytes]:
    """The files of one case, {"<case>/<file>": bytes}."""
    case = case_dirname(scene, roughness)
    cam = frame.camera
    geo = np.isfinite(frame.depth)
    normal = np.where(geo[..., None], frame.normal, 0).astype(np.float32)
    doc = camera_json(cam, scene=scene, roughness=_case_roughness(roughness), frame_digest=frame_digest(frame))
    files = {
        "color.exr": exr_bytes(rgb(frame.color)),
        "depth.exr": exr_bytes({"Z": frame.depth}),
        "normal.exr": exr_bytes(rgb(normal)),
        "roughness.exr": exr_bytes({"Y": frame.roughness}),
        "specular_albedo.exr": exr_bytes(rgb(frame.specular_albedo)),
        "reflective.exr": exr_bytes({"Y": frame.reflective.astype(np.float32)}),
        "camera.json": (json.dumps(doc, indent=1) + "\n").encode(),
        "README.txt": README.format(
            scene=scene,
            roughness=roughness_label(roughness),
            roughness_meaning="every material as the scene has it"
            if roughness_alpha(roughness) is None
            else "the GGX alpha of every glossy surface",
            W=cam.width,
            H=cam.height,
            case=case,
            f=cam.focal_px,
            fov=cam.fov_x,
            near=cam.near,
            far=cam.far,
        ).encode(),
    }
    return {f"{case}/{k}": v for k, v in files.items()}


# -- import -------------------------------------------------------------------------------------------

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.@+-]*$")


def parse_external(items, taken) -> list[tuple[str, Path]]:
    """``--external NAME=DIR`` values -> [(name, folder)]; names unique and not among ``taken``."""
    out, seen = [], set()
    for text in items:
        name, sep, folder = str(text).partition("=")
        name, folder = name.strip(), folder.strip()
        if not sep or not name or not folder:
            raise HarnessError(f"--external {text!r}: expected NAME=DIR, e.g. --external myssr=results/myssr")
        if not _NAME.match(name):
            raise HarnessError(f"--external {text!r}: the name {name!r} may hold letters, digits and _ . @ + - only")
        if name in seen:
            raise HarnessError(f"--external {name!r} is given twice: give each name once")
        if name in taken:
            raise HarnessError(f"--external {name!r} is also a method of --methods: give it another name")
        p = Path(folder)
        if not p.is_dir():
            raise HarnessError(f"--external {name}={folder}: {folder!r} is not a folder")
        seen.add(name)
        out.append((name, p))
    return out


@dataclasses.dataclass(frozen=True)
class ExternalSettings:
    """An external method has no knobs here; its settings are where its results came from."""

    source: str = ""


@dataclasses.dataclass
class ExternalCase:
    radiance: np.ndarray
    coverage: np.ndarray
    time_ms: dict  #: {"total": ms or nan, "passes": {...}, "source": ...}


class ExternalMethod:
    """Results another program wrote, behind the method interface of the compare engine:
    :meth:`for_case` gives the method of one case (its :class:`~ssct.frame.Reflection` is the
    files' content) and ``reported_time_ms`` the time it reported (``harness.scoring.rounds`` keeps it)."""

    settings_cls = ExternalSettings

    def __init__(self, name: str, root: Path, cases: dict, case: tuple | None = None):
        self.name, self.title, self.root, self.cases, self.case = name, name, Path(root), cases, case
        self.reported_time_ms = cases[case].time_ms if case is not None else None

    def default_settings(self) -> ExternalSettings:
        return ExternalSettings(str(self.root))

    def sweep(self) -> list:
        return [self.default_settings()]

    def for_case(self, scene: str, roughness) -> ExternalMethod:
        return ExternalMethod(self.name, self.root, self.cases, (scene, _case_roughness(roughness)))

    def __call__(self, frame, _settings=None):
        from ssct import Reflection  # deferred: ssct loads drjit; harness.io.exchange imports without it

        if self.case is None:
            raise HarnessError(f"external method {self.name!r} runs per case (for_case) only")
        c = self.cases[self.case]
        if c.radiance.shape[:2] != frame.shape:
            raise HarnessError(
                f"external method {self.name!r}: results are {c.radiance.shape[1]}x"
                f"{c.radiance.shape[0]}, the frame is {frame.shape[1]}x{frame.shape[0]}"
            )
        return Reflection(
            c.radiance.copy(),
            c.coverage.copy(),
            dict(c.time_ms["passes"]),
            {"external": str(self.root / case_dirname(*self.case))},
        )


def _check_image(path: Path, ch: dict, want: list[str] | None, size: tuple[int, int]) -> np.ndarray:
    names = sorted(ch)
    if want is None:
        if len(ch) != 1:
            raise HarnessError(f"{str(path)!r} has {len(ch)} channels ({', '.join(names)}), expected 1")
        a = next(iter(ch.values()))[..., None]
    else:
        if set(ch) != set(want):
            raise HarnessError(
                f"{str(path)!r} has {len(ch)} channel{'s' if len(ch) != 1 else ''} "
                f"({', '.join(names)}), expected {len(want)} ({', '.join(want)})"
            )
        a = np.stack([ch[n] for n in want], axis=-1)
    W, H = size
    if a.shape[:2] != (H, W):
        raise HarnessError(f"{str(path)!r} is {a.shape[1]}x{a.shape[0]} pixels, expected {W}x{H}")
    a = a.astype(np.float32)
    nan = int(np.count_nonzero(np.isnan(a).any(axis=-1)))
    if nan:
        raise HarnessError(f"{str(path)!r}: {nan} of {W * H} pixels are NaN")
    inf = int(np.count_nonzero(np.isinf(a).any(axis=-1)))
    if inf:
        raise HarnessError(f"{str(path)!r}: {inf} of {W * H} pixels are infinite")
    neg = int(np.count_nonzero((a < 0).any(axis=-1)))
    if neg:
        raise HarnessError(f"{str(path)!r}: {neg} of {W * H} pixels are negative")
    return a if want is not None else a[..., 0]


def _read_timings(path: Path) -> dict:
    def bad(why):
        return HarnessError(
            f'{str(path)!r}: {why} (expected {{"total_ms": 1.9, "passes_ms": '
            f'{{"trace": 1.2, "resolve": 0.7}}}}, passes optional)'
        )

    doc = read_json(path)  # a regular file, <= 16 MiB, bounded nesting and integers

    def ms(v, what):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise bad(f"{what} = {v!r} is not a finite number of milliseconds >= 0")
        return float(v)

    if not isinstance(doc, dict) or "total_ms" not in doc:
        raise bad("no total_ms")
    extra = set(doc) - {"total_ms", "passes_ms"}
    if extra:
        raise bad(f"unknown key{'s' if len(extra) > 1 else ''} {', '.join(map(repr, sorted(extra)))}")
    total = ms(doc["total_ms"], "total_ms")
    passes = doc.get("passes_ms", {})
    if not isinstance(passes, dict):
        raise bad("passes_ms is not an object")
    passes = {str(k): ms(v, f"passes_ms.{k}") for k, v in passes.items()}
    if passes and abs(sum(passes.values()) - total) > 0.01 * total + 1e-6:
        raise bad(f"passes_ms add up to {sum(passes.values()):.6g} ms, total_ms is {total:.6g}")
    return {"total": total, "passes": passes, "source": str(path)}


def _exr_cap(resolution: tuple[int, int]) -> int:
    """The largest EXR an external case may hand in: 16 float32 channels of the image, plus 16 MiB."""
    W, H = resolution
    return min(LIMITS["exr"], 16 * 4 * W * H + (16 << 20))


def load_external(name: str, root, cases, resolution: tuple[int, int]) -> ExternalMethod:
    """Read and check an external method's results for every (scene, roughness) of ``cases``."""
    root = Path(root)
    out = {}
    for scene, roughness in cases:
        d = root / case_dirname(scene, roughness)
        if not d.is_dir():
            raise HarnessError(
                f"--external {name}: {str(d)!r} is missing: no results for {scene} at roughness "
                f"{roughness_label(roughness)} (expected {d / 'radiance.exr'})"
            )
        cap = _exr_cap(resolution)
        radiance = _check_image(d / "radiance.exr", read_exr(d / "radiance.exr", cap), ["R", "G", "B"], resolution)
        cp = d / "coverage.exr"
        if os.path.lexists(cp):
            coverage = _check_image(cp, read_exr(cp, cap), None, resolution)
            high = int(np.count_nonzero(coverage > 1))
            if high:
                raise HarnessError(f"{str(cp)!r}: {high} of {coverage.size} pixels are above 1 (coverage is in [0, 1])")
        else:
            coverage = (radiance > 0).any(axis=-1).astype(np.float32)
        tp = d / "timings.json"
        time_ms = (
            _read_timings(tp) if os.path.lexists(tp) else {"total": math.nan, "passes": {}, "source": "none given"}
        )
        out[(scene, _case_roughness(roughness))] = ExternalCase(radiance, coverage, time_ms)
    return ExternalMethod(name, root, out)
