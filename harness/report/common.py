"""What every report page shares: number formats, method names and colours (presets paired
with their method), the Jinja environment, the inlined CSS/JS assets and the navigation bar."""

from __future__ import annotations

import html
import math
import re
from functools import cache
from pathlib import Path

from harness.errors import HarnessError
from harness.io.bounded import read_bytes
from harness.io.method_names import family, is_variant, split_name

ASSETS = Path(__file__).with_name("assets")

METRIC_LABELS = {
    "relmse": "relMSE",
    "flip_hdr": "HDR-FLIP",
    "flip_ldr": "LDR-FLIP",
    "ssim": "SSIM",
    "psnr": "PSNR dB",
    "delta_e_itp": "ΔE ITP",
    "nonfinite": "non-finite",
}
#: For each metric: True if larger is better.
HIGHER_IS_BETTER = {"ssim": True, "psnr": True}
#: One colour per method *family*: ``x`` and its presets ``x@paper`` share it (presets are drawn dashed).
#: The one method colour map of every page and plot (compare, bench, temporal).
METHOD_COLOURS = {"sslr": "#1f77b4", "hzct": "#ff7f0e", "ssct": "#2ca02c", "sssr": "#d62728"}
_EXTRA_COLOURS = ["#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
#: Line styles and markers of the presets of one family, in order (the base method first).
PRESET_STYLES = [("-", "o"), ("--", "s"), (":", "^"), ("-.", "D")]


# -- formatting ---------------------------------------------------------------


def fmt(key: str, v) -> str:
    """A metric value as printed in tables."""
    if v is None:
        return "∞" if key == "psnr" else "–"
    v = float(v)
    if not math.isfinite(v):
        return "∞" if v > 0 else "-∞"
    if key == "relmse":
        return f"{v:.3g}" if v >= 1e-3 or v == 0 else f"{v:.2e}"
    if key in ("flip_hdr", "flip_ldr", "ssim"):
        return f"{v:.4f}"
    if key in ("psnr", "delta_e_itp"):
        return f"{v:.2f}"
    if key == "nonfinite":
        return str(int(v))
    return f"{v:.4g}"


def fmt_interval(key: str, iv) -> str:
    """An interval [lo, hi] of metric ``key`` as the tables print it; "" without one."""
    return f"[{fmt(key, iv[0])}, {fmt(key, iv[1])}]" if iv else ""


def fmt_ms(v) -> str:
    """A time in ms as every page prints it: three significant digits below 100 ms (``0.123``,
    ``12.3``), whole milliseconds from 100 ms on (``123``, ``1234``); ``–`` for no time (None, or
    NaN: an external method that reported none). The one ms format of the compare, hub and bench
    pages."""
    if v is None or v != v:
        return "–"
    return f"{v:.3g}" if v < 100 else f"{v:.0f}"


def fmt_ratio(v) -> str:
    """A ratio (or a slope) with two decimals; ``–`` for None."""
    return "–" if v is None else f"{float(v):.2f}"


# -- methods and their presets --------------------------------------------------


def method_order(names) -> list:
    """`names` grouped by family (families in order of first appearance), each method's
    own defaults before its presets: ``sslr, hzct, sslr@paper`` -> ``sslr, sslr@paper, hzct``."""
    names = list(names)
    fams = []
    for n in names:
        if family(n) not in fams:
            fams.append(family(n))
    return [
        n
        for f in fams
        for n in sorted((m for m in names if family(m) == f), key=lambda m: (is_variant(m), names.index(m)))
    ]


def method_groups(names) -> list:
    """[(family, [names...])] in :func:`method_order`."""
    out = []
    for n in method_order(names):
        if out and out[-1][0] == family(n):
            out[-1][1].append(n)
        else:
            out.append((family(n), [n]))
    return out


def label(name: str) -> str:
    """Display name: ``"SSCT"``, ``"SSCT @paper"``, ``"SSCT [cone_steps=3]"`` (the grammar:
    :mod:`harness.io.method_names`)."""
    fam, p, kn = split_name(name)
    return fam.upper() + (f" @{p}" if p else "") + (f" [{kn}]" if kn else "")


def method_label(m: str) -> str:
    """A bench column's method name: the method upper-case, a variant suffix kept as written
    (``SSCT@paper``, ``SSSR/4rpp``, ``SSCT[cone_steps=3]``; :func:`label` spaces a preset:
    ``SSCT @paper``)."""
    for sep in ("/", "@", "["):
        if sep in m:
            base, rest = m.split(sep, 1)
            return base.upper() + sep + rest
    return m.upper()


def colour(name: str, order) -> str:
    f = family(name)
    if f in METHOD_COLOURS:
        return METHOD_COLOURS[f]
    fams = [x for x in dict.fromkeys(family(m) for m in order) if x not in METHOD_COLOURS]
    return _EXTRA_COLOURS[fams.index(f) % len(_EXTRA_COLOURS)] if f in fams else "#000000"


def style(name: str, order) -> tuple:
    """(line style, marker) of a method: the base method solid with circles, presets dashed."""
    members = [m for m in method_order(order) if family(m) == family(name)]
    i = members.index(name) if name in members else 0
    return PRESET_STYLES[i % len(PRESET_STYLES)]


def slug(text: str) -> str:
    """A file-name-safe form of `text` (letters, digits, '.', '-', '_')."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "x"


# -- pages ----------------------------------------------------------------------


@cache
def asset(name: str) -> str:
    """The text of ``assets/<name>`` (CSS or JavaScript, inlined into every page)."""
    return (ASSETS / name).read_text(encoding="utf-8")


@cache
def env():
    """The one Jinja environment of every page (templates in ``templates/``, autoescaped,
    undefined names an error), with the filters ``fmt``, ``fmt_ms``, ``ratio``, ``label`` and
    ``method`` (:func:`method_label`) and the global ``asset``. Built once."""
    import jinja2  # deferred: jinja2 loads only when a page is rendered

    e = jinja2.Environment(
        loader=jinja2.PackageLoader("harness.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    e.filters["fmt"] = lambda value, key: fmt(key, value)
    e.filters["fmt_ms"] = fmt_ms
    e.filters["ratio"] = fmt_ratio
    e.filters["label"] = label
    e.filters["method"] = method_label
    e.globals["asset"] = asset
    return e


#: The reports a hub links, in order: (key, folder, page, title).
REPORTS = (
    ("compare", "compare", "index.html", "Compare"),
    ("bench", "bench", "bench.html", "Bench"),
    ("stability", "stability", "stability.html", "Stability"),
    ("temporal", "temporal", "temporal.html", "Temporal"),
)


def nav_html(current: str, out_dir, extra: list | None = None, hub: bool | None = None) -> str:
    """The sticky navigation bar: the hub and its sibling reports (those that exist next to
    `out_dir`, linked relatively), then `extra` [(href, text, is_current)] links of this page.
    `hub`: link the hub in the parent folder (None: if one is there now)."""
    out_dir = Path(out_dir)
    root = out_dir.parent
    links = []
    if hub is None:
        hub = (root / "index.html").exists() and is_hub(root / "index.html")
    if hub:
        links.append('<a href="../index.html">hub</a>')
    for key, folder, page, title in REPORTS:
        here = key == current
        if here or (root / folder / page).exists():
            href = page if here else f"../{folder}/{page}"
            cls = ' class="on"' if here else ""
            links.append(f'<a href="{html.escape(href)}"{cls}>{title}</a>')
    sub = "".join(
        f'<a href="{html.escape(h)}"{" class=on" if on else ""}>{html.escape(t)}</a>' for h, t, on in (extra or [])
    )
    return (
        f'<nav class="top"><span class="reports">{"".join(links)}</span>'
        + (f'<span class="sub">{sub}</span>' if sub else "")
        + "</nav>"
    )


HUB_MARKER = '<meta name="ssct-harness" content="hub">'


def is_hub(path: Path) -> bool:
    """Whether the file at `path` is a hub page (it carries :data:`HUB_MARKER` near its top)."""
    try:  # a regular file only: a FIFO named index.html must not block the report
        return HUB_MARKER in read_bytes(path, 2000, head=True).decode("utf-8", errors="replace")
    except HarnessError:
        return False
