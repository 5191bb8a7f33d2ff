"""The bounds of the values a run is given: image sizes, run, repeat and ray counts, and the
rules of a comma-separated list (no empty item, no duplicate).

Pure validation (no argparse, no Mitsuba), so that scoring, frames and suites check their inputs
with the same rules and messages as the command line (whose parsers, :mod:`harness.cli.parse`,
build on these). Every function raises :class:`~harness.errors.HarnessError` naming the bad value.
"""

from __future__ import annotations

from harness.errors import HarnessError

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
