"""The compare report: ``DIR/index.html`` (summary, error against time, configuration), one
page per case (``DIR/<scene>-r<roughness>.html``: the viewer, scores, maps, diagnostics, timing)
and ``DIR/results.json``. Every page is one self-contained offline file.

:func:`write_compare_report` renders every page in memory first, then writes the case pages,
``results.json`` and last ``index.html``, each through a temporary file renamed into place,
so a failed run leaves an existing report as it was.

Everything shown uses one display transform (:func:`harness.scoring.display.display`; the viewer
applies it in the browser, with an exposure control) and the error maps use the fixed scales
of :data:`harness.report.layers.MAP_SCALES`, so pictures compare across methods, scenes and
runs. Plots are deterministic (``svg.hashsalt`` fixed, no date in the metadata).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from harness.io.atomic import write_set
from harness.io.jsonable import jsonable
from harness.io.labels import roughness_label
from harness.io.method_names import is_variant
from harness.report.budget import budget_context
from harness.report.case_viewer import case_diagnostics, case_viewer, data_uri, scalar_map_rgb
from harness.report.common import (
    HIGHER_IS_BETTER,
    METRIC_LABELS,
    colour,
    env,
    fmt,
    fmt_interval,
    fmt_ms,
    label,
    method_groups,
    method_order,
    nav_html,
    slug,
)
from harness.report.plots import colorbar_svg, cone_steps_svg, error_time_svg
from harness.report.runinfo import clock, fetches_per_pixel, fmt_per_px, machine_context, result_index
from harness.report.summary_text import narrow_summary, wide_summary
from harness.scoring import metrics
from harness.scoring.compare import NOISE_TARGET, RANK_METRIC, Comparison, pareto_front, settings_dict
from harness.scoring.verdict import CLASSES, OFF_SCREEN_SPLIT

log = logging.getLogger(__name__)

#: The error the summary ranks by and the headline plot draws (HDR-safe, perceptual).
PRIMARY = RANK_METRIC
#: A score within this factor of the reference's own noise floor cannot be told apart from it.
FLOOR_FACTOR = 1.25


def _case_title(case) -> str:
    return f"{case.scene} · roughness {roughness_label(case.roughness)}"


def case_files(cases) -> list:
    """The file name of each case's page: ``<scene>-r<roughness>.html``, made unique."""
    out, seen = [], set()
    for i, c in enumerate(cases):
        name = f"{slug(c.scene)}-r{roughness_label(c.roughness)}"
        if name in seen or name == "index":
            name = f"{name}-{i + 1}"
        seen.add(name)
        out.append(name + ".html")
    return out


def _at_floor(key, value, floor) -> bool:
    if key in HIGHER_IS_BETTER or value is None or floor is None:
        return False
    return value <= FLOOR_FACTOR * floor


# -- the summary ----------------------------------------------------------------


def _methods(comparison) -> list:
    return method_order(comparison.data["config"]["methods"])


def _fractions(case) -> dict:
    """{class: its share of the case's reflective pixels}; {} for a case scored without classes."""
    return (case.truth.fractions() if case.truth is not None else None) or {}


def _summary_cell(m: str, run, fetches_px, floor) -> dict:
    """One method's summary cell on one case: total and on-screen error, the interval, both ranks
    (the scoring's), time, fetches per reflective pixel."""
    rank, rank_on = run.rank or (None, None)
    return {
        "method": m,
        "fetches_px": fmt_per_px(fetches_px),
        "error": run.metrics[PRIMARY],
        "interval": (run.score.interval or {}).get(PRIMARY) if run.score is not None else None,
        "relmse": run.metrics["relmse"],
        "on_screen": run.on_screen(PRIMARY),
        "time": run.time_ms["total"],
        "rank": rank,
        "rank_on_screen": rank_on,
        "at_floor": _at_floor(PRIMARY, run.metrics[PRIMARY], floor),
    }


