"""The bench's speed goals (docs/performance.md): each a limit on the worst cell's ratio
of minima of a bench run's rows (:func:`harness.suites.bench.run_bench`), checked and reported as
met, missed or not measured.

Each timed goal also reports ``round_median``: per cell the median over the rounds of the ratio
of the two runs one round made (a round runs every cell and method once, so its two runs met the
same spell of a shared machine), the worst cell's. It is steadier than the ratio of minima, whose
two minima may come from different rounds; the verdict stays on the minima, as the goals are
stated.
"""

from __future__ import annotations

import statistics

__all__ = [
    "SSCT_OVER_HZCT_LIMIT",
    "SSLR_OVER_PRESET_LIMIT",
    "PER_PIXEL_GROWTH_LIMIT",
    "HZCT_OVER_PEER_LIMIT",
    "SCALING_METHODS",
    "targets",
]


def _target(name, limit, vals, detail, round_vals=None):
    """A target row: the worst (largest) of `vals` against `limit`; None when nothing was measured.
    `round_vals`: the cells' medians of per-round ratios (timed goals), reported as
    ``round_median`` (their worst; None where no cell has per-round runs)."""
    v = max(vals) if vals else None
    row = {
        "name": name,
        "limit": limit,
        "measured": v,
        "detail": detail,
        "met": (v <= limit) if v is not None else None,
    }
    if round_vals is not None:
        row["round_median"] = max(round_vals) if round_vals else None
    return row


def _round_median(num: dict, den: dict, scale: float = 1.0) -> float | None:
    """Median over the rounds of ``num``'s run over ``den``'s in the same round (``runs_ms``, in
    round order), times `scale`; None without per-round runs of both."""
    a, b = num.get("runs_ms") or [], den.get("runs_ms") or []
    ratios = [x / y * scale for x, y in zip(a, b) if y]
    return statistics.median(ratios) if ratios and len(a) == len(b) else None


#: The speed goals (docs/performance.md): each a limit on the worst cell's ratio of
#: minima (the minimum is the run least disturbed by the rest of a shared machine).
SSCT_OVER_HZCT_LIMIT = 1.3  #: SSCT's whole effect over HZCT's (the paper's Table 1: 1.06-1.36)
SSLR_OVER_PRESET_LIMIT = 1.5  #: the corrected SSLR over the published one
PER_PIXEL_GROWTH_LIMIT = 1.2  #: time per pixel at the largest resolution over the smallest
HZCT_OVER_PEER_LIMIT = 1.5  #: HZCT's whole effect over Mitsuba's ray cast of the same rays
SCALING_METHODS = ("ssct", "hzct", "sslr", "sssr")


def _cell_pairs(rows: list[dict], num: str, den: str) -> list[tuple[dict, dict]]:
    """(``num``'s row, ``den``'s row) in every cell (resolution, roughness) that timed both."""
    by = {(tuple(r["resolution"]), r["roughness"], r["method"]): r for r in rows}
    cells = dict.fromkeys((c[0], c[1]) for c in by)
    return [
        (by[(*c, num)], by[(*c, den)])
        for c in cells
        if (*c, num) in by and (*c, den) in by and by[(*c, den)].get("min_ms")
    ]


def _min_ratios(rows: list[dict], num: str, den: str) -> list[float]:
    """``num``'s min_ms over ``den``'s in every cell (resolution, roughness) that timed both."""
    return [a["min_ms"] / b["min_ms"] for a, b in _cell_pairs(rows, num, den)]


def _round_ratios(rows: list[dict], num: str, den: str) -> list[float]:
    """Per cell that timed both, the median of per-round ratios (:func:`_round_median`)."""
    return [v for a, b in _cell_pairs(rows, num, den) if (v := _round_median(a, b)) is not None]


def _growth_pairs(rows: list[dict], method: str, measured) -> list[tuple[dict, dict]]:
    """Per roughness: (the row at the smallest resolution, the row at the largest) among the rows
    where ``measured(row)`` is non-zero."""
    out = []
    for rough in dict.fromkeys(r["roughness"] for r in rows if r["method"] == method):
        rs = sorted(
            (r for r in rows if r["method"] == method and r["roughness"] == rough and measured(r)),
            key=lambda r: r["resolution"][0] * r["resolution"][1],
        )
        if len(rs) >= 2 and rs[0]["resolution"] != rs[-1]["resolution"]:
            out.append((rs[0], rs[-1]))
    return out


def _growth(rows: list[dict], method: str, per_pixel) -> list[float]:
    """Per roughness: ``per_pixel(row)`` at the largest resolution over that at the smallest
    (rows where it is 0 or missing left out)."""
    return [per_pixel(big) / per_pixel(small) for small, big in _growth_pairs(rows, method, per_pixel)]


