"""The compare summary as plain text for the terminal (``ssct-harness compare`` and ``report``).

By default no line is longer than :data:`TERMINAL_WIDTH` (120) characters: one block per case,
one line per method (own error and its rank, total error and its rank, time), then the oracle
and the noise floor, and last the means over the cases. ``--wide`` prints the full table
instead: a row per case, a column per method (as wide as the methods make it)."""

from __future__ import annotations

import textwrap

from harness.report.common import fmt, fmt_ms, label

#: The widest line :func:`format_summary` prints by default.
TERMINAL_WIDTH = 120


def _legend(s: dict) -> str:
    return (
        f"{s['label']} (lower is better): own = against its screen-space limit (the method's own error), total = against the "
        f"reference; #rank within the case (scores within {100 * s['tolerance']:g} % share a rank); median ms "
        f"per frame:"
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


def wide_summary(s: dict) -> str:
    """The full table: a row per case, a column per method (the pre-#20 terminal summary)."""
    key = s["key"]
    head = ["case"] + [label(m) for m in s["methods"]] + ["oracle", "noise floor"]
    lines = [head]
    for row in s["rows"]:
        line = [row["title"]]
        for c in row["cells"]:
            line.append(
                "–"
                if c is None
                else f"own {fmt(key, c['own'])} #{c['rank_own']} · total {fmt(key, c['error'])} #{c['rank']} · "
                f"{fmt_ms(c['time'])} ms"
            )
        lines.append(line + [fmt(key, row["oracle"]), fmt(key, row["floor"])])
    mean = ["mean rank own · total · geo-mean ms"]
    for t in s["totals"]:
        mean.append(
            "–"
            if t["mean_rank"] is None
            else f"own #{t['mean_rank_own']:.2f} · total #{t['mean_rank']:.2f} · {fmt_ms(t['geo_time'])} ms"
        )
    lines.append(mean + ["", ""])
    return "\n".join([_legend(s)] + _table(lines, (1, len(lines) - 1)))


def narrow_summary(s: dict) -> str:
    """The summary within :data:`TERMINAL_WIDTH` columns: a block of lines per case, then the means."""
    key = s["key"]
    lines = [["case", "method", "own", "#", "total", "#", "ms"]]
    rules = []
    for row in s["rows"]:
        rules.append(len(lines))
        title = row["title"]
        for c in row["cells"]:
            if c is None:
                continue
            own, tot = fmt(key, c["own"]), fmt(key, c["error"])
            rank_own, rank = f"#{c['rank_own']}", f"#{c['rank']}"
            lines.append([title, label(c["method"]), own, rank_own, tot, rank, fmt_ms(c["time"])])
            title = ""
        lines.append([title, "oracle", "", "", fmt(key, row["oracle"]), "", ""])
        lines.append(["", "noise floor", "", "", fmt(key, row["floor"]), "", ""])
    rules.append(len(lines))
    for t in s["totals"]:
        if t["mean_rank"] is None:
            continue
        lines.append(
            [
                "mean over the cases" if len(lines) == rules[-1] else "",
                label(t["method"]),
                fmt(key, t["mean_own"]),
                f"#{t['mean_rank_own']:.2f}",
                fmt(key, t["mean_error"]),
                f"#{t['mean_rank']:.2f}",
                fmt_ms(t["geo_time"]) + " (geo-mean)",
            ]
        )
    legend = textwrap.wrap(_legend(s), TERMINAL_WIDTH)
    # a case title or method label longer than the terminal is cut, so that no line wraps
    body = [l if len(l) <= TERMINAL_WIDTH else l[: TERMINAL_WIDTH - 1] + "…" for l in _table(lines, tuple(rules))]
    return "\n".join(legend + body)
