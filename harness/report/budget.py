"""The budget view on a page (``templates/_budget.html.j2``, on the compare summary and the hub):
the fronts across every method and setting over all cases (on-screen and total error against time
and against fetches per reflective pixel) as one deterministic inline SVG, every point with a hover
title naming its method and settings, the budget answer that leads the pages (:func:`budget_answer`:
per budget the best setting by total error and whether it is separated from the next beyond the
noise) and the "best at budget" tables, all from the results.json
document's ``budget`` (:func:`harness.scoring.budget.budget_view`; computed here for a document
written before it existed)."""

from __future__ import annotations

from harness.report.common import METRIC_LABELS, colour, fmt, fmt_interval, fmt_ms, label, method_order, style
from harness.report.plots import Tips
from harness.report.runinfo import clock
from harness.report.svg import figure_svg
from harness.scoring.budget import ERRORS, budget_view
from harness.scoring.compare import RANK_METRIC

#: The panels' x axes: (point field, axis label, unit in the tables and tooltips).
COSTS = {
    "time": ("time_ms", "time per frame, ms (geo-mean over cases, log scale)", "ms"),
    "fetches": ("fetches_per_pixel", "texel fetches per reflective pixel (geo-mean, log scale)", "fetches/px"),
}
#: Both errors (harness.scoring.budget.ERRORS) are against the Mitsuba reference.
ERROR_TITLES = {
    "on_screen": "on-screen error (pixels whose lobe is on screen)",
    "total": "total error (every reflective pixel)",
}


def settings_text(changed) -> str:
    """A point's settings as the page names them: what differs from its method's defaults."""
    if changed is None:
        return ""
    return ", ".join(f"{k}={v}" for k, v in changed.items()) or "default settings"


def _cost_text(cost: str, v) -> str:
    if v is None:
        return "–"
    return fmt_ms(v) if cost == "time" else f"{v:.3g}"


def point_title(p: dict, key: str) -> str:
    """A point's hover title: method, settings, both errors, time (with its IQR) and fetches."""
    lab = METRIC_LABELS.get(key, key)
    iqr = f" (IQR {fmt_ms(p['q1'])}–{fmt_ms(p['q3'])})" if p.get("q1") is not None and p.get("q3") is not None else ""
    return (
        f"{label(p['method'])}, {settings_text(p.get('changed'))}: on screen {fmt(key, p['on_screen'])}, total "
        f"{fmt(key, p['total'])} {lab}; {fmt_ms(p['time_ms'])} ms{iqr}; "
        f"{_cost_text('fetches', p.get('fetches_per_pixel'))} fetches/px"
    )


