"""The HTML report: one self-contained file (inline SVG plots, base64 WebP images, vanilla JS).

:func:`write_report` turns a :class:`harness.compare.Comparison` into
``DIR/index.html`` and ``DIR/results.json``. Each file is written to a
temporary file and renamed into place once everything has been rendered, so a
failed run leaves an existing report as it was.

Everything shown uses one display transform (:func:`harness.metrics.display`)
and the error maps use the fixed scales of :data:`harness.metrics.ERROR_SCALES`,
so pictures compare across methods, scenes and runs. Plots are deterministic
(``svg.hashsalt`` fixed, no date in the metadata).
"""
from __future__ import annotations

import base64
import io
import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from . import metrics
from .atomic import write_set
from .compare import Comparison, jsonable, pareto_front, settings_dict
from .svg import figure_svg

log = logging.getLogger(__name__)

__all__ = ["write_report", "render_html", "PRIMARY", "error_time_svg", "summary_rows", "format_summary"]

#: The error the summary ranks by and the headline plot draws (HDR-safe, perceptual).
PRIMARY = "flip_hdr"

METRIC_LABELS = {"relmse": "relMSE", "flip_hdr": "HDR-FLIP", "flip_ldr": "LDR-FLIP", "ssim": "SSIM",
                 "psnr": "PSNR dB", "delta_e_itp": "ΔE ITP", "nonfinite": "non-finite"}
