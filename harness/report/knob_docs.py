"""docs/methods.md's knob tables, generated from the settings classes: per method, each knob's
default, range or choices and doc (the :func:`ssct.knob.knob` of its field in ``ssct/methods.py``)
with its ``@paper`` value (``ssct.methods.PAPER``) and that value's source
(``ssct.presets.PAPER_SOURCES``).

The page holds each table between ``<!-- knobs:NAME:begin -->`` and ``<!-- knobs:NAME:end -->``;
everything else on it is written by hand. ``python -m harness.report.knob_docs --write`` (``make
docs``) rewrites the tables in place; ``--check`` exits 1 where the page differs from what it would
write (tests/test_knob_docs.py runs the same comparison).

A knob without a doc, a published value that differs from the default without a source, or a
source for a knob the class does not have raises :class:`KnobDocError`: the tables cannot be
written from settings that do not document themselves.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
from pathlib import Path

from ssct.knob import bounds_text
from ssct.methods import METHODS, PAPER
from ssct.presets import PAPER_SOURCES

__all__ = ["KnobDocError", "PAGE", "METHOD_NAMES", "render_table", "rewrite", "render_page", "main"]

#: The page the tables live on.
PAGE = Path(__file__).resolve().parents[2] / "docs" / "methods.md"
#: The methods with a table, in page order.
METHOD_NAMES = ("sslr", "hzct", "ssct", "sssr")
_REGENERATE = "python -m harness.report.knob_docs --write"
_BLOCK = re.compile(r"(<!-- knobs:([\w.-]+):begin -->\n)(.*?)(<!-- knobs:([\w.-]+):end -->)", re.DOTALL)


class KnobDocError(ValueError):
    """Settings that do not document themselves, or a page whose markers are wrong."""


def _value(v) -> str:
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _range(f: dataclasses.Field) -> str:
    meta = f.metadata
    if "choices" in meta:
        text = ", ".join(f"`{c!r}`" for c in meta["choices"])
    elif "bounds" in meta:
        text = f"`{bounds_text(*meta['bounds'])}`"
    elif isinstance(f.default, bool):
        text = "`True`, `False`"
    else:
        text = ""
    return " ".join(x for x in (text, meta.get("unit", "")) if x)


def _rows(cls, paper, sources: dict[str, str]) -> list[tuple[str, ...]]:
    fields = dataclasses.fields(cls)
    unknown = sorted(set(sources) - {f.name for f in fields})
    if unknown:
        raise KnobDocError(f"{cls.__name__} has no knob {unknown[0]!r} (a published source names it)")
    rows = []
    for f in fields:
        doc = f.metadata.get("doc", "")
        if not isinstance(doc, str) or not doc.strip():
            raise KnobDocError(f"{cls.__name__}.{f.name} has no doc: declare it with ssct.knob.knob(default, doc)")
        published = getattr(paper, f.name)
        differs = published != f.default
        source = sources.get(f.name, "")
        if differs and not source.strip():
            raise KnobDocError(
                f"{cls.__name__}.{f.name}: the published preset sets {_value(published)} (default "
                f"{_value(f.default)}) without a source in ssct.presets"
            )
        shown = f"`{_value(published)}`"
        rows.append(
            (f"`{f.name}`", f"`{_value(f.default)}`", _range(f), f"**{shown}**" if differs else shown, source, doc)
        )
    return rows


def render_table(name: str, cls=None, paper=None, sources=None) -> str:
    """The markdown table of method ``name``: knob | default | range / choices | ``name@paper`` |
    source | meaning, a row per field in the class's order (published values that differ from the
    default in bold). ``cls``, ``paper`` and ``sources`` default to the method's settings class,
    its published preset and the preset's sources."""
    if cls is None or paper is None or sources is None:
        cls = METHODS[name].settings_cls if cls is None else cls
        paper = PAPER[name] if paper is None else paper
        sources = PAPER_SOURCES.get(name, {}) if sources is None else sources
    head = ("knob", "default", "range / choices", f"`{name}@paper`", "source", "meaning")
    lines = [
        f"<!-- generated from {cls.__name__} (ssct/methods.py) and its preset (ssct/presets.py): "
        f"edit those, then run {_REGENERATE} -->",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in _rows(cls, paper, sources)]
    return "\n".join(lines) + "\n"


def rewrite(text: str, tables: dict[str, str]) -> str:
    """``text`` with the block between each method's markers replaced by its table. A marker
    without its partner, a block of another name, or a method whose block is missing or repeated
    raises :class:`KnobDocError`."""
    seen: list[str] = []

    def swap(m: re.Match) -> str:
        begin, name, _, end, end_name = m.groups()
        if name != end_name or name not in tables:
            raise KnobDocError(f"knob block {name!r} ends as {end_name!r} or is not a method ({', '.join(tables)})")
        seen.append(name)
        return begin + "\n" + tables[name] + "\n" + end

    out = _BLOCK.sub(swap, text)
    missing = [n for n in tables if seen.count(n) != 1]
    if missing or out.count(":begin -->") != out.count(":end -->"):
        raise KnobDocError(
            f"the page needs one <!-- knobs:NAME:begin --> ... <!-- knobs:NAME:end --> block per method; "
            f"wrong for {', '.join(missing) or 'an unpaired marker'}"
        )
    return out


def render_page(text: str) -> str:
    """The page ``text`` with every method's table as the settings classes write it now."""
    return rewrite(text, {name: render_table(name) for name in METHOD_NAMES})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m harness.report.knob_docs", description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="rewrite the tables in place (default: --check)")
    ap.add_argument("--check", action="store_true", help="exit 1 where the page differs from the classes")
    ap.add_argument("--page", type=Path, default=PAGE, help=f"the page (default {PAGE.name} in docs/)")
    args = ap.parse_args(argv)
    text = args.page.read_text(encoding="utf-8")
    try:
        new = render_page(text)
    except KnobDocError as e:
        print(f"knob_docs: {e}", file=sys.stderr)
        return 2
    if args.write:
        if new != text:
            args.page.write_text(new, encoding="utf-8")
        print(f"{args.page}: {'rewritten' if new != text else 'up to date'}")
        return 0
    if new != text:
        print(f"{args.page} differs from the settings classes: run {_REGENERATE}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