def summary_rows(comparison: Comparison) -> dict:
    """The summary, one row per case: each method's total error (against the reference) with its
    interval and rank, its on-screen error and that rank (both ranks from the scoring, ties by the
    difference interval), and its time; the oracle (a diagnostic) and the noise floor with the
    reference's convergence; plus per method the mean ranks, mean errors and geo-mean time."""
    key = PRIMARY
    order = _methods(comparison)
    index = result_index(comparison.data)
    rows, acc = [], {m: {"rank_on": [], "rank": [], "on": [], "error": [], "times": []} for m in order}
    for i, case in enumerate(comparison.cases):
        reflective = int(np.count_nonzero(case.mask))
        floor = case.noise_metrics[key]
        cells = []
        for m in order:
            run = case.runs.get(m)
            if run is None:
                cells.append(None)
                continue
            entry = index.get((case.scene, case.roughness, tuple(case.resolution), m))
            cell = _summary_cell(m, run, fetches_per_pixel(entry, run, reflective), floor)
            cells.append(cell)
            a = acc[m]
            for field, v in (("rank", cell["rank"]), ("rank_on", cell["rank_on_screen"]), ("error", cell["error"])):
                if v is not None:
                    a[field].append(v)
            if cell["on_screen"] is not None:
                a["on"].append(cell["on_screen"])
            a["times"].append(max(run.time_ms["total"], 1e-9))
        rows.append(
            {
                "id": f"c{i}",
                "title": _case_title(case),
                "floor": floor,
                "noise_relmse": case.noise_metrics.get("relmse"),
                "converged": case.noise_metrics.get("converged", True),
                "oracle": case.oracle_metrics[key],
                "fractions": _fractions(case),
                "cells": cells,
            }
        )
    totals = []
    for m in order:
        a = acc[m]
        mean = lambda v: float(np.mean(v)) if v else None
        totals.append(
            {
                "method": m,
                "mean_rank_on_screen": mean(a["rank_on"]),
                "mean_rank": mean(a["rank"]),
                "mean_on_screen": mean(a["on"]),
                "mean_error": mean(a["error"]),
                "geo_time": float(np.exp(np.mean(np.log(a["times"])))) if a["times"] else None,
            }
        )
    return {
        "methods": order,
        "groups": method_groups(order),
        "rows": rows,
        "totals": totals,
        "key": key,
        "label": METRIC_LABELS[key],
        "noise_target": NOISE_TARGET,
        "clock": clock(comparison.data["config"])["name"],
    }


def format_summary(comparison: Comparison, wide: bool = False) -> str:
    """The summary as plain text for the terminal: within 120 columns (a block per case), or with
    `wide` the full table, one line per case (:mod:`harness.report.summary_text`)."""
    s = summary_rows(comparison)
    return wide_summary(s) if wide else narrow_summary(s)


def _meta_rows(meta, prefix="") -> list:
    """Reference metadata as (key, value) rows: nested keys joined with '.', absolute paths
    shortened to their last part (a report names no folder of the machine it ran on)."""
    rows = []
    if isinstance(meta, dict):
        for k in sorted(meta):
            rows += _meta_rows(meta[k], f"{prefix}{k}.")
        return rows
    v = meta
    if isinstance(v, (list, tuple)):
        v = ", ".join(str(x) for x in v)
    elif isinstance(v, float):
        v = f"{v:.6g}"
    v = str(v)
    if os.path.isabs(v) and ("/" in v or "\\" in v):
        v = "…/" + Path(v).name
    return [{"k": prefix[:-1], "v": v}]


def _coverage_maps(case, methods: list) -> list[dict]:
    """Each method's coverage map (an image) with its mean and the share of zero coverage."""
    out = []
    for m in methods:
        cov = np.asarray(case.runs[m].reflection.coverage, np.float64)
        out.append(
            {
                "name": label(m),
                "uri": data_uri(scalar_map_rgb(cov, case.mask, 0, 1, "cividis"), True),
                "mean": float(cov[case.mask].mean()),
                "zero": float(np.mean(cov[case.mask] <= 0)),
            }
        )
    return out


#: How a class is named in the tables.
CLASS_NAMES = {
    "on_screen": "on screen",
    "partial": "partial",
    "off_screen": "off screen",
    "leaves_scene": "off: leaves the scene",
    "hidden": "off: hidden",
}


def class_keys(fractions: dict | None) -> tuple:
    """The classes a case's tables show: CLASSES, and the split of *off screen* where the case has
    it (a scene with a distant emitter)."""
    return CLASSES + tuple(k for k in OFF_SCREEN_SPLIT if fractions and k in fractions)


def _class_cells(score, keys) -> list:
    """A score's HDR-FLIP in each class of `keys` as table cells (– for an empty class)."""
    classes = (score.classes if score is not None else None) or {}
    out = []
    for k in keys:
        c = classes.get(k) or {}
        v = (c.get("metrics") or {}).get(PRIMARY)
        iv = (c.get("interval") or {}).get(PRIMARY)
        out.append({"v": fmt(PRIMARY, v), "iv": _iv_text(PRIMARY, iv)})
    return out


def _iv_text(key: str, iv) -> str:
    return f"95 % interval {fmt_interval(key, iv)}" if iv else ""


