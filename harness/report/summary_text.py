"""The compare summary as plain text for the terminal (``ssct-harness compare`` and ``report``).

By default no line is longer than :data:`TERMINAL_WIDTH` (120) characters: one block per case,
one line per method (total error with its 95 % interval and rank, on-screen error and its rank,
time), then the oracle and the noise floor, and last the means over the cases. ``--wide`` prints
the full table instead: a row per case, a column per method (as wide as the methods make it).
Every number is against the Mitsuba reference; ranks are the scoring's (ties: the difference
interval contains 0, shown as a shared rank)."""

from __future__ import annotations

import textwrap

from harness.report.common import fmt, fmt_interval, fmt_ms, label

#: The widest line :func:`format_summary` prints by default.
TERMINAL_WIDTH = 120


def _legend(s: dict) -> str:
    return (
        f"{s['label']} against the Mitsuba reference (lower is better): total = every reflective pixel, with its 95 % "
        f"interval; on screen = the pixels whose whole lobe is on screen (the method's own fault); #rank within the "
        f"case, a shared rank where the 95 % interval of the difference contains 0; median ms per frame, {s['clock']} times:"
    )


def _table(lines: list, rules: tuple) -> list:
    """Rows of cells as left-aligned columns two spaces apart, a rule of dashes before each row in `rules`."""
    widths = [max(len(l[i]) for l in lines) for i in range(len(lines[0]))]
    out = []
    for k, l in enumerate(lines):
        if k in rules:
            out.append("  ".join("-" * w for w in widths))
        out.append("  ".join(v.ljust(w) for v, w in zip(l, widths)).rstrip())
    return out


def _rank(r) -> str:
    return "–" if r is None else f"#{r}"


def _noise(row: dict) -> str:
    """The reference's two-seed relMSE, flagged when it is over the target."""
    rel = row.get("noise_relmse")
    flag = "" if row["converged"] else " OVER TARGET"
    return "" if rel is None else f"relMSE {rel:.1e}{flag}"


def wide_summary(s: dict) -> str:
    """The full table: a row per case, a column per method."""
    key = s["key"]
    head = ["case"] + [label(m) for m in s["methods"]] + ["oracle", "noise floor"]
    lines = [head]
    for row in s["rows"]:
        line = [row["title"]]
        for c in row["cells"]:
            line.append(
                "–"
                if c is None
                else f"total {fmt(key, c['error'])} {_rank(c['rank'])} · on screen {fmt(key, c['on_screen'])} "
                f"{_rank(c['rank_on_screen'])} · {fmt_ms(c['time'])} ms"
            )
        lines.append(line + [fmt(key, row["oracle"]), f"{fmt(key, row['floor'])} {_noise(row)}".strip()])
    mean = ["mean rank total · on screen · geo-mean ms"]
    for t in s["totals"]:
        on = "–" if t["mean_rank_on_screen"] is None else f"#{t['mean_rank_on_screen']:.2f}"
        mean.append(
            "–"
            if t["mean_rank"] is None
            else f"total #{t['mean_rank']:.2f} · on screen {on} · {fmt_ms(t['geo_time'])} ms"
        )
    lines.append(mean + ["", ""])
    return "\n".join([_legend(s)] + _table(lines, (1, len(lines) - 1)))


def narrow_summary(s: dict) -> str:
    """The summary within :data:`TERMINAL_WIDTH` columns: a block of lines per case, then the means."""
    key = s["key"]
    lines = [["case", "method", "total", "95 % interval", "#", "on screen", "#", f"ms ({s['clock']})"]]
    rules = []
    for row in s["rows"]:
        rules.append(len(lines))
        title = row["title"]
        for c in row["cells"]:
            if c is None:
                continue
            lines.append(
                [
                    title,
                    label(c["method"]),
                    fmt(key, c["error"]),
                    fmt_interval(key, c["interval"]),
                    _rank(c["rank"]),
                    fmt(key, c["on_screen"]),
                    _rank(c["rank_on_screen"]),
                    fmt_ms(c["time"]),
                ]
            )
            title = ""
        lines.append([title, "oracle (diagnostic)", fmt(key, row["oracle"]), "", "", "", "", ""])
        lines.append(["", "noise floor", fmt(key, row["floor"]), _noise(row), "", "", "", ""])
    rules.append(len(lines))
    for t in s["totals"]:
        if t["mean_rank"] is None:
            continue
        on = "–" if t["mean_rank_on_screen"] is None else f"#{t['mean_rank_on_screen']:.2f}"
        lines.append(
            [
                "mean over the cases" if len(lines) == rules[-1] else "",
                label(t["method"]),
                fmt(key, t["mean_error"]),
                "",
                f"#{t['mean_rank']:.2f}",
                fmt(key, t["mean_on_screen"]),
                on,
                fmt_ms(t["geo_time"]) + " (geo-mean)",
            ]
        )
    legend = textwrap.wrap(_legend(s), TERMINAL_WIDTH)
    # a case title or method label longer than the terminal is cut, so that no line wraps
    body = [l if len(l) <= TERMINAL_WIDTH else l[: TERMINAL_WIDTH - 1] + "…" for l in _table(lines, tuple(rules))]
    return "\n".join(legend + body)
