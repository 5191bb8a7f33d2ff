"""The compare report's plots: matplotlib figures as deterministic inline SVG, every point
named with its settings (an SVG ``<title>`` tooltip), the IQR of its timed rounds drawn as a
horizontal bar where results.json keeps one (``time_ms.q1``/``q3``), axes with units and "lower is better",
ticks readable at the size the page shows them, a method's presets dashed in its colour."""

from __future__ import annotations

import math

import numpy as np

from harness.io.labels import roughness_label
from harness.report.common import METRIC_LABELS, colour, fmt, label, method_order, style
from harness.report.layers import MAP_SCALES
from harness.report.svg import figure_svg
from harness.scoring.compare import RANK_METRIC, pareto_front, settings_dict

PRIMARY = RANK_METRIC
TICK = 9
AXIS = 10


class Tips:
    """Collects tooltips: ``tip(artist, text)`` gives the artist a gid whose SVG group gets a
    ``<title>`` (see :func:`harness.report.svg.figure_svg`)."""

    def __init__(self, prefix: str = "tip"):
        self.prefix, self.titles = prefix, {}

    def __call__(self, artist, text: str):
        gid = f"{self.prefix}{len(self.titles)}"
        artist.set_gid(gid)
        self.titles[gid] = text
        return artist


def _settings_text(settings, base=None) -> str:
    d = settings_dict(settings)
    if base is not None:
        changed = {k: v for k, v in d.items() if base.get(k) != v}
        return ", ".join(f"{k}={v}" for k, v in changed.items()) or "default settings"
    return ", ".join(f"{k}={v}" for k, v in d.items())


def colorbar_svg(kind: str) -> str:
    """A horizontal colour bar for a map scale of :data:`harness.report.layers.MAP_SCALES`."""
    import matplotlib  # deferred: matplotlib is slow to import
    from matplotlib.cm import ScalarMappable  # deferred: matplotlib is slow to import
    from matplotlib.colors import Normalize  # deferred: matplotlib is slow to import
    from matplotlib.figure import Figure  # deferred: matplotlib is slow to import

    if kind == "coverage":
        lab, vmin, vmax, cmap = "coverage (fraction of the lobe found on screen)", 0.0, 1.0, "cividis"
    else:
        sc = MAP_SCALES[kind]
        lab, vmin, vmax, cmap = sc["label"], sc["vmin"], sc["vmax"], sc["cmap"]
    fig = Figure(figsize=(3.4, 0.66))
    ax = fig.add_axes([0.04, 0.58, 0.92, 0.28])
    cb = fig.colorbar(
        ScalarMappable(Normalize(vmin, vmax), matplotlib.colormaps[cmap]), cax=ax, orientation="horizontal"
    )
    if MAP_SCALES.get(kind, {}).get("log10"):
        ticks = np.arange(math.ceil(vmin), math.floor(vmax) + 1)
        cb.set_ticks(ticks)
        cb.set_ticklabels([f"1e{int(t)}" if t else "1" for t in ticks])
    cb.ax.tick_params(labelsize=8)
    cb.set_label(lab + ("; clipped outside" if kind == "relmse" else ""), fontsize=8)
    return figure_svg(fig, "ssct-harness")


def iqr(time_ms: dict) -> tuple[float, float] | None:
    """The interquartile range ``(q1, q3)`` of a point's timed rounds, from ``time_ms.q1`` and
    ``time_ms.q3``; None when the run kept no spread (an older results.json, an external result)."""
    q1, q3 = time_ms.get("q1"), time_ms.get("q3")
    if q1 is None or q3 is None or not (math.isfinite(q1) and math.isfinite(q3)):
        return None
    return float(q1), float(q3)


def _geo(values) -> float:
    return math.exp(np.mean([math.log(max(v, 1e-9)) for v in values]))


def across_cases(cases, name: str, key: str = PRIMARY) -> list:
    """One method's sweep summarised over cases: for each setting run in every case,
    (geometric-mean time, mean error, is the default, settings, IQR), the IQR being the
    geometric means of the cases' q1 and q3 (None unless every case kept them). Settings are
    matched by value: each case's sweep is ordered by its own times."""
    by_case = [
        {r.settings: r for r in (case.sweep.get(name) or ([case.runs[name]] if name in case.runs else []))}
        for case in cases
    ]
    if not by_case:
        return []
    out = []
    for settings in by_case[0]:
        if not all(settings in b for b in by_case[1:]):
            continue
        series = [b[settings] for b in by_case]
        t = _geo(r.time_ms["total"] for r in series)
        e = float(np.mean([r.metrics[key] for r in series]))
        spreads = [iqr(r.time_ms) for r in series]
        spread = None if None in spreads else (_geo(q[0] for q in spreads), _geo(q[1] for q in spreads))
        out.append((t, e, all(r is c.runs.get(name) for r, c in zip(series, cases)), settings, spread))
    return out


