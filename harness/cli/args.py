"""Parsers for the CLI's shared arguments. Each raises HarnessError naming the bad value."""
from __future__ import annotations

import argparse
import re

from harness.errors import HarnessError
from harness.frames.render import MAX_SPP

_RES = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")

#: Largest image: 4096x4096 pixels in all, and no side above 16384.
MAX_PIXELS = 4096 * 4096
MAX_SIDE = 16384


def parse_resolution(text: str) -> tuple[int, int]:
    """'320x180' -> (320, 180). Both sides must be integers >= 1."""
    m = _RES.match(text)
    if not m:
        raise HarnessError(f"malformed resolution {text!r}: expected WIDTHxHEIGHT, e.g. 320x180")
    w, h = int(m.group(1)), int(m.group(2))
    return check_resolution(w, h, repr(text))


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


def check_spp(value, flag: str = "--spp") -> int:
    """An spp in [1, MAX_SPP]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise HarnessError(f"{flag} must be an integer in [1, {MAX_SPP}], got {value!r}")
    if value < 1:
        raise HarnessError(f"{flag} must be >= 1, got {value}")
    if value > MAX_SPP:
        raise HarnessError(f"{flag} must be at most {MAX_SPP}, got {value}")
    return value


def parse_resolutions(text: str) -> list[tuple[int, int]]:
    out = [parse_resolution(t) for t in _split(text, "resolution")]
    _no_duplicates([f"{w}x{h}" for w, h in out], "resolution", text)
    return out


def parse_roughness_list(text: str) -> list[float]:
    out = []
    for t in _split(text, "roughness"):
        try:
            v = float(t)
        except ValueError:
            raise HarnessError(f"roughness {t!r} is not a number") from None
        if not (0.0 <= v <= 1.0):
            raise HarnessError(f"roughness {v} is outside [0, 1] (GGX alpha)")
        out.append(v)
    _no_duplicates([f"{v:g}" for v in out], "roughness", text)
    return out


def parse_ray_counts(text: str, flag: str = "--rays-per-pixel") -> list[int]:
    """'1,4,16' -> distinct ray counts in 1..4096 (SSSRSettings.rays_per_pixel); '' -> none."""
    if not text.strip():
        return []
    out = []
    for t in _split(text, flag):
        try:
            n = int(t)
        except ValueError:
            raise HarnessError(f"{flag}: {t!r} is not an integer (comma-separated counts, e.g. 1,4,16)") from None
        if not 1 <= n <= 4096:
            raise HarnessError(f"{flag}: {n} is outside 1..4096")
        out.append(n)
    _no_duplicates([str(n) for n in out], flag, text)
    return out


def parse_names(text: str, known: list[str], what: str) -> list[str]:
    """'a,b' or 'all' -> names, each checked against `known`; duplicates are an error."""
    names = _split(text, what)
    if names == ["all"]:
        return list(known)
    bad = [n for n in names if n not in known]
    if bad:
        raise HarnessError(f"unknown {what} {', '.join(map(repr, bad))}; known: {', '.join(known)}")
    _no_duplicates(names, what, text)
    return names


def check_scene_files(paths) -> list[str]:
    """--scene-file paths: the same file (after resolving) given twice is an error."""
    import os
    seen = {}
    for f in paths:
        k = os.path.realpath(f)
        if k in seen:
            raise HarnessError(f"--scene-file {f!r} is given twice (as {seen[k]!r} too): give each file once")
        seen[k] = f
    return list(paths)


def _no_duplicates(items: list[str], what: str, text: str) -> None:
    seen, dup = set(), []
    for i in items:
        if i in seen and i not in dup:
            dup.append(i)
        seen.add(i)
    if dup:
        raise HarnessError(f"duplicate {what} {', '.join(map(repr, dup))} in {text!r}: give each once")


def _split(text: str, what: str) -> list[str]:
    """Comma-separated items; an empty list, or an empty item among others, is an error."""
    parts = [t.strip() for t in text.split(",")]
    if not any(parts):
        raise HarnessError(f"empty {what} list")
    if not all(parts):
        raise HarnessError(f"empty item in the {what} list {text!r} (two commas, or one at an end)")
    return parts


def add_backend(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["cpu", "cuda", "auto"], default="cpu",
                   help="Dr.Jit/Mitsuba backend: cpu (LLVM, default), cuda, or auto (CUDA when it works)")