def _pixels(row: dict) -> int:
    return row["resolution"][0] * row["resolution"][1]


def _per_pixel_growth(rows: list[dict], method: str) -> list[float]:
    """Per roughness: min_ms per pixel at the largest resolution over that at the smallest."""
    return _growth(rows, method, lambda r: r.get("min_ms") and r["min_ms"] / _pixels(r))


def _per_pixel_round_growth(rows: list[dict], method: str) -> list[float]:
    """Per roughness: the median over the rounds of the same growth from one round's two runs."""
    pairs = _growth_pairs(rows, method, lambda r: r.get("min_ms"))
    return [v for a, b in pairs if (v := _round_median(b, a, _pixels(a) / _pixels(b))) is not None]


def _work_growth(rows: list[dict], method: str) -> list[float]:
    """Per roughness: fetches per reflective pixel (``ssct.work``, exact and the same on every
    run) at the largest resolution over that at the smallest: the algorithm's own growth, which
    the time's growth adds the machine's caches to."""
    return _growth(rows, method, lambda r: r.get("fetches_per_reflective_pixel"))


def _peer_pairs(rows: list[dict], peers: list[dict], method: str) -> list[tuple[dict, dict]]:
    """(``method``'s row, the peer's) at the largest resolution the peer ran, every roughness."""
    timed = [p for p in peers if p.get("min_ms")]
    if not timed:
        return []
    largest = max((tuple(p["resolution"]) for p in timed), key=lambda r: r[0] * r[1])
    by = {(tuple(r["resolution"]), r["roughness"]): r for r in rows if r["method"] == method}
    return [
        (by[(largest, p["roughness"])], p)
        for p in timed
        if tuple(p["resolution"]) == largest and (largest, p["roughness"]) in by
    ]


def _over_peer(rows: list[dict], peers: list[dict], method: str) -> list[float]:
    """``method``'s min_ms over the peer's at the largest resolution the peer ran, every roughness."""
    return [r["min_ms"] / p["min_ms"] for r, p in _peer_pairs(rows, peers, method)]


def _over_peer_rounds(rows: list[dict], peers: list[dict], method: str) -> list[float]:
    """The same cells' medians of per-round ratios (the peer runs in each round too)."""
    return [v for r, p in _peer_pairs(rows, peers, method) if (v := _round_median(r, p)) is not None]


def targets(rows: list[dict], peers: list[dict] | None = None) -> list[dict]:
    """The speed goals, each checked against this run's rows (None: not measured, e.g. a method
    or the peer left out): the worst cell's ratio of minima against the goal's limit, and for the
    timed goals ``round_median``, the worst cell's median of per-round ratios."""
    out = [
        _target(
            f"SSCT at most {SSCT_OVER_HZCT_LIMIT}x HZCT (defaults)",
            SSCT_OVER_HZCT_LIMIT,
            _min_ratios(rows, "ssct", "hzct"),
            "worst ssct / hzct over every resolution and roughness, ratio of minima",
            _round_ratios(rows, "ssct", "hzct"),
        ),
        _target(
            f"SSLR at most {SSLR_OVER_PRESET_LIMIT}x sslr@paper",
            SSLR_OVER_PRESET_LIMIT,
            _min_ratios(rows, "sslr", "sslr@paper"),
            "worst sslr / sslr@paper over every resolution and roughness, ratio of minima",
            _round_ratios(rows, "sslr", "sslr@paper"),
        ),
    ]
    for m in SCALING_METHODS:
        out.append(
            _target(
                f"{m.upper()} time per pixel at the largest resolution within {PER_PIXEL_GROWTH_LIMIT}x of the smallest",
                PER_PIXEL_GROWTH_LIMIT,
                _per_pixel_growth(rows, m),
                "worst over roughness, minima",
                _per_pixel_round_growth(rows, m),
            )
        )
        out.append(
            _target(
                f"{m.upper()} fetches per pixel at the largest resolution within {PER_PIXEL_GROWTH_LIMIT}x of the smallest",
                PER_PIXEL_GROWTH_LIMIT,
                _work_growth(rows, m),
                "worst over roughness; work counters (ssct.work): exact, the same on every run and machine",
            )
        )
    out.append(
        _target(
            f"HZCT's whole effect at most {HZCT_OVER_PEER_LIMIT}x Mitsuba's ray cast of the same rays",
            HZCT_OVER_PEER_LIMIT,
            _over_peer(rows, peers or [], "hzct"),
            "worst over roughness at the largest resolution, ratio of minima",
            _over_peer_rounds(rows, peers or [], "hzct"),
        )
    )
    return out
