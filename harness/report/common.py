"""What every report page shares: number formats, method names and colours (presets paired
with their method), the Jinja environment, the inlined CSS/JS assets and the navigation bar."""
from __future__ import annotations

import html
import math
import re
from functools import lru_cache
from pathlib import Path

ASSETS = Path(__file__).with_name("assets")

METRIC_LABELS = {"relmse": "relMSE", "flip_hdr": "HDR-FLIP", "flip_ldr": "LDR-FLIP", "ssim": "SSIM",
                 "psnr": "PSNR dB", "delta_e_itp": "ΔE ITP", "nonfinite": "non-finite"}
#: For each metric: True if larger is better.
HIGHER_IS_BETTER = {"ssim": True, "psnr": True}
#: One colour per method *family*: ``x`` and its presets ``x@paper`` share it (presets are drawn dashed).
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


def fmt_ms(v) -> str:
    if v is None or v != v:         # no time (NaN: an external method that reported none)
        return "–"
    return f"{v:.3g}" if v < 100 else f"{v:.0f}"


# -- methods and their presets --------------------------------------------------

def family(name: str) -> str:
    """``"ssct@paper"`` -> ``"ssct"``: a method and its presets form one family."""
    return name.split("@", 1)[0]


def preset(name: str) -> str:
    """``"ssct@paper"`` -> ``"paper"``; ``""`` for the method's own defaults."""
    return name.split("@", 1)[1] if "@" in name else ""


def method_order(names) -> list:
    """`names` grouped by family (families in order of first appearance), each method's
    own defaults before its presets: ``sslr, hzct, sslr@paper`` -> ``sslr, sslr@paper, hzct``."""
    names = list(names)
    fams = []
    for n in names:
        if family(n) not in fams:
            fams.append(family(n))
    return [n for f in fams for n in sorted((m for m in names if family(m) == f), key=lambda m: ("@" in m, names.index(m)))]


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
    """Display name: ``"SSCT"``, ``"SSCT @paper"``."""
    p = preset(name)
    return family(name).upper() + (f" @{p}" if p else "")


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

@lru_cache(maxsize=None)
def asset(name: str) -> str:
    """The text of ``assets/<name>`` (CSS or JavaScript, inlined into every page)."""
    return (ASSETS / name).read_text(encoding="utf-8")


def env():
    import jinja2
    e = jinja2.Environment(loader=jinja2.PackageLoader("harness.report", "templates"),
                           autoescape=jinja2.select_autoescape(["html", "j2"]),
                           undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    e.filters["fmt"] = lambda value, key: fmt(key, value)
    e.filters["fmt_ms"] = fmt_ms
    e.filters["label"] = label
    e.globals["asset"] = asset
    return e


#: The reports a hub links, in order: (key, folder, page, title).
REPORTS = (("compare", "compare", "index.html", "Compare"), ("bench", "bench", "bench.html", "Bench"),
           ("stability", "stability", "stability.html", "Stability"),
           ("temporal", "temporal", "temporal.html", "Temporal"))


def nav_html(current: str, out_dir, extra: list | None = None, hub: bool | None = None) -> str:
    """The sticky navigation bar: the hub and its sibling reports (those that exist next to
    `out_dir`, linked relatively), then `extra` [(href, text, is_current)] links of this page.
    `hub`: link the hub in the parent folder (None: if one is there now)."""
    out_dir = Path(out_dir)
    root = out_dir.parent
    links = []
    if hub is None:
        hub = (root / "index.html").exists() and _is_hub(root / "index.html")
    if hub:
        links.append(('<a href="../index.html">hub</a>'))
    for key, folder, page, title in REPORTS:
        here = key == current
        if here or (root / folder / page).exists():
            href = page if here else f"../{folder}/{page}"
            cls = ' class="on"' if here else ""
            links.append(f'<a href="{html.escape(href)}"{cls}>{title}</a>')
    sub = "".join(f'<a href="{html.escape(h)}"{" class=on" if on else ""}>{html.escape(t)}</a>'
                  for h, t, on in (extra or []))
    return (f'<nav class="top"><span class="reports">{"".join(links)}</span>'
            + (f'<span class="sub">{sub}</span>' if sub else "") + "</nav>")


HUB_MARKER = '<meta name="ssct-harness" content="hub">'


def _is_hub(path: Path) -> bool:
    try:
        return HUB_MARKER in path.read_text(encoding="utf-8", errors="replace")[:2000]
    except OSError:
        return False
