"""The bench page (``bench.html``) of a bench document (:func:`harness.suites.bench.run_bench`):
the paper's Table 1 beside this machine's times, the ratios, the growth with resolution (plots),
the iterations per ray, the Mitsuba peer, the passes and the first (compiling) runs.
:func:`write_bench_report` writes ``bench.json`` and ``bench.html`` as one set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from harness.io.atomic import write_set
from harness.io.method_names import family
from harness.report.common import METHOD_COLOURS, env, nav_html
from harness.report.hub import refresh_hub
from harness.report.svg import figure_svg
from harness.suites.bench import PAPER_CITATION

__all__ = ["render_bench_page", "write_bench_report", "scaling_svg", "iterations_svg"]

#: The line style of each roughness on the scaling plot, in order.
_LINESTYLES = ["-", "--", ":", "-."]


def _svg(fig, titles=None) -> str:
    return figure_svg(fig, "ssct-harness-bench", titles)


def _count(v, _=None) -> str:
    """A pixel count or a time as a tick label: 300k, 1.2M, 0.5, 20."""
    if v >= 1e6:
        return f"{v / 1e6:g}M"
    if v >= 1e3:
        return f"{v / 1e3:g}k"
    return f"{v:g}"


def _log_ticks(axis) -> None:
    """A log axis labelled at 1, 2 and 5 of every decade (a range inside one decade still gets
    several labels), 9 px text."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # deferred: matplotlib is slow to import

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(_count))
    axis.set_minor_locator(LogLocator(base=10, subs=(3.0, 4.0, 6.0, 7.0, 8.0, 9.0)))
    axis.set_minor_formatter(NullFormatter())


def _colour(m: str) -> str:
    return METHOD_COLOURS.get(family(m), "#555555")


