"""The temporal page (``temporal.html``) of a temporal document
(:func:`harness.suites.temporal.evaluate`): the summary table, the frames as a flip-book with
per-pixel temporal error maps, and the per-frame plots (also written as ``temporal.svg``).
:func:`write_temporal_report` writes ``temporal.json``, ``temporal.svg`` and ``temporal.html``
as one set."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.io.atomic import write_set
from harness.io.jsonable import jsonable
from harness.report import layers as L
from harness.report.common import METHOD_COLOURS, env, label, nav_html, slug
from harness.report.hub import refresh_hub
from harness.report.plots import colorbar_svg
from harness.report.svg import figure_svg
from harness.suites.temporal import ACCUMULATED_SUFFIX, SEEDED_SUFFIX, series_rows, temporal_error_map

__all__ = ["render_temporal_svg", "render_temporal_page", "write_temporal_report"]

#: The colour of each series' base name on the plots: the methods' (:data:`METHOD_COLOURS`), the
#: oracle's and the reference noise's; any other series takes the next ``tab10`` colour.
SERIES_COLOURS = {**METHOD_COLOURS, "oracle": "#7f7f7f", "reference noise": "#bbbbbb"}


def render_temporal_svg(doc: dict) -> str:
    """Three panels: temporal error per transition, relMSE and LDR-FLIP per frame (inline SVG)."""
    import matplotlib  # deferred: matplotlib is slow to import
    from matplotlib.figure import Figure  # deferred: matplotlib is slow to import

    n = doc["config"]["frames"]
    fig = Figure(figsize=(11, 3.4))
    axes = fig.subplots(1, 3)
    panels = [
        ("temporal error |dI - dR|", lambda s: s["temporal"]["error"], range(1, n)),
        ("relMSE per frame", lambda s: s["per_frame"]["relmse"], range(n)),
        ("LDR-FLIP per frame", lambda s: s["per_frame"]["flip_ldr"], range(n)),
    ]
    titles = {}
    for ax, (title, get, xs) in zip(axes, panels):
        for i, (name, s, ls) in enumerate(series_rows(doc)):
            ys = [np.nan if v is None else v for v in get(s)]
            base = name.removesuffix(SEEDED_SUFFIX).removesuffix(ACCUMULATED_SUFFIX)
            colour = SERIES_COLOURS.get(base, matplotlib.colormaps["tab10"](i % 10))
            # earlier series wider, so an equal later one stays visible inside it
            ax.plot(
                list(xs),
                ys,
                ls,
                marker="os^dv"[i % 5],
                ms=4 if i == 0 else 3,
                label=name,
                mfc="none" if i % 2 else None,
                color=colour,
                lw=max(0.8, 2.6 - 0.5 * i),
            )
            for x, y in zip(xs, ys):
                if np.isfinite(y):
                    dot = ax.scatter([x], [y], s=12, color=colour, alpha=0.01)
                    gid = f"temporal{len(titles)}"
                    dot.set_gid(gid)
                    titles[gid] = (
                        f"{name}, {'frame' if 'per frame' in title else 'transition to frame'} {x}: {title.split(' per')[0]} {y:.4g}"
                    )
        ax.set_title(title + " (lower is better)", fontsize=10)
        ax.set_xlabel("frame" if "per frame" in title else "transition t-1 -> t", fontsize=10)
        ax.tick_params(labelsize=9)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return figure_svg(fig, "ssct-harness-temporal", titles)


def _row_label(name: str, doc: dict) -> str:
    """A row's display name: the method's label, with the accumulation suffix kept."""
    for suffix in (SEEDED_SUFFIX, ACCUMULATED_SUFFIX):
        if name.endswith(suffix) and name[: -len(suffix)] in doc["methods"]:
            return label(name[: -len(suffix)]) + suffix
    return label(name) if name in doc["methods"] else name


def _f(v, digits=4) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}g}"


def _viewer(doc: dict, images: Mapping) -> dict:
    """The frames and the per-pixel temporal error maps as the viewer's layers."""
    masks = images["mask"]
    refs = images["reference"]
    n = len(refs)
    H, W = np.asarray(masks[0]).shape
    subjects = ["reference"]
    for m in doc["methods"]:
        subjects += [k for k in (m, f"{m}:seeded", f"{m}:accumulated") if k in images]
    subjects += ["oracle"] if "oracle" in images else []
    tails = {":seeded": SEEDED_SUFFIX, ":accumulated": ACCUMULATED_SUFFIX}
    layers, rows, flip, maps = [], [], [], []
    union = np.any(np.asarray(masks, bool), axis=0)
    for subj in subjects:
        base, _, tail = subj.partition(":")
        title = "reference" if subj in ("reference", "oracle") else label(base) + tails.get(":" + tail, "")
        ids = []
        for k, img in enumerate(images[subj]):
            lid = f"t-{slug(subj)}-{k}"
            layers.append({"id": lid, "title": f"{title} · frame {k}", "kind": "hdr", "data": L.half_layer(img)})
            ids.append(lid)
        flip += ids
        mid = None
        if subj != "reference":
            mid = f"t-{slug(subj)}-temporal"
            err = temporal_error_map(images[subj], refs, masks)
            layers.append(
                {
                    "id": mid,
                    "title": f"{title if subj != 'oracle' else 'oracle'} · temporal error",
                    "kind": "map",
                    "map": "temporal",
                    "data": L.map_layer(err, "temporal", union & np.isfinite(err)),
                }
            )
            maps.append(mid)
        rows.append({"name": "oracle" if subj == "oracle" else title, "cells": [ids[0], ids[-1], mid]})
    flip += maps
    data = {
        **L.viewer_json(W, H, ("temporal",)),
        "a": flip[0],
        "b": f"t-{slug(subjects[1])}-0" if len(subjects) > 1 else flip[0],
        "flip": flip,
        "layers": layers,
    }
    titles = {l["id"]: l["title"] for l in layers}
    return {
        "id": "t-viewer",
        "json": json.dumps(data, separators=(",", ":")),
        "rows": rows,
        "ev": data["ev"],
        "flip_exposures": data["flip_exposures"],
        "flip": [{"id": f, "title": titles[f], "n": k + 1} for k, f in enumerate(flip)],
        "options": [{"id": l["id"], "title": l["title"]} for l in layers],
        "readout": {"head": ["first frame R G B", f"last frame (frame {n - 1}) R G B", "temporal error"], "rows": rows},
        "note": "Temporal error: |dI − dR| on the display transform, averaged over the transitions.",
    }


