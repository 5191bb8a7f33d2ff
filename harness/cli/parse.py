"""The command line's parsers: text of a flag -> checked values (resolutions, roughness lists,
ray counts, names, scene files), each raising :class:`~harness.errors.HarnessError` that names the
bad text. The bounds they check are :mod:`harness.scoring.limits`'.
"""

from __future__ import annotations

import math
import os
import re

from harness.errors import HarnessError
from harness.io.labels import SCENE_ROUGHNESS, roughness_label
from harness.scoring.limits import MAX_RAYS_PER_PIXEL, check_resolution, no_duplicates, split

__all__ = [
    "parse_resolution",
    "parse_resolutions",
    "parse_roughness_list",
    "parse_ray_counts",
    "parse_names",
    "check_scene_files",
    "parse_probe",
]

_RES = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def parse_resolution(text: str) -> tuple[int, int]:
    """'320x180' -> (320, 180). Both sides must be integers >= 1."""
    m = _RES.match(text)
    if not m:
        raise HarnessError(f"malformed resolution {text!r}: expected WIDTHxHEIGHT, e.g. 320x180")
    w, h = int(m.group(1)), int(m.group(2))
    return check_resolution(w, h, repr(text))


def parse_resolutions(text: str) -> list[tuple[int, int]]:
    """'640x480,800x600' -> distinct resolutions."""
    out = [parse_resolution(t) for t in split(text, "resolution")]
    no_duplicates([f"{w}x{h}" for w, h in out], "resolution", text)
    return out


def parse_roughness_list(text: str, *, allow_scene: bool = True) -> list[float | str]:
    """'0,0.1,scene' -> distinct roughnesses: GGX alphas in [0, 1], and ``"scene"``
    (:data:`~harness.io.labels.SCENE_ROUGHNESS`: every material as its scene has it, textures
    included); without ``allow_scene`` (a command that needs one alpha per cell) ``scene`` is an error."""
    out: list[float | str] = []
    for t in split(text, "roughness"):
        if t.lower() == SCENE_ROUGHNESS:
            if not allow_scene:
                raise HarnessError(f"roughness {t!r}: this command takes GGX alphas in [0, 1] only")
            out.append(SCENE_ROUGHNESS)
            continue
        try:
            v = float(t)
        except ValueError:
            raise HarnessError(
                f"roughness {t!r} is not a number (a GGX alpha in [0, 1], or {SCENE_ROUGHNESS!r})"
            ) from None
        if not (0.0 <= v <= 1.0):
            raise HarnessError(f"roughness {v} is outside [0, 1] (GGX alpha)")
        out.append(v)
    no_duplicates([roughness_label(v) for v in out], "roughness", text)
    return out


def parse_ray_counts(text: str, flag: str = "--rays-per-pixel") -> list[int]:
    """'1,4,16' -> distinct ray counts in 1..MAX_RAYS_PER_PIXEL (SSSRSettings.rays_per_pixel); '' -> none."""
    if not text.strip():
        return []
    out = []
    for t in split(text, flag):
        try:
            n = int(t)
        except ValueError:
            raise HarnessError(f"{flag}: {t!r} is not an integer (comma-separated counts, e.g. 1,4,16)") from None
        if not 1 <= n <= MAX_RAYS_PER_PIXEL:
            raise HarnessError(f"{flag}: {n} is outside 1..{MAX_RAYS_PER_PIXEL}")
        out.append(n)
    no_duplicates([str(n) for n in out], flag, text)
    return out


def parse_names(text: str, known: list[str], what: str) -> list[str]:
    """'a,b' or 'all' -> names, each checked against `known`; duplicates are an error."""
    names = split(text, what)
    if names == ["all"]:
        return list(known)
    bad = [n for n in names if n not in known]
    if bad:
        raise HarnessError(f"unknown {what} {', '.join(map(repr, bad))}; known: {', '.join(known)}")
    no_duplicates(names, what, text)
    return names


def check_scene_files(paths) -> list[str]:
    """--scene-file paths: the same file (after resolving) given twice is an error."""
    seen = {}
    for f in paths:
        k = os.path.realpath(f)
        if k in seen:
            raise HarnessError(f"--scene-file {f!r} is given twice (as {seen[k]!r} too): give each file once")
        seen[k] = f
    return list(paths)


def parse_probe(text: str | None):
    """``--probe``: None (no probe), ``"camera"`` (each case's camera position) or three finite
    numbers ``x,y,z`` (a world position) -> None, ``"camera"`` or a tuple of 3 floats."""
    if text is None:
        return None
    if text.strip().lower() == "camera":
        return "camera"
    parts = [t.strip() for t in text.split(",")]
    try:
        xyz = tuple(float(t) for t in parts)
    except ValueError:
        xyz = ()
    if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
        raise HarnessError(f"--probe {text!r}: expected a world position x,y,z (three finite numbers) or 'camera'")
    return xyz