def _score_rows(case, methods: list, index: dict, keys_cls: tuple) -> tuple[list[dict], list[dict], dict]:
    """The score table: the methods' rows (ranks from the scoring, HDR-FLIP per class, every
    metric in total, time, fetches per reflective pixel), the oracles' rows (diagnostics) and the
    noise floor's; `index`: results.json's entries (:func:`harness.report.runinfo.result_index`)."""
    keys = [k for k in metrics.METRIC_KEYS if k != "nonfinite"]
    floor = case.noise_metrics
    reflective = int(np.count_nonzero(case.mask))
    rows = []
    for m in methods:
        r = case.runs[m]
        entry = index.get((case.scene, case.roughness, tuple(case.resolution), m))
        rank, rank_on = r.rank or (None, None)
        iv = r.score.interval if r.score is not None else {}
        rows.append(
            {
                "name": label(m),
                "method": m,
                "kind": "method",
                "rank": rank,
                "rank_on_screen": rank_on,
                "classes": _class_cells(r.score, keys_cls),
                "cells": [
                    {
                        "v": fmt(k, r.metrics[k]),
                        "iv": _iv_text(k, iv.get(k)),
                        "at_floor": _at_floor(k, r.metrics[k], floor[k]),
                    }
                    for k in keys
                ],
                "time": fmt_ms(r.time_ms["total"]),
                "fetches_px": fmt_per_px(fetches_per_pixel(entry, r, reflective)),
            }
        )
    diagnostics = []
    for name, score in (case.diagnostic_scores or {}).items():
        diagnostics.append(
            {
                "name": name,
                "kind": "oracle",
                "classes": _class_cells(score, keys_cls),
                "cells": [{"v": fmt(k, score.metrics.get(k)), "iv": "", "at_floor": False} for k in keys],
            }
        )
    floor_row = {
        "name": "noise floor",
        "kind": "floor",
        "cells": [{"v": fmt(k, floor.get(k)), "iv": "", "at_floor": False} for k in keys],
    }
    return rows, diagnostics, floor_row


def _without_fallback(case, methods: list, keys_cls: tuple) -> list:
    """Rows of each method's sweep point that is its default with ``fallback='none'`` (run only
    where the case has something to fall back to): the screen's own share of the answer."""
    rows = []
    for m in methods:
        default = case.runs[m].settings
        if getattr(default, "fallback", "none") == "none":
            continue
        for r in case.sweep.get(m, []):
            if r.settings == dataclasses.replace(default, fallback="none"):
                rows.append(
                    {
                        "name": f"{label(m)} · no fallback",
                        "total": fmt(PRIMARY, r.metrics.get(PRIMARY)),
                        "rank": None,
                        "rank_on_screen": None,
                        "classes": _class_cells(r.score, keys_cls),
                    }
                )
    return rows


def _class_table(score_rows: list, diagnostic_rows: list, fractions: dict, extra: list = ()) -> dict | None:
    """The class errors beside the case's image: each method's total and per-class HDR-FLIP with
    both ranks, the methods without their fallback (`extra`, unranked), then the oracles; None
    without classes."""
    if not fractions:
        return None
    at = [k for k in metrics.METRIC_KEYS if k != "nonfinite"].index(PRIMARY)
    row = lambda r: {
        "name": r["name"],
        "total": r["cells"][at]["v"],
        "rank": r.get("rank"),
        "rank_on_screen": r.get("rank_on_screen"),
        "classes": r["classes"],
    }
    rows = [*map(row, score_rows), *extra, *map(row, diagnostic_rows)]
    return {
        "label": METRIC_LABELS[PRIMARY],
        "fractions": [{"name": CLASS_NAMES[k], "f": fractions[k]} for k in class_keys(fractions)],
        "class_names": [CLASS_NAMES[k] for k in class_keys(fractions)],
        "rows": rows,
    }


def _pass_cell(run, p: str) -> dict:
    """One method's time of one pass (with its wall time and kernel count when it reports them)."""
    if p not in run.time_ms["passes"]:
        return {"ms": "", "extra": ""}
    d = run.reflection.diagnostics or {}
    extra = []
    if isinstance(d.get("wall_ms"), dict) and p in d["wall_ms"]:
        extra.append(f"wall {fmt_ms(d['wall_ms'][p])}")
    if isinstance(d.get("kernels"), dict) and p in d["kernels"]:
        extra.append(f"{d['kernels'][p]} kernel{'s' if d['kernels'][p] != 1 else ''}")
    return {"ms": fmt_ms(run.time_ms["passes"][p]), "extra": " · ".join(extra)}


