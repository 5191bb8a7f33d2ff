"""Parsers for the CLI's shared arguments. Each raises HarnessError naming the bad value."""
from __future__ import annotations

import argparse
import re

from .errors import HarnessError

_RES = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def parse_resolution(text: str) -> tuple[int, int]:
    """'320x180' -> (320, 180). Both sides must be integers >= 1."""
    m = _RES.match(text)
    if not m:
        raise HarnessError(f"malformed resolution {text!r}: expected WIDTHxHEIGHT, e.g. 320x180")
    w, h = int(m.group(1)), int(m.group(2))
    if w < 1 or h < 1:
        raise HarnessError(f"resolution {text!r} has a zero side: width and height must be >= 1")
    if w * h > 4096 * 4096:
        raise HarnessError(f"resolution {text!r} is larger than 4096x4096 pixels")
    return w, h


def parse_resolutions(text: str) -> list[tuple[int, int]]:
    return [parse_resolution(t) for t in _split(text, "resolution")]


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
    return out


def parse_names(text: str, known: list[str], what: str) -> list[str]:
    """'a,b' or 'all' -> names, each checked against `known`."""
    names = _split(text, what)
    if names == ["all"]:
        return list(known)
    bad = [n for n in names if n not in known]
    if bad:
        raise HarnessError(f"unknown {what} {', '.join(map(repr, bad))}; known: {', '.join(known)}")
    return names


def _split(text: str, what: str) -> list[str]:
    parts = [t.strip() for t in text.split(",") if t.strip()]
    if not parts:
        raise HarnessError(f"empty {what} list")
    return parts


def add_backend(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["cpu", "cuda", "auto"], default="cpu",
                   help="Dr.Jit/Mitsuba backend: cpu (LLVM, default), cuda, or auto (CUDA when it works)")