def _log_x(ax) -> None:
    """A log x axis labelled at 1, 2 and 5 of each decade (plain numbers), minor ticks unlabelled."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # deferred: matplotlib is slow to import

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _panel(ax, b: dict, cost: str, err: str, ctx) -> None:
    """One panel: every point (hover titles; IQR bars on time), the front (black line), and on
    the time panels the budgets (dotted)."""
    order, tip = ctx
    field, xlabel, unit = COSTS[cost]
    key, points = b["metric"], b["points"]
    for p in points:
        if p[field] is None or p[err] is None:
            continue
        c = colour(p["method"], order)
        marker = style(p["method"], order)[1]
        if cost == "time" and p.get("q1") is not None and p.get("q3") is not None:
            ax.plot([p["q1"], p["q3"]], [p[err]] * 2, color=c, lw=0.8, alpha=0.5, zorder=2)
        size = 46 if p["kind"] != "sweep" else 18
        dot = ax.scatter([p[field]], [p[err]], s=size, color=c, marker=marker, alpha=0.75, zorder=3, lw=0)
        tip(dot, point_title(p, key))
    front = b[cost]["fronts"][err]
    if front:
        xs, ys = [points[i][field] for i in front], [points[i][err] for i in front]
        (line,) = ax.plot(xs, ys, "-", color="#111", lw=1.4, zorder=4, label="front (all methods)")
        tip(line, f"front of {ERROR_TITLES[err]} against {unit}: {len(front)} of {len(points)} settings")
        ax.scatter(xs, ys, s=60, facecolors="none", edgecolors="#111", lw=1.1, zorder=5)
    for row in b[cost]["rows"][::2] if cost == "time" else []:
        tip(
            ax.axvline(row["budget_ms"], color="#888", ls=":", lw=0.9, zorder=1),
            f"budget {row['factor']:g}× the fastest default: {fmt_ms(row['budget_ms'])} ms",
        )
        ax.text(
            row["budget_ms"] * 1.03,
            0.98,
            f"{row['factor']:g}×",
            transform=ax.get_xaxis_transform(),
            fontsize=7,
            color="#666",
            ha="left",
            va="top",
        )
    _log_x(ax)
    ax.set_xlabel(xlabel, fontsize=9)
    ax.set_ylabel(f"mean {METRIC_LABELS.get(key, key)}, {err}\n(lower is better)", fontsize=9)
    ax.set_title(f"{ERROR_TITLES[err]} against {unit}", fontsize=10)
    ax.tick_params(labelsize=8)
    ax.grid(True, which="both", alpha=0.25)


def budget_svg(b: dict, order: list) -> str:
    """The cross-method fronts over all cases: on-screen and total error (columns) against time and,
    when the document has work counters, against fetches per pixel (rows); "" when no point has
    either."""
    from matplotlib.figure import Figure  # deferred: matplotlib is slow to import
    from matplotlib.lines import Line2D  # deferred: matplotlib is slow to import

    costs = [c for c in COSTS if any(p[COSTS[c][0]] is not None for p in b["points"])]
    if not costs:  # nothing timed or counted (an untimed external method): no figure
        return ""
    fig = Figure(figsize=(12.4, 3.4 * len(costs) + 0.4))
    axes = fig.subplots(len(costs), 2, squeeze=False)
    tip = Tips("budget")
    for row, cost in zip(axes, costs):
        for ax, err in zip(row, ERRORS):
            _panel(ax, b, cost, err, (order, tip))
    shown = [m for m in order if any(p["method"] == m for p in b["points"])]
    handles = [
        Line2D([], [], color=colour(m, order), marker=style(m, order)[1], ls="", label=label(m)) for m in shown
    ] + [Line2D([], [], color="#111", lw=1.4, label="front (all methods)")]
    fig.legend(handles=handles, loc="upper center", ncol=min(len(handles), 5), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.5 / fig.get_figheight()))
    return figure_svg(fig, "ssct-harness-budget", tip.titles)


def _versus(row: dict, key: str) -> dict:
    """How a pick stands against the runner-up: {"mark": "≈" (inside the noise), ">" (separated)
    or "" (no runner-up, or no interval), "text": the runner-up and the difference interval}."""
    nxt, iv = row.get("next"), row.get("difference")
    if not nxt:
        return {"mark": "", "text": "the only setting that fits"}
    who = f"{label(nxt['method'])} ({settings_text(nxt.get('changed'))})"
    if row.get("separated") is None:
        return {"mark": "", "text": f"next: {who}; no interval in this document"}
    span = fmt_interval(key, iv)
    if row["separated"]:
        return {"mark": ">", "text": f"beats the next, {who}, beyond the noise: difference {span}"}
    return {"mark": "≈", "text": f"ties with the next, {who}: difference {span} contains 0"}


def _pick(row: dict, cost: str, key: str) -> dict | None:
    if row["method"] is None:
        return None
    return {
        "method": label(row["method"]),
        "settings": settings_text(row.get("changed")),
        "on_screen": fmt(key, row["on_screen"]),
        "total": fmt(key, row["total"]),
        "time": fmt_ms(row["time_ms"]),
        "fetches": _cost_text("fetches", row["fetches_per_pixel"]),
        "versus": _versus(row, key),
    }


def budget_answer(b: dict) -> list:
    """The answer the pages lead with: per time budget, the setting with the lowest mean total
    error that fits it, whether it is separated from the runner-up beyond the noise, and its
    time; [] without a time base."""
    t = b.get("time") or {}
    if not t.get("base"):
        return []
    out = []
    for row in t["rows"]:
        if row["by"] != "total":
            continue
        out.append(
            {
                "factor": f"{row['factor']:g}×",
                "budget": fmt_ms(row["budget_ms"]),
                "pick": _pick(row, "time", b["metric"]),
                "note": row.get("note"),
            }
        )
    return out


def budget_tables(b: dict) -> list:
    """The "best at budget" tables, one per currency that has a base: each row a budget with the
    pick by on-screen error and the pick by total error (None: nothing fits, with the note)."""
    out = []
    for cost, (_, _, unit) in COSTS.items():
        t = b.get(cost) or {}
        if not t.get("base"):
            continue
        bkey = "budget_ms" if cost == "time" else "budget_fetches"
        rows = []
        for on, total in zip(t["rows"][::2], t["rows"][1::2]):
            rows.append(
                {
                    "factor": f"{on['factor']:g}×",
                    "budget": _cost_text(cost, on[bkey]),
                    "on_screen": _pick(on, cost, b["metric"]),
                    "total": _pick(total, cost, b["metric"]),
                    "notes": (on.get("note"), total.get("note")),  # where nothing fits, per column
                }
            )
        base = t["base"]
        out.append(
            {
                "cost": cost,
                "unit": unit,
                "base": f"{label(base['method'])} at {_cost_text(cost, base[COSTS[cost][0]])} {unit}",
                "rows": rows,
            }
        )
    return out


def case_fronts(b: dict) -> list:
    """Each case's fronts as text for the page's "fronts per case" table: {"title", "fronts":
    [[(method label, settings, cost text, error text), ...] for each (cost, error) shown]}."""
    key, out = b["metric"], []
    costs = [c for c in COSTS if any(c_["fronts"][c][e] for c_ in b.get("per_case") or [] for e in ERRORS)]
    for c in b.get("per_case") or []:
        fronts = []
        for cost in costs:
            field = COSTS[cost][0]
            for err in ERRORS:
                fronts.append(
                    [
                        (
                            label(p["method"]),
                            settings_text(p.get("changed")),
                            f"{_cost_text(cost, p[field])} {COSTS[cost][2]}",
                            fmt(key, p[err]),
                        )
                        for p in (c["points"][i] for i in c["fronts"][cost][err])
                    ]
                )
        rough = c["roughness"]
        title = f"{c['scene']} · roughness {rough:g}" if isinstance(rough, (int, float)) else f"{c['scene']} · {rough}"
        out.append({"title": title, "fronts": fronts})
    heads = [f"{ERROR_TITLES[e].split(' (')[0]} against {COSTS[c][2]}" for c in costs for e in ERRORS]
    return [{"heads": heads, "rows": out}] if out else []


def budget_context(doc: dict) -> dict | None:
    """What ``_budget.html.j2`` shows of a results.json document: the figure, the tables, the
    metric and the case count; None for a document without results."""
    if not doc or not doc.get("results"):
        return None
    b = doc.get("budget")
    if not b:  # a results.json written before the budget view: computed from its entries
        try:
            b = budget_view(doc, RANK_METRIC)
        except (KeyError, TypeError, ValueError, AttributeError):  # a foreign document: no view, the rest stays
            return None
    order = method_order(dict.fromkeys(p["method"] for p in b["points"]))
    return {
        "metric": b["metric"],
        "metric_label": METRIC_LABELS.get(b["metric"], b["metric"]),
        "cases": b["cases"],
        "settings": len(b["points"]),
        "svg": budget_svg(b, order) if b["points"] else "",
        "tables": budget_tables(b),
        "answer": budget_answer(b),
        "clock": clock(doc.get("config") or {}),
        "has_fetches": bool((b.get("fetches") or {}).get("base")),
        "has_spread": any(p.get("q1") is not None for p in b["points"]),
        "per_case": case_fronts(b),
    }