def _timing(case, methods: list) -> dict:
    """The per-pass timing table: every pass any method ran, in order of first appearance."""
    passes = []
    for m in methods:
        passes += [p for p in case.runs[m].time_ms["passes"] if p not in passes]
    return {
        "methods": [label(m) for m in methods],
        "rows": [{"pass": p, "cells": [_pass_cell(case.runs[m], p) for m in methods]} for p in passes],
        "total": [fmt_ms(case.runs[m].time_ms["total"]) for m in methods],
    }


def _settings_rows(case, methods: list) -> list[dict]:
    """One row per settings field any method has: each method's value."""
    all_keys = []
    for m in methods:
        all_keys += [k for k in settings_dict(case.runs[m].settings) if k not in all_keys]
    return [{"k": k, "values": [settings_dict(case.runs[m].settings).get(k, "") for m in methods]} for k in all_keys]


def _sweep_tables(case, methods: list) -> list[dict]:
    """Each swept method's runs: the settings that differ from its defaults, time and error, and
    whether the run is on the time-error Pareto front."""
    sweep = []
    for m in methods:
        runs = case.sweep.get(m) or []
        if len(runs) < 2:
            continue
        default = case.runs[m]
        base = settings_dict(default.settings)
        front = set(pareto_front([(r.time_ms["total"], r.metrics[PRIMARY]) for r in runs]))
        sweep.append(
            {
                "method": label(m),
                "rows": [
                    {
                        "settings": ", ".join(
                            f"{k}={v}" for k, v in settings_dict(r.settings).items() if base.get(k) != v
                        ),
                        "default": r is default,
                        "front": j in front,
                        "time": fmt_ms(r.time_ms["total"]),
                        "error": fmt(PRIMARY, r.metrics[PRIMARY]),
                        "relmse": fmt("relmse", r.metrics["relmse"]),
                    }
                    for j, r in enumerate(runs)
                ],
            }
        )
    return sweep


def _case_context(i: int, case, order: list, index: dict) -> dict:
    """Everything ``compare_case.html.j2`` shows of case `i` (methods in `order`; `index`:
    results.json's entries)."""
    mask = case.mask
    cid = f"c{i}"
    methods = [m for m in order if m in case.runs]
    fractions = _fractions(case)
    score_rows, diagnostic_rows, floor_row = _score_rows(case, methods, index, class_keys(fractions))
    floor = case.noise_metrics
    cone = cone_steps_svg(case, order) if any(case.cone_sweep.get(m) for m in methods) else ""
    meta = jsonable(getattr(case.references, "meta", {}) or {})
    spp = meta.get("spp") if isinstance(meta, dict) else None
    adaptive = meta.get("adaptive") if isinstance(meta, dict) else None
    refined = adaptive if isinstance(adaptive, dict) and adaptive.get("rounds") else None  # extra samples given
    return {
        "id": cid,
        "title": _case_title(case),
        "scene": case.scene,
        "description": case.description,
        "roughness": case.roughness,
        "resolution": f"{case.resolution[0]}×{case.resolution[1]}",
        "reflective": float(mask.mean()),
        "spp": spp,
        "refined": refined,
        "viewer": dict(
            case_viewer(cid, case, methods),
            classes=_class_table(
                score_rows, diagnostic_rows, fractions, _without_fallback(case, methods, class_keys(fractions))
            ),
        ),
        "coverage": _coverage_maps(case, methods),
        "scores": score_rows,
        "diagnostic_rows": diagnostic_rows,
        "floor_row": floor_row,
        "fractions": [{"name": CLASS_NAMES[k], "f": fractions.get(k)} for k in class_keys(fractions)]
        if fractions
        else [],
        "class_names": [CLASS_NAMES[k] for k in class_keys(fractions)],
        "noise": {
            "relmse": floor.get("relmse"),
            "target": floor.get("target", NOISE_TARGET),
            "converged": floor.get("converged", True),
        },
        "timing": _timing(case, methods),
        "settings": _settings_rows(case, methods),
        "settings_methods": [label(m) for m in methods],
        "sweep": _sweep_tables(case, methods),
        "diagnostics": case_diagnostics(case, methods, mask),
        "cone_plot": cone,
        "floor_primary": fmt(PRIMARY, floor[PRIMARY]),
        "floor_relmse": fmt("relmse", floor["relmse"]),
        "meta": _meta_rows(meta) if meta else [],
    }