def render_temporal_page(doc: dict, svg: str | None = None, images: Mapping | None = None, out_dir=None) -> str:
    """The text of ``temporal.html``: the summary table, the frames as a flip-book with per-pixel
    temporal error maps (when `images`, from :func:`harness.suites.temporal.evaluate`, are given)
    and the per-frame plots (`svg`, :func:`render_temporal_svg` when None)."""
    svg = render_temporal_svg(doc) if svg is None else svg
    cfg = doc["config"]
    path = cfg.get("path", {})
    rows = []
    for name, s, _ in series_rows(doc):
        sm = s["summary"]
        te, rm, fl = sm["temporal_error"], sm["relmse"], sm["flip_ldr"]
        fh = sm.get("flip_hdr") or {"mean": None, "std": None}
        cov = sm.get("coverage", {}).get("mean") if sm.get("coverage") else None
        used = (sm.get("history_used") or {}).get("mean")
        rows.append(
            {
                "name": _row_label(name, doc),
                "cells": [
                    _f(te["mean"]),
                    _f(te["max"]),
                    _f(te["std"]),
                    _f(sm["change_ratio"], 3),
                    f"{_f(rm['mean'])} ± {_f(rm['std'], 2)}",
                    f"{_f(fh['mean'])} ± {_f(fh['std'], 2)}",
                    f"{_f(fl['mean'])} ± {_f(fl['std'], 2)}",
                    _f(cov, 3),
                    _f(used, 3),
                ],
            }
        )
    W, H = cfg["resolution"]
    desc = ", ".join(
        f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in path.items() if k not in ("pivot", "axis")
    )
    v = _viewer(doc, images) if images else None
    return (
        env()
        .get_template("temporal.html.j2")
        .render(
            page_title="ssct temporal stability",
            nav=nav_html("temporal", out_dir or "."),
            cfg=cfg,
            W=W,
            H=H,
            desc=desc,
            rows=rows,
            v=v,
            svg=svg,
            acc=cfg.get("accumulation"),
            colorbar=colorbar_svg("temporal") if v else "",
        )
    )


def write_temporal_report(doc: dict, out_dir, images: Mapping | None = None) -> tuple[Path, Path]:
    """Write ``temporal.json``, ``temporal.svg`` and ``temporal.html`` into ``out_dir`` as one set
    (:func:`harness.io.atomic.write_set`); `images` (filled by :func:`harness.suites.temporal.evaluate`)
    puts the frames and temporal error maps on the page. The hub beside it, if any, is refreshed."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise HarnessError(f"--out {str(out)!r} exists and is not a folder")
    svg = render_temporal_svg(doc)
    write_set(
        out,
        {
            "temporal.json": json.dumps(jsonable(doc), indent=1, allow_nan=False) + "\n",
            "temporal.svg": svg,
            "temporal.html": render_temporal_page(doc, svg, images, out),
        },
    )
    refresh_hub(out)
    return out / "temporal.json", out / "temporal.html"