def scaling_svg(doc: dict) -> str:
    """Log-log: time against pixel count per method and roughness, ours beside the paper's."""
    import matplotlib  # deferred: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib is slow to import

    rows = doc["rows"]
    rough = list(dict.fromkeys(r["roughness"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fits = {(f["method"], f["roughness"]): f for f in doc.get("scaling", [])}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    titles = {}

    def tip(artist, text):
        gid = f"bench{len(titles)}"
        artist.set_gid(gid)
        titles[gid] = text

    for k, a in enumerate(rough):
        ls = _LINESTYLES[k % len(_LINESTYLES)]
        for m in methods:
            rs = sorted(
                (r for r in rows if r["method"] == m and r["roughness"] == a),
                key=lambda r: r["resolution"][0] * r["resolution"][1],
            )
            px = [r["resolution"][0] * r["resolution"][1] for r in rs]
            f = fits.get((m, a), {})
            sl = f.get("slope")
            axes[0].plot(
                px,
                [r["median_ms"] for r in rs],
                ls,
                marker="o",
                color=_colour(m),
                label=f"{m.upper()} α={a:g}" + (f" (slope {sl:.2f})" if sl is not None else ""),
            )
            lo = [r["median_ms"] - r["min_ms"] for r in rs]
            hi = [r["max_ms"] - r["median_ms"] for r in rs]
            axes[0].errorbar(
                px, [r["median_ms"] for r in rs], yerr=[lo, hi], fmt="none", ecolor=_colour(m), alpha=0.5, capsize=2
            )
            for p_, r in zip(px, rs):
                tip(
                    axes[0].scatter([p_], [r["median_ms"]], s=30, color=_colour(m), zorder=5),
                    f"{m.upper()}, roughness {a:g}, {r['resolution'][0]}x{r['resolution'][1]}: median "
                    f"{r['median_ms']:.3g} ms (min {r['min_ms']:.3g}, max {r['max_ms']:.3g})",
                )
            pp = [(p, r["paper_ms"]) for p, r in zip(px, rs) if r.get("paper_ms") is not None]
            if len(pp) >= 2:
                x, y = np.array(pp).T
                ps = float(np.polyfit(np.log(x), np.log(y), 1)[0])
                axes[1].plot(x, y, ls, marker="s", color=_colour(m), label=f"{m.upper()} α={a:g} (slope {ps:.2f})")
    for ax, title in zip(axes, ("this machine (median, min–max)", "the paper, Table 1 (2014 GPU)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        _log_ticks(ax.xaxis)
        _log_ticks(ax.yaxis)
        ax.set_xlabel("pixels (log scale)", fontsize=10)
        ax.set_ylabel("ms per frame (log scale)\nlower is better", fontsize=10)
        ax.tick_params(labelsize=9)
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    fig.tight_layout()
    s = _svg(fig, titles)
    plt.close(fig)
    return s


def iterations_svg(doc: dict) -> str:
    """Mean traversal iterations per ray (Hi-Z) against the linear march's steps, per resolution."""
    import matplotlib  # deferred: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib is slow to import

    rows = doc["rows"]
    rough = list(dict.fromkeys(r["roughness"] for r in rows))
    fig, ax = plt.subplots(figsize=(6.5, 4))
    series = (
        ("hzct", "hiz", "HZCT Hi-Z iterations"),
        ("ssct", "hiz", "SSCT Hi-Z iterations"),
        ("ssct", "fallback", "SSCT fallback steps"),
        ("sslr", "linear", "SSLR linear steps"),
    )
    markers = {"hiz": "o", "fallback": "^", "linear": "s"}
    for a in rough[:1]:
        for m, path, label in series:
            rs = sorted(
                (
                    r
                    for r in rows
                    if r["method"] == m and r["roughness"] == a and path in r.get("iterations_by_path", {})
                ),
                key=lambda r: r["resolution"][0] * r["resolution"][1],
            )
            if not rs:
                continue
            px = [r["resolution"][0] * r["resolution"][1] for r in rs]
            ax.plot(
                px,
                [r["iterations_by_path"][path]["mean"] for r in rs],
                "--" if m == "ssct" else "-",
                marker=markers[path],
                color=_colour(m),
                label=label,
            )
    ax.set_xscale("log")
    _log_ticks(ax.xaxis)
    ax.tick_params(labelsize=9)
    ax.set_xlabel("pixels (log scale)", fontsize=10)
    ax.set_ylabel("mean iterations or steps per traced ray", fontsize=10)
    ax.set_title(
        f"iterations per ray (roughness {rough[0]:g}; the traversal does not depend on it)"
        if rough
        else "iterations per ray",
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8)
    fig.tight_layout()
    s = _svg(fig)
    plt.close(fig)
    return s


def _cells(doc: dict) -> list[dict]:
    """One table row per (resolution, roughness): each method's row, the peer, the ratios and the
    union of the methods' pass names."""
    rows = doc["rows"]
    cells = []
    for res in dict.fromkeys(tuple(r["resolution"]) for r in rows):
        for a in dict.fromkeys(r["roughness"] for r in rows):
            by = {r["method"]: r for r in rows if tuple(r["resolution"]) == res and r["roughness"] == a}
            peer = next(
                (p for p in doc.get("peer", []) if tuple(p["resolution"]) == res and p.get("roughness") == a), None
            )
            ratio = next(
                (q for q in doc.get("ratios", []) if tuple(q["resolution"]) == res and q["roughness"] == a), None
            )
            cells.append(
                {
                    "resolution": res,
                    "roughness": a,
                    "by": by,
                    "peer": peer,
                    "ratio": ratio,
                    "passes": list(dict.fromkeys(k for m in by.values() for k in m["passes"])),
                }
            )
    return cells


def render_bench_page(doc: dict, title: str = "Bench: the paper's Table 1 on this machine", out_dir=None) -> str:
    """The text of ``bench.html`` for the bench document `doc`; `out_dir` (where the page will
    live) decides which sibling reports the navigation bar links."""
    methods = list(dict.fromkeys(r["method"] for r in doc["rows"]))
    return (
        env()
        .get_template("bench.html.j2")
        .render(
            title=title,
            doc=doc,
            cfg=doc["config"],
            methods=methods,
            cells=_cells(doc),
            paper_citation=PAPER_CITATION,
            scaling_svg=scaling_svg(doc),
            iterations_svg=iterations_svg(doc),
            colours=METHOD_COLOURS,
            nav=nav_html("bench", out_dir or "."),
        )
    )


def write_bench_report(doc: dict, out_dir) -> tuple[Path, Path]:
    """DIR/bench.json and DIR/bench.html, written as one set (:func:`harness.io.atomic.write_set`);
    the hub beside DIR, if there is one, is refreshed."""
    out = Path(out_dir)
    page = render_bench_page(doc, out_dir=out)
    write_set(out, {"bench.json": json.dumps(doc, indent=1, allow_nan=False) + "\n", "bench.html": page})
    refresh_hub(out)
    return out / "bench.json", out / "bench.html"
