"""A settings knob: a dataclass field that carries its own documentation and the range or choices
its class validates, so that the check, its error message and the generated tables of
docs/methods.md (``harness.report.knob_docs``) read one definition.

    thickness: float = knob(0.02, "a hit must lie within this fraction of the depth ...", gt=0.0)

``check_bounds`` and ``check_choices`` raise the ValueError that names the field; a settings
class calls them from ``__post_init__`` with the names of the knobs it validates, in the order it
checks them.
"""

from __future__ import annotations

import dataclasses

__all__ = ["knob", "bounds_text", "declared", "check_bounds", "check_choices"]


def knob(default, doc: str, *, ge=None, gt=None, le=None, choices=None, unit: str = ""):
    """A dataclass field with its default and its documentation (``doc``, one phrase: what the knob
    does). ``ge``/``gt`` (at most one) and ``le``: the bounds ``check_bounds`` enforces, kept as
    written (the error message prints them); ``choices``: the values ``check_choices`` accepts, in
    the order its message lists them; ``unit``: what a number counts (shown with its range)."""
    if not isinstance(doc, str) or not doc.strip():
        raise ValueError("a knob needs a doc: what it does, in one phrase")
    if ge is not None and gt is not None:
        raise ValueError("a knob has one lower bound: ge or gt")
    meta = {"doc": doc, "unit": unit}
    if ge is not None or gt is not None or le is not None:
        meta["bounds"] = (gt if ge is None else ge, le, gt is None)
    if choices is not None:
        meta["choices"] = tuple(choices)
    return dataclasses.field(default=default, metadata=meta)


def bounds_text(lo, hi, lo_incl: bool) -> str:
    """``">= 0 and <= 0.5"``: the bounds as the error message (and the docs) write them."""
    side = f"{'>=' if lo_incl else '>'} {lo}" if lo is not None else ""
    return " and ".join(x for x in (side, f"<= {hi}" if hi is not None else "") if x)


def declared(cls, what: str) -> tuple[str, ...]:
    """The knobs of ``cls`` that declare ``what`` ("bounds" or "choices"), in field order."""
    return tuple(f.name for f in dataclasses.fields(cls) if what in f.metadata)


def check_bounds(settings, *names: str) -> None:
    """Raise ValueError naming the field for a setting outside the bounds its knob declares (NaN
    is outside every range)."""
    for name in names:
        lo, hi, lo_incl = type(settings).__dataclass_fields__[name].metadata["bounds"]
        v = getattr(settings, name)
        bad = (lo is not None and (v < lo if lo_incl else v <= lo)) or (hi is not None and v > hi)
        if bad or v != v:
            raise ValueError(f"{type(settings).__name__}.{name} must be {bounds_text(lo, hi, lo_incl)}, got {v!r}")


def check_choices(settings, *names: str) -> None:
    """Raise ValueError naming the field for a string setting outside the choices its knob declares."""
    for name in names:
        allowed = type(settings).__dataclass_fields__[name].metadata["choices"]
        v = getattr(settings, name)
        if v not in allowed:
            raise ValueError(
                f"{type(settings).__name__}.{name} must be one of {', '.join(map(repr, allowed))}, got {v!r}"
            )