def _log_axis(ax):
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # deferred: matplotlib is slow to import

    ax.set_xscale("log")
    lo, hi = ax.get_xlim()
    subs = (1.0, 2.0, 5.0) if hi / max(lo, 1e-12) > 4 else (1.0, 1.5, 2.0, 3.0, 5.0, 7.0)
    ax.xaxis.set_major_locator(LogLocator(subs=subs))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _draw_panel(ax, per_method, title, ctx, floor=None, oracle=None):
    """One panel of the error-against-time figure: every method's points (tooltips), its Pareto
    front and default ring, the oracle and noise-floor lines. ``ctx`` is (method order, metric key,
    the figure's tooltip collector)."""
    order, key, tip = ctx
    lab = METRIC_LABELS[key]
    for k, name in enumerate(order):
        _draw_method(ax, name, k, per_method.get(name) or [], title, ctx)
    if oracle is not None:
        tip(
            ax.axhline(oracle, color="#333", ls=(0, (1, 1.5)), lw=1.3, label="oracle (screen-space limit)"),
            f"oracle: {fmt(key, oracle)} {lab} (the masked oracle: the limit of an estimator that counts what it misses as 0)",
        )
    if floor is not None:
        tip(
            ax.axhline(floor, color="#999", ls="--", lw=1, label="reference noise floor"),
            f"reference noise floor: {fmt(key, floor)} {lab}",
        )
    _log_axis(ax)
    ax.set_title(title, fontsize=AXIS)
    ax.set_xlabel("time per frame, ms (log scale)", fontsize=AXIS)
    ax.set_ylabel(f"{lab} vs reference\n(lower is better)", fontsize=AXIS)
    ax.tick_params(labelsize=TICK)
    ax.grid(True, which="both", alpha=0.25)


def _draw_method(ax, name, k, points, title, ctx) -> None:
    """One method's points, Pareto front (thinner for each later method, presets dashed) and default ring."""
    order, key, tip = ctx
    lab = METRIC_LABELS[key]
    pts = [p for p in points if math.isfinite(p[0])]  # untimed: not on a time axis
    if not pts:
        return
    c = colour(name, order)
    ls, marker = style(name, order)
    base = settings_dict(next((p[3] for p in pts if p[2]), pts[0][3]))
    for p in pts:
        dot = ax.scatter([p[0]], [p[1]], s=20, color=c, alpha=0.6, marker=marker, zorder=3)
        spread = p[4] if len(p) > 4 else None
        if spread is not None:  # the IQR of its timed rounds, as a horizontal bar
            lo, hi = min(spread[0], p[0]), max(spread[1], p[0])
            ax.errorbar(
                [p[0]],
                [p[1]],
                xerr=[[p[0] - lo], [hi - p[0]]],
                fmt="none",
                ecolor=c,
                alpha=0.55,
                lw=1,
                capsize=2,
                zorder=2,
            )
        tip(
            dot,
            f"{label(name)}, {title}: {_settings_text(p[3], base)}; {fmt(key, p[1])} {lab}, "
            f"{p[0]:.3g} ms"
            + (f" (IQR {spread[0]:.3g}–{spread[1]:.3g})" if spread else "")
            + (" (default)" if p[2] else ""),
        )
    front = pareto_front([p[:2] for p in pts])
    # each later method draws thinner on top of the earlier ones, presets dashed: equal fronts
    # (HZCT and SSCT often are) stay visible as a line inside a line
    lw = max(1.0, 3.4 - 0.7 * k)
    (line,) = ax.plot(
        [pts[i][0] for i in front],
        [pts[i][1] for i in front],
        ls,
        color=c,
        lw=lw,
        label=label(name),
        zorder=4 + k * 0.01,
        alpha=0.9,
    )
    tip(line, f"{label(name)}: Pareto front, {len(front)} of {len(pts)} settings")
    for p in pts:
        if p[2]:  # the default settings
            ring = ax.scatter([p[0]], [p[1]], s=70, facecolors="none", edgecolors=c, lw=1.6, marker=marker, zorder=5)
            tip(ring, f"{label(name)} default settings: {fmt(key, p[1])} {lab}, {p[0]:.3g} ms")


