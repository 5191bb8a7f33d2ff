"""The one grammar of a method's name: ``family[@preset][[knob=value,...]]``.

* ``ssct``: a method at its own (corrected) defaults;
* ``ssct@paper``: a preset, the method as published (``ssct.methods.PAPER``);
* ``ssct[cone_steps=3]``, ``ssct@paper[thickness=0.1]``: a method or preset at other knobs, as
  given on the command line (``--methods``; :mod:`harness.scoring.knobs` builds it).

results.json, the pages and the terminal name a result by this text; the pages group and colour
by :func:`family`. A plugin named ``module.path:NAME`` has no preset and no knobs.
"""

from __future__ import annotations

__all__ = ["split_name", "family", "preset", "knobs", "is_variant", "knob_name"]


def split_name(name: str) -> tuple[str, str, str]:
    """(family, preset, knobs): ``"ssct@paper[cone_steps=3]"`` -> ``("ssct", "paper",
    "cone_steps=3")``; the parts a name lacks are ``""``."""
    base, knob_text = name, ""
    if name.endswith("]") and "[" in name:
        base, knob_text = name[:-1].split("[", 1)
    fam, _, pre = base.partition("@")
    return fam, pre, knob_text


def family(name: str) -> str:
    """``"ssct@paper[cone_steps=3]"`` -> ``"ssct"``: a method, its presets and its variants form one family."""
    return split_name(name)[0]


def preset(name: str) -> str:
    """``"ssct@paper"`` -> ``"paper"``; ``""`` for the method's own defaults."""
    return split_name(name)[1]


def knobs(name: str) -> str:
    """``"ssct[cone_steps=3]"`` -> ``"cone_steps=3"``; ``""`` for a name without knobs."""
    return split_name(name)[2]


def is_variant(name: str) -> bool:
    """A preset or a method at knobs of the command line: not the method's own defaults."""
    _, pre, kn = split_name(name)
    return bool(pre or kn)


def knob_name(base: str, values: dict) -> str:
    """The name of `base` (a method or preset name) at the knobs `values` ({knob: text}, in the
    settings class's order): ``knob_name("ssct", {"cone_steps": "3"})`` -> ``"ssct[cone_steps=3]"``."""
    return f"{base}[{','.join(f'{k}={v}' for k, v in values.items())}]"