#: For each metric: True if larger is better.
HIGHER_IS_BETTER = {"ssim": True, "psnr": True}
METHOD_COLOURS = {"sslr": "#1f77b4", "hzct": "#ff7f0e", "ssct": "#2ca02c"}
_EXTRA_COLOURS = ["#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
#: A score within this factor of the reference's own noise floor cannot be told apart from it.
FLOOR_FACTOR = 1.25
#: Scores within this relative difference share a rank.
RANK_TOLERANCE = 0.005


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
    if key == "psnr":
        return f"{v:.2f}"
    if key == "delta_e_itp":
        return f"{v:.2f}"
    if key == "nonfinite":
        return str(int(v))
    return f"{v:.4g}"


def fmt_ms(v) -> str:
    if v is None or v != v:         # no time (NaN: an external method that reported none)
        return "–"
    return f"{v:.3g}" if v < 100 else f"{v:.0f}"


def _colour(name: str, order: list) -> str:
    if name in METHOD_COLOURS:
        return METHOD_COLOURS[name]
    return _EXTRA_COLOURS[order.index(name) % len(_EXTRA_COLOURS)] if name in order else "#000000"


def _case_id(i: int) -> str:
    return f"c{i}"


def _case_title(case) -> str:
    return f"{case.scene} · roughness {case.roughness:g}"


# -- images -------------------------------------------------------------------

def _data_uri(rgb: np.ndarray, lossless: bool = False) -> str:
    from PIL import Image
    buf = io.BytesIO()
    img = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB")
    if lossless:
        img.save(buf, format="WEBP", lossless=True, method=4)
    else:
        img.save(buf, format="WEBP", quality=90, method=4)
    return "data:image/webp;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _to8(img01: np.ndarray) -> np.ndarray:
    return (np.clip(img01, 0, 1) * 255 + 0.5).astype(np.uint8)


def _hatch(shape) -> np.ndarray:
    """The 'not a reflective pixel' pattern: grey diagonal stripes, unlike any colour map."""
    i, j = np.indices(shape)
    stripe = ((i + j) // 3) % 2 == 0
    out = np.empty(shape + (3,), np.uint8)
    out[stripe], out[~stripe] = (92, 92, 92), (56, 56, 56)
    return out


def _map_rgb(values: np.ndarray, kind: str, mask: np.ndarray) -> np.ndarray:
    rgb = metrics.colorize(np.where(mask, values, np.nan), kind)
    rgb[~mask] = _hatch(mask.shape)[~mask]
    return rgb


def _scalar_map_rgb(values: np.ndarray, mask: np.ndarray, vmin: float, vmax: float, cmap: str) -> np.ndarray:
    rgb = metrics.apply_colormap(values, vmin, vmax, cmap)
    rgb[~mask] = _hatch(mask.shape)[~mask]
    return rgb


# -- plots --------------------------------------------------------------------

def _svg(fig) -> str:
    return figure_svg(fig, "ssct-harness")


def colorbar_svg(kind: str) -> str:
    """A horizontal colour bar for an error scale of :data:`harness.metrics.ERROR_SCALES`."""
    import matplotlib
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    if kind == "coverage":
        label, vmin, vmax, cmap = "coverage (fraction of the lobe found on screen)", 0.0, 1.0, "cividis"
    else:
        sc = metrics.ERROR_SCALES[kind]
        label, vmin, vmax, cmap = sc["label"], sc["vmin"], sc["vmax"], sc["cmap"]
    fig = Figure(figsize=(3.6, 0.62))
    ax = fig.add_axes([0.04, 0.55, 0.92, 0.3])
    cb = fig.colorbar(ScalarMappable(Normalize(vmin, vmax), matplotlib.colormaps[cmap]), cax=ax,
                      orientation="horizontal")
    cb.ax.tick_params(labelsize=7)
    cb.set_label(label + ("; values outside are clipped" if kind == "relmse" else ""), fontsize=7)
    return _svg(fig)


def _sweep_points(case, name, key):
    runs = case.sweep.get(name) or []
    return [(r.time_ms["total"], r.metrics[key]) for r in runs]


def across_cases(cases, name: str, key: str = PRIMARY) -> list:
    """One method's sweep summarised over cases: for each setting run in every case,
    (geometric-mean time, mean error, is the default). Settings are matched by value:
    each case's sweep is ordered by its own times."""
    by_case = [{r.settings: r for r in (case.sweep.get(name) or
                                        ([case.runs[name]] if name in case.runs else []))} for case in cases]
    if not by_case:
        return []
    out = []
    for settings in by_case[0]:
        if not all(settings in b for b in by_case[1:]):
            continue
        series = [b[settings] for b in by_case]
        t = math.exp(np.mean([math.log(max(r.time_ms["total"], 1e-9)) for r in series]))
        e = float(np.mean([r.metrics[key] for r in series]))
        out.append((t, e, all(r is c.runs.get(name) for r, c in zip(series, cases))))
    return out


def error_time_svg(comparison: Comparison, key: str = PRIMARY) -> str:
    """The headline figure: error against run time per case (log-x), with each method's
    Pareto front, the oracle's error and the reference noise floor, plus a summary panel
    across cases (mean error against geometric-mean time, per sweep setting)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    cases = comparison.cases
    order = list(comparison.data["config"]["methods"])
    n = len(cases) + (1 if len(cases) > 1 else 0)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(3.3 * cols, 2.75 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False).ravel())
    label = METRIC_LABELS[key]

    def draw(ax, per_method, title, floor=None, oracle=None):
        for name in order:
            pts = [p for p in per_method.get(name) or [] if math.isfinite(p[0])]   # untimed: not on a time axis
            if not pts:
                continue
            pts_t = [p[:2] for p in pts]
            c = _colour(name, order)
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=14, color=c, alpha=0.55, zorder=3)
            front = pareto_front(pts_t)
            ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "-", color=c, lw=1.6,
                    label=name.upper(), zorder=4)
            for p in pts:
                if len(p) > 2 and p[2]:      # the default settings
                    ax.scatter([p[0]], [p[1]], s=46, facecolors="none", edgecolors=c, lw=1.4, zorder=5)
        if oracle is not None:
            ax.axhline(oracle, color="#444", ls=":", lw=1, label="oracle (screen-space limit)")
        if floor is not None:
            ax.axhline(floor, color="#999", ls="--", lw=1, label="reference noise floor")
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("time, ms (log)", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.25)

    for ax, case in zip(axes, cases):
        per = {}
        for name in order:
            runs = case.sweep.get(name) or ([case.runs[name]] if name in case.runs else [])
            default = case.runs.get(name)
            per[name] = [(r.time_ms["total"], r.metrics[key], r is default) for r in runs]
        draw(ax, per, f"{case.scene}, roughness {case.roughness:g}",
             floor=case.noise_metrics[key], oracle=case.oracle_metrics[key])
    if len(cases) > 1:
        ax = axes[len(cases)]
        per = {}
        for name in order:
            pts = across_cases(cases, name, key)
            if pts:
                per[name] = pts
        draw(ax, per, f"all {len(cases)} cases: mean error, geo-mean time",
             floor=float(np.mean([c.noise_metrics[key] for c in cases])),
             oracle=float(np.mean([c.oracle_metrics[key] for c in cases])))
    for ax in axes[n:]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 1.0 + 0.06 / rows))
    fig.tight_layout()
    return _svg(fig)


def cone_steps_svg(case, order: list, key: str = PRIMARY) -> str:
    """Error and time against the number of cone steps (glossy cases with a cone-step sweep)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(6.6, 2.4))
    ax_e, ax_t = fig.subplots(1, 2)
    for name in order:
        runs = case.cone_sweep.get(name)
        if not runs:
            continue
        steps = [r.settings.cone_steps for r in runs]
        c = _colour(name, order)
        ax_e.plot(steps, [r.metrics[key] for r in runs], "o-", color=c, ms=3, lw=1.4, label=name.upper())
        ax_t.plot(steps, [r.time_ms["total"] for r in runs], "o-", color=c, ms=3, lw=1.4, label=name.upper())
        d = case.runs[name]
        ax_e.scatter([d.settings.cone_steps], [d.metrics[key]], s=46, facecolors="none", edgecolors=c, lw=1.4)
    ax_e.axhline(case.noise_metrics[key], color="#999", ls="--", lw=1, label="noise floor")
    for ax, ylabel in ((ax_e, METRIC_LABELS[key]), (ax_t, "time, ms")):
        ax.set_xlabel("cone steps", fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.25)
    ax_e.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    return _svg(fig)


# -- tables -------------------------------------------------------------------

def _ranks(values: dict, higher_better=False, rel_tol: float = 0.0) -> dict:
    """Competition ranks (1 = best). Values within `rel_tol` (relative) of the best value of
    their group share its rank: differences that small are not worth an ordering."""
    items = sorted(values.items(), key=lambda kv: -kv[1] if higher_better else kv[1])
    ranks, lead, r = {}, None, 0
    for i, (k, v) in enumerate(items):
        if lead is None or abs(v - lead) > rel_tol * max(abs(lead), 1e-12):
            r, lead = i + 1, v
        ranks[k] = r
    return ranks


def summary_rows(comparison: Comparison, key: str = PRIMARY) -> dict:
    """The summary, one row per case: each method's error, time and rank, the oracle and the noise
    floor; plus per method the mean rank, mean error and geometric-mean time over the cases."""
    order = list(comparison.data["config"]["methods"])
    rows, acc = [], {m: {"ranks": [], "errors": [], "times": []} for m in order}
    for case in comparison.cases:
        floor = case.noise_metrics[key]
        errs = {m: case.runs[m].metrics[key] for m in order if m in case.runs}
        ranks = _ranks(errs, HIGHER_IS_BETTER.get(key, False), RANK_TOLERANCE)
        cells = []
        for m in order:
            run = case.runs.get(m)
            if run is None:
                cells.append(None)
                continue
            cells.append({"error": run.metrics[key], "relmse": run.metrics["relmse"],
                          "own": run.metrics_vs_oracle[key], "time": run.time_ms["total"],
                          "rank": ranks[m], "at_floor": _at_floor(key, run.metrics[key], floor)})
            acc[m]["ranks"].append(ranks[m])
            acc[m]["errors"].append(run.metrics[key])
            acc[m]["times"].append(max(run.time_ms["total"], 1e-9))
        rows.append({"id": None, "title": _case_title(case), "floor": floor, "oracle": case.oracle_metrics[key],
                     "cells": cells})
    for i, row in enumerate(rows):
        row["id"] = _case_id(i)
    totals = []
    for m in order:
        a = acc[m]
        totals.append({"method": m, "mean_rank": float(np.mean(a["ranks"])) if a["ranks"] else None,
                       "mean_error": float(np.mean(a["errors"])) if a["errors"] else None,
                       "geo_time": float(np.exp(np.mean(np.log(a["times"])))) if a["times"] else None})
    return {"methods": order, "rows": rows, "totals": totals, "key": key, "label": METRIC_LABELS[key],
            "tolerance": RANK_TOLERANCE}


def format_summary(comparison: Comparison, key: str = PRIMARY) -> str:
    """The summary as plain text for the terminal: one line per case."""
    s = summary_rows(comparison, key)
    head = ["case"] + [m.upper() for m in s["methods"]] + ["oracle", "noise floor"]
    lines = [head]
    for row in s["rows"]:
        line = [row["title"]]
        for c in row["cells"]:
            line.append("–" if c is None else f"{fmt(key, c['error'])} {fmt_ms(c['time'])} ms #{c['rank']}")
        lines.append(line + [fmt(key, row["oracle"]), fmt(key, row["floor"])])
    mean = ["mean rank · error · geo-mean ms"]
    for t in s["totals"]:
        mean.append("–" if t["mean_rank"] is None else
                    f"{t['mean_rank']:.2f} · {fmt(key, t['mean_error'])} · {fmt_ms(t['geo_time'])} ms")
    lines.append(mean + ["", ""])
    widths = [max(len(l[i]) for l in lines) for i in range(len(head))]
    out = [f"{s['label']} against the reference (lower is better), median ms per frame, #rank within the case "
           f"(scores within {100 * s['tolerance']:g} % share a rank):"]
    for k, l in enumerate(lines):
        if k in (1, len(lines) - 1):
            out.append("  ".join("-" * w for w in widths))
        out.append("  ".join(v.ljust(w) for v, w in zip(l, widths)).rstrip())
    return "\n".join(out)


# -- the page -----------------------------------------------------------------

#: Labels and colours of the ray path codes in ``diagnostics["path"]``, keyed by the
#: names of ssct.pipeline's PATH_* constants (the codes themselves come from there).
_PATH_STYLE = {"PATH_NONE": ("no ray / nothing found", (24, 24, 24)),
               "PATH_HIZ": ("Hi-Z traversal", (31, 119, 180)),
               "PATH_FALLBACK": ("linear fallback (camera-facing)", (44, 160, 44)),
               "PATH_LINEAR": ("linear march", (255, 127, 14)),
               "PATH_FACING_DROPPED": ("camera-facing, faded out", (214, 39, 40)),
               "PATH_DEGENERATE": ("degenerate ray", (148, 103, 189))}


def _path_styles() -> dict:
    """code -> (label, rgb), from ssct.pipeline's constants."""
    from ssct import pipeline
    return {getattr(pipeline, name): style for name, style in _PATH_STYLE.items() if hasattr(pipeline, name)}


_UNKNOWN_PATH = (255, 255, 255)


def _is_map(v, shape) -> bool:
    return isinstance(v, np.ndarray) and v.shape == shape and v.dtype.kind in "biuf"


def _diagnostics(case, methods, mask) -> dict:
    """What the methods' ``Reflection.diagnostics`` hold, laid out method by method:
    per-pixel maps on one scale per row, the ray paths (categorical), scalars, and
    the camera-facing-ray breakdown when the frame has such rays."""
    diags = {m: case.runs[m].reflection.diagnostics or {} for m in methods}
    shape = mask.shape
    n = max(1, int(np.count_nonzero(mask)))
    keys = sorted({k for d in diags.values() for k, v in d.items() if _is_map(v, shape) and k != "path"})
    rows = []
    for k in keys:
        vals = [np.asarray(diags[m][k], np.float64) for m in methods if k in diags[m]]
        fin = np.concatenate([v[mask & np.isfinite(v)] for v in vals])
        lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
        cells = []
        for m in methods:
            v = diags[m].get(k)
            if not _is_map(v, shape):
                cells.append(None)
                continue
            v = np.asarray(v, np.float64)
            cells.append({"uri": _data_uri(_scalar_map_rgb(v, mask, lo, hi, "viridis"), True),
                          "mean": f"{float(np.nanmean(v[mask])):.3g}"})
        rows.append({"key": k, "range": f"{lo:.4g} (dark) … {hi:.4g} (bright), shared by the row", "cells": cells})

    paths, shares = None, []
    if any(_is_map(d.get("path"), shape) for d in diags.values()):
        cells, used, styles = [], set(), _path_styles()
        for m in methods:
            p = diags[m].get("path")
            if not _is_map(p, shape):
                cells.append(None)
                continue
            p = np.asarray(p).astype(np.int64)
            rgb = np.empty(shape + (3,), np.uint8)
            rgb[:] = _UNKNOWN_PATH
            for code, (_, col) in styles.items():
                rgb[p == code] = col
            rgb[~mask] = _hatch(shape)[~mask]
            cov = np.asarray(case.runs[m].reflection.coverage)
            codes, counts = np.unique(p[mask], return_counts=True)
            used |= set(codes.tolist())
            shares.append({"method": m.upper(), "paths": {int(c): {
                "share": float(k) / n,
                "found": float(np.count_nonzero((p == c) & mask & (cov > 0))) / max(1, int(k))}
                for c, k in zip(codes, counts)}})
            cells.append({"uri": _data_uri(rgb, True)})
        paths = {"cells": cells, "legend": [{"code": c, "label": styles.get(c, (f"path {c}",))[0],
                                             "rgb": "rgb(%d,%d,%d)" % styles.get(c, ("", _UNKNOWN_PATH))[1]}
                                            for c in sorted(used)]}
        for sh in shares:
            sh["cells"] = [sh["paths"].get(c["code"]) for c in paths["legend"]]

    skip = {"method", "compile_ms", "wall_ms", "kernels"}
    scalar_keys = sorted({k for d in diags.values() for k, v in d.items()
                          if k not in skip and not isinstance(v, (np.ndarray, dict))})
    scalars = []
    for k in scalar_keys:
        vals = []
        for m in methods:
            v = diags[m].get(k, "")
            vals.append(", ".join(map(str, v)) if isinstance(v, (list, tuple)) else
                        (f"{v:.6g}" if isinstance(v, float) else str(v)))
        scalars.append({"key": k, "values": vals})

    facing = {m: int(diags[m].get("camera_facing_rays", 0) or 0) for m in methods}
    rays = {m: int(diags[m].get("rays", 0) or 0) for m in methods}
    fallback = None
    if any(facing.values()):
        fallback = {"rows": [{"method": m.upper(), "rays": rays[m], "facing": facing[m],
                              "share": facing[m] / rays[m] if rays[m] else 0.0,
                              "fallback": int(diags[m].get("fallback_rays", 0) or 0)} for m in methods],
                    "paths": shares}
    empty = not (rows or paths or scalars)
    return {"methods": [m.upper() for m in methods], "rows": rows, "paths": paths, "scalars": scalars,
            "fallback": fallback, "empty": empty}


def _case_context(i: int, case, order: list) -> dict:
    mask = case.mask
    refs = case.references
    cid = _case_id(i)
    images = []

    def add(key, title, rgb, lossless=False, note=""):
        images.append({"id": f"{cid}-{key}", "title": title, "uri": _data_uri(rgb, lossless), "note": note})

    if getattr(refs, "full", None) is not None:
        add("full", "path-traced frame (context, 0 EV)", _to8(metrics.display(refs.full, exposure_ev=0.0)))
    add("ref", "reference reflection", _to8(metrics.display(refs.reflection)))
    add("oracle", "oracle (best possible on screen)", _to8(metrics.display(refs.oracle)))
    methods = [m for m in order if m in case.runs]
    for m in methods:
        add(m, m.upper(), _to8(metrics.display(case.runs[m].test)))

    err_rows = []
    for name, test in [("oracle", np.asarray(refs.oracle, np.float32))] + \
                      [(m, case.runs[m].test) for m in methods]:
        maps = metrics.error_maps(test, np.asarray(refs.reflection, np.float32), mask)
        m_scores = case.oracle_metrics if name == "oracle" else case.runs[name].metrics
        err_rows.append({"name": name if name == "oracle" else name.upper(),
                         "flip": _data_uri(_map_rgb(maps["flip_ldr"], "flip_ldr", mask), True),
                         "relmse": _data_uri(_map_rgb(maps["relmse"], "relmse", mask), True),
                         "flip_mean": fmt("flip_ldr", m_scores["flip_ldr"]),
                         "relmse_mean": fmt("relmse", m_scores["relmse"])})
    coverage = []
    for m in methods:
        cov = np.asarray(case.runs[m].reflection.coverage, np.float64)
        coverage.append({"name": m.upper(), "uri": _data_uri(_scalar_map_rgb(cov, mask, 0, 1, "cividis"), True),
                         "mean": float(cov[mask].mean()), "zero": float(np.mean(cov[mask] <= 0))})

    # the score table: methods, then the oracle and the noise floor
    keys = [k for k in metrics.METRIC_KEYS if k != "nonfinite"]
    errs = {m: case.runs[m].metrics[PRIMARY] for m in methods}
    ranks = _ranks(errs, HIGHER_IS_BETTER.get(PRIMARY, False), RANK_TOLERANCE)
    floor = case.noise_metrics
    score_rows = []
    for m in methods:
        r = case.runs[m]
        score_rows.append({"name": m.upper(), "kind": "method", "rank": ranks[m],
                           "cells": [{"v": fmt(k, r.metrics[k]), "floor": fmt(k, floor[k]),
                                      "at_floor": _at_floor(k, r.metrics[k], floor[k])} for k in keys],
                           "own": [fmt(k, r.metrics_vs_oracle[k]) for k in ("flip_hdr", "relmse")],
                           "time": fmt_ms(r.time_ms["total"])})
    score_rows.append({"name": "oracle", "kind": "oracle", "rank": "", "own": ["", ""], "time": "",
                       "cells": [{"v": fmt(k, case.oracle_metrics[k]), "floor": fmt(k, floor[k]),
                                  "at_floor": _at_floor(k, case.oracle_metrics[k], floor[k])} for k in keys]})
    score_rows.append({"name": "noise floor", "kind": "floor", "rank": "", "own": ["", ""], "time": "",
                       "cells": [{"v": fmt(k, floor[k]), "floor": "", "at_floor": False} for k in keys]})

    passes = []
    for m in methods:
        passes += [p for p in case.runs[m].time_ms["passes"] if p not in passes]
    def pass_cell(m, p):
        run = case.runs[m]
        if p not in run.time_ms["passes"]:
            return {"ms": "", "extra": ""}
        d = run.reflection.diagnostics or {}
        extra = []
        if isinstance(d.get("wall_ms"), dict) and p in d["wall_ms"]:
            extra.append(f"wall {fmt_ms(d['wall_ms'][p])}")
        if isinstance(d.get("kernels"), dict) and p in d["kernels"]:
            extra.append(f"{d['kernels'][p]} kernel{'s' if d['kernels'][p] != 1 else ''}")
        return {"ms": fmt_ms(run.time_ms["passes"][p]), "extra": " · ".join(extra)}

    timing = {"methods": [m.upper() for m in methods],
              "rows": [{"pass": p, "cells": [pass_cell(m, p) for m in methods]} for p in passes],
              "total": [fmt_ms(case.runs[m].time_ms["total"]) for m in methods]}

    settings = []
    for m in methods:
        sd = settings_dict(case.runs[m].settings)
        settings.append({"method": m.upper(), "items": [{"k": k, "v": v} for k, v in sd.items()]})

    sweep = []
    for m in methods:
        runs = case.sweep.get(m) or []
        if len(runs) < 2:
            continue
        default = case.runs[m]
        base = settings_dict(default.settings)
        front = set(pareto_front([(r.time_ms["total"], r.metrics[PRIMARY]) for r in runs]))
        sweep.append({"method": m.upper(), "rows": [
            {"settings": ", ".join(f"{k}={v}" for k, v in settings_dict(r.settings).items() if base.get(k) != v)
                         or "(default)",
             "default": r is default, "front": j in front, "time": fmt_ms(r.time_ms["total"]),
             "error": fmt(PRIMARY, r.metrics[PRIMARY]), "relmse": fmt("relmse", r.metrics["relmse"])}
            for j, r in enumerate(runs)]})

    diags = _diagnostics(case, methods, mask)
    cone = cone_steps_svg(case, order) if any(case.cone_sweep.get(m) for m in methods) else ""
    meta = jsonable(getattr(refs, "meta", {}) or {})
    spp = meta.get("spp") if isinstance(meta, dict) else None
    return {"id": cid, "title": _case_title(case), "scene": case.scene, "description": case.description,
            "roughness": case.roughness, "resolution": f"{case.resolution[0]}×{case.resolution[1]}",
            "reflective": float(mask.mean()), "spp": spp, "images": images, "errors": err_rows,
            "coverage": coverage, "scores": score_rows, "timing": timing, "settings": settings,
            "sweep": sweep, "diagnostics": diags, "cone_plot": cone,
            "floor_primary": fmt(PRIMARY, floor[PRIMARY]), "floor_relmse": fmt("relmse", floor["relmse"]),
            "meta": json.dumps(meta, indent=1, sort_keys=True) if meta else ""}


def _at_floor(key, value, floor) -> bool:
    if key in HIGHER_IS_BETTER or value is None or floor is None:
        return False
    return value <= FLOOR_FACTOR * floor


def render_html(comparison: Comparison, title: str = "Screen-space glossy reflections against Mitsuba") -> str:
    """The report as one self-contained HTML string."""
    import jinja2
    env = jinja2.Environment(loader=jinja2.PackageLoader("harness", "templates"),
                             autoescape=jinja2.select_autoescape(["html", "j2"]),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["fmt"] = lambda value, key: fmt(key, value)
    env.filters["fmt_ms"] = fmt_ms
    cfg = comparison.data["config"]
    order = list(cfg["methods"])
    resolutions = sorted({f"{c.resolution[0]}×{c.resolution[1]}" for c in comparison.cases})
    machine = cfg.get("machine") or {}
    loads = [l[0] for l in (machine.get("load_before"), machine.get("load_after")) if l]
    busy = bool(loads and machine.get("cpus") and max(loads) > machine["cpus"])
    ctx = {
        "title": title,
        "busy": busy, "machine": machine, "max_load": max(loads) if loads else None,
        "config": cfg,
        "resolutions": ", ".join(resolutions),
        "primary": PRIMARY, "primary_label": METRIC_LABELS[PRIMARY],
        "metric_keys": [k for k in metrics.METRIC_KEYS if k != "nonfinite"],
        "labels": METRIC_LABELS,
        "summary": summary_rows(comparison),
        "colours": {m: _colour(m, order) for m in order},
        "plot": error_time_svg(comparison) if comparison.cases else "",
        "has_sweep": any(c.sweep for c in comparison.cases),
        "colorbars": {k: colorbar_svg(k) for k in ("flip_ldr", "relmse", "coverage")},
        "cases": [_case_context(i, c, order) for i, c in enumerate(comparison.cases)],
        "formula": metrics.RELMSE_FORMULA,
        "floor_factor": FLOOR_FACTOR,
        "config_json": json.dumps(jsonable(cfg), indent=1, sort_keys=True),
    }
    return env.get_template("report.html.j2").render(**ctx)


def write_report(comparison: Comparison, out_dir, title: str | None = None) -> Path:
    """Write ``out_dir/index.html`` and ``out_dir/results.json``; return the HTML's path.

    Both are rendered in memory first and then written as one set (:func:`harness.atomic.write_set`),
    so an error or a kill at any point leaves an existing report whole.
    """
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    html = render_html(comparison, **({"title": title} if title else {}))
    log.info("report: %d case(s) rendered in %.1f s (%.1f MB)", len(comparison.cases), time.perf_counter() - t0,
             len(html) / 1e6)
    text = comparison.json_text()
    write_set(out_dir, {"results.json": text, "index.html": html})
    return out_dir / "index.html"