def error_time_svg(comparison, key: str = PRIMARY) -> str:
    """The headline figure: error against run time per case (log-x), with each method's
    Pareto front, the oracle's error and the reference noise floor, plus a summary panel
    across cases (mean error against geometric-mean time, per sweep setting). Every point's
    tooltip names the method, the case, its settings, its time and its error."""
    from matplotlib.figure import Figure  # deferred: matplotlib is slow to import

    cases = comparison.cases
    order = method_order(comparison.data["config"]["methods"])
    n = len(cases) + (1 if len(cases) > 1 else 0)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.1 * cols, 3.2 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False).ravel())
    tip = Tips()

    for ax, case in zip(axes, cases):
        per = {}
        for name in order:
            runs = case.sweep.get(name) or ([case.runs[name]] if name in case.runs else [])
            default = case.runs.get(name)
            per[name] = [(r.time_ms["total"], r.metrics[key], r is default, r.settings, iqr(r.time_ms)) for r in runs]
        _draw_panel(
            ax,
            per,
            f"{case.scene}, roughness {roughness_label(case.roughness)}",
            (order, key, tip),
            floor=case.noise_metrics[key],
            oracle=case.oracle_metrics[key],
        )
    if len(cases) > 1:
        ax = axes[len(cases)]
        per = {name: pts for name in order if (pts := across_cases(cases, name, key))}
        _draw_panel(
            ax,
            per,
            f"all {len(cases)} cases: mean error, geo-mean time",
            (order, key, tip),
            floor=float(np.mean([c.noise_metrics[key] for c in cases])),
            oracle=float(np.mean([c.oracle_metrics[key] for c in cases])),
        )
    for ax in axes[n:]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.tight_layout()
    # the legend stands on the figure's top edge, above the first row of panel titles (which
    # tight_layout keeps inside the figure); the SVG's tight bounding box takes it in
    fig.legend(
        handles,
        labels,
        loc="lower center",
        ncol=min(len(labels), 5),
        fontsize=AXIS,
        frameon=False,
        bbox_to_anchor=(0.5, 1.0),
    )
    return figure_svg(fig, "ssct-harness", tip.titles)


def cone_steps_svg(case, order: list, key: str = PRIMARY) -> str:
    """Error and time against the number of cone steps (glossy cases with a cone-step sweep)."""
    from matplotlib.figure import Figure  # deferred: matplotlib is slow to import

    order = method_order(order)
    fig = Figure(figsize=(7.2, 2.7))
    ax_e, ax_t = fig.subplots(1, 2)
    tip = Tips("cone")
    for name in order:
        runs = case.cone_sweep.get(name)
        if not runs:
            continue
        steps = [r.settings.cone_steps for r in runs]
        c = colour(name, order)
        ls, marker = style(name, order)
        ax_e.plot(steps, [r.metrics[key] for r in runs], ls, marker=marker, color=c, ms=4, lw=1.5, label=label(name))
        ax_t.plot(
            steps, [r.time_ms["total"] for r in runs], ls, marker=marker, color=c, ms=4, lw=1.5, label=label(name)
        )
        for r in runs:
            tip(
                ax_e.scatter([r.settings.cone_steps], [r.metrics[key]], s=1, color=c),
                f"{label(name)}, cone_steps={r.settings.cone_steps}: {fmt(key, r.metrics[key])} {METRIC_LABELS[key]}",
            )
            tip(
                ax_t.scatter([r.settings.cone_steps], [r.time_ms["total"]], s=1, color=c),
                f"{label(name)}, cone_steps={r.settings.cone_steps}: {r.time_ms['total']:.3g} ms",
            )
        d = case.runs[name]
        ax_e.scatter([d.settings.cone_steps], [d.metrics[key]], s=60, facecolors="none", edgecolors=c, lw=1.4)
    ax_e.axhline(case.noise_metrics[key], color="#999", ls="--", lw=1, label="noise floor")
    for ax, ylabel in (
        (ax_e, f"{METRIC_LABELS[key]} vs reference\n(lower is better)"),
        (ax_t, "time per frame, ms\n(lower is better)"),
    ):
        ax.set_xlabel("cone steps", fontsize=AXIS)
        ax.set_ylabel(ylabel, fontsize=AXIS)
        ax.tick_params(labelsize=TICK)
        ax.grid(True, alpha=0.25)
    ax_e.legend(fontsize=8, frameon=False)
    fig.tight_layout()
    return figure_svg(fig, "ssct-harness", tip.titles)