def _common(comparison: Comparison, title: str, out_dir) -> dict:
    cfg = comparison.data["config"]
    order = _methods(comparison)
    resolutions = sorted({f"{c.resolution[0]}×{c.resolution[1]}" for c in comparison.cases})
    machine = cfg.get("machine") or {}
    loads = [l[0] for l in (machine.get("load_before"), machine.get("load_after")) if l]
    busy = bool(loads and machine.get("cpus") and max(loads) > machine["cpus"])
    files = case_files(comparison.cases)
    return {
        "title": title,
        "busy": busy,
        "machine": machine,
        "max_load": max(loads) if loads else None,
        "run_machine": machine_context(cfg),
        "clock": clock(cfg),
        "config": cfg,
        "resolutions": ", ".join(resolutions),
        "primary": PRIMARY,
        "primary_label": METRIC_LABELS[PRIMARY],
        "metric_keys": [k for k in metrics.METRIC_KEYS if k != "nonfinite"],
        "labels": METRIC_LABELS,
        "colours": {m: colour(m, order) for m in order},
        "presets": {m: is_variant(m) for m in order},  # drawn dashed: a preset or a method at other knobs
        "floor_factor": FLOOR_FACTOR,
        "case_links": [
            {"href": f, "title": _case_title(c), "short": f"{c.scene} r{roughness_label(c.roughness)}"}
            for f, c in zip(files, comparison.cases)
        ],
        "out_dir": out_dir,
    }


def _nav(ctx, current_href=None, hub=None) -> str:
    extra = [("index.html#summary", "summary", current_href is None), ("index.html#budget", "budget", False)]
    extra += [("index.html#tradeoff", "error vs time", False)]
    extra += [(c["href"], c["short"], c["href"] == current_href) for c in ctx["case_links"]]
    return nav_html("compare", ctx["out_dir"] or Path("."), extra, hub)


def render_compare_pages(
    comparison: Comparison,
    title: str = "Screen-space glossy reflections against Mitsuba",
    out_dir=None,
    cases: bool = True,
    hub: bool | None = None,
) -> dict:
    """Every page of the report: {file name: HTML}, ``index.html`` included (only it when not
    `cases`). `out_dir` (where the pages will be written) only decides which sibling reports the
    navigation links; `hub` says whether a hub will be in its parent (None: if one is there now)."""
    e = env()
    ctx = _common(comparison, title, out_dir)
    order = _methods(comparison)
    pages = {}
    index = result_index(comparison.data)
    for i, (case, link) in enumerate(zip(comparison.cases, ctx["case_links"])):
        if not cases:
            break
        pages[link["href"]] = e.get_template("compare_case.html.j2").render(
            nav=_nav(ctx, link["href"], hub),
            c=_case_context(i, case, order, index),
            colorbars={k: colorbar_svg(k) for k in ("flip_hdr", "relmse", "coverage")},
            **ctx,
        )
    summary = summary_rows(comparison)
    for row, link in zip(summary["rows"], ctx["case_links"]):
        row["href"] = link["href"]
    pages["index.html"] = e.get_template("compare_index.html.j2").render(
        nav=_nav(ctx, None, hub),
        summary=summary,
        plot=error_time_svg(comparison) if comparison.cases else "",
        has_sweep=any(c.sweep for c in comparison.cases),
        budget=budget_context(comparison.data),
        formula=metrics.RELMSE_FORMULA,
        config_json=json.dumps(jsonable(ctx["config"]), indent=1, sort_keys=True),
        **ctx,
    )
    return pages


def render_compare_index(comparison: Comparison, title: str = "Screen-space glossy reflections against Mitsuba") -> str:
    """The compare report's ``index.html`` (summary, error against time, configuration) as a string."""
    return render_compare_pages(comparison, title, cases=False)["index.html"]


def write_compare_report(comparison: Comparison, out_dir, title: str | None = None, hub: bool | None = None) -> Path:
    """Write ``out_dir/index.html``, one page per case and ``out_dir/results.json``; return the
    index's path. Everything is rendered in memory first and then written as one set
    (:func:`harness.io.atomic.write_set`), so an error or a kill at any point leaves an existing
    report whole."""
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    pages = render_compare_pages(comparison, **({"title": title} if title else {}), out_dir=out_dir, hub=hub)
    log.info(
        "report: %d case(s) rendered in %.1f s (%.1f MB)",
        len(comparison.cases),
        time.perf_counter() - t0,
        sum(len(h) for h in pages.values()) / 1e6,
    )
    text = comparison.json_text()
    write_set(out_dir, {**pages, "results.json": text})
    return out_dir / "index.html"
