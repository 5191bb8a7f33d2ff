"""Matplotlib figures as deterministic inline SVG for the self-contained HTML pages."""

from __future__ import annotations

import html
import io


def figure_svg(fig, salt: str = "ssct-harness", titles: dict | None = None) -> str:
    """The figure as an ``<svg>`` element to inline: fixed hash salt and no date
    (byte-identical between runs), text kept as text, the RDF metadata block
    dropped (namespace URLs a reader does not need), natural size but free to
    shrink with a narrow window.

    `titles` maps an artist's gid (``artist.set_gid``) to a tooltip: the artist's
    ``<g id=...>`` gets a ``<title>`` child, which browsers show on hover."""
    import matplotlib  # deferred: matplotlib is slow to import

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": salt, "svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight")
    s = buf.getvalue()
    s = s[s.index("<svg") :]
    if "<metadata>" in s:
        s = s[: s.index("<metadata>")] + s[s.index("</metadata>") + len("</metadata>") :]
    for gid, text in (titles or {}).items():
        s = s.replace(f'<g id="{gid}">', f'<g id="{gid}"><title>{html.escape(text)}</title>', 1)
    return s.replace("<svg ", '<svg style="max-width:100%;height:auto" ', 1)
