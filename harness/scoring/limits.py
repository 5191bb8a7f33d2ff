"""Bounds and list parsing for the values a run is given: resolutions, roughness lists, names,
run and repeat counts.

Pure validation (no argparse, no Mitsuba), so that scoring, frames and suites check their inputs
with the same rules and messages as the command line (``harness/cli/args.py`` wires these into
argparse). Every function raises :class:`~harness.errors.HarnessError` naming the bad value.
"""

from __future__ import annotations

import os
import re

from harness.errors import HarnessError
from harness.io.labels import SCENE_ROUGHNESS, roughness_label

__all__ = [
    "MAX_PIXELS",
    "MAX_SIDE",
    "MAX_RUNS",
    "MAX_REPEATS",
    "MAX_RAYS_PER_PIXEL",
    "split",
    "no_duplicates",
    "check_resolution",
    "check_count",
    "parse_resolution",
    "parse_resolutions",
    "parse_roughness_list",
    "parse_ray_counts",
    "parse_names",
    "check_scene_files",
]

#: Largest image: 4096x4096 pixels in all, and no side above 16384.
MAX_PIXELS = 4096 * 4096
MAX_SIDE = 16384
#: Upper bound of ``--runs`` (timed interleaved rounds per case, ``compare`` and ``report``).
MAX_RUNS = 1000
#: Upper bound of ``--repeats`` (timed rounds, ``bench``).
MAX_REPEATS = 1000
#: Upper bound of an SSSR ray count (``SSSRSettings.rays_per_pixel``).
MAX_RAYS_PER_PIXEL = 4096

_RES = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def split(text: str, what: str) -> list[str]:
    """Comma-separated items; an empty list, or an empty item among others, is an error."""
    parts = [t.strip() for t in text.split(",")]
    if not any(parts):
        raise HarnessError(f"empty {what} list")
    if not all(parts):
        raise HarnessError(f"empty item in the {what} list {text!r} (two commas, or one at an end)")
    return parts


def no_duplicates(items: list[str], what: str, text: str) -> None:
    """An error naming every item of ``items`` that occurs more than once (``text``: the list as given)."""
    seen, dup = set(), []
    for i in items:
        if i in seen and i not in dup:
            dup.append(i)
        seen.add(i)
    if dup:
        raise HarnessError(f"duplicate {what} {', '.join(map(repr, dup))} in {text!r}: give each once")


def check_resolution(w: int, h: int, label: str | None = None) -> tuple[int, int]:
    """(w, h) if both sides are >= 1, at most MAX_SIDE, and w * h <= MAX_PIXELS."""
    label = label or f"{w}x{h}"
    if w < 1 or h < 1:
        raise HarnessError(f"resolution {label} has a zero side: width and height must be >= 1")
    if w * h > MAX_PIXELS:
        raise HarnessError(f"resolution {label} is larger than 4096x4096 pixels")
    if max(w, h) > MAX_SIDE:
        raise HarnessError(f"resolution {label} has a side above {MAX_SIDE} pixels")
    return w, h


def check_count(value: int, flag: str, maximum: int, minimum: int = 1) -> int:
    """A count (``--runs``, ``--repeats``) in [minimum, maximum]."""
    if value < minimum:
        raise HarnessError(f"{flag} must be >= {minimum}, got {value}")
    if value > maximum:
        raise HarnessError(f"{flag} must be at most {maximum}, got {value}")
    return value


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
