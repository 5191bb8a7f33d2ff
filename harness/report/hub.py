"""``reports/index.html``: the hub. It links every report that exists under one folder
(``compare/``, ``bench/``, ``stability/``, ``temporal/``), each with its headline table read
from that report's JSON, so one page answers "which method, and where does it break?".
:func:`write_hub` is called by ``ssct-harness report`` and, when a hub is already there, by the
bench, stability and temporal reports written beside it."""

from __future__ import annotations

import logging
import math
from pathlib import Path

from harness.errors import HarnessError
from harness.io.atomic import write_atomically
from harness.io.bounded import read_json
from harness.report.budget import budget_context
from harness.report.common import HUB_MARKER, REPORTS, env, fmt, fmt_ms, is_hub, label, method_order
from harness.report.runinfo import clock
from harness.scoring.budget import on_screen_error
from harness.suites.temporal import ACCUMULATED_SUFFIX, SEEDED_SUFFIX

log = logging.getLogger(__name__)


def _load(path: Path):
    """A report's JSON, or None when it is missing or unreadable (read with bounds: a regular file
    of at most 16 MiB, bounded nesting)."""
    try:
        return read_json(path)
    except HarnessError:
        return None


def _compare(doc) -> dict:
    """The compare card: the budget view (its answer leads the card) and, below it, each method's
    mean on-screen and total HDR-FLIP, mean ranks and geo-mean time (CPU or GPU, as the run's backend); no error alone names a
    winner, since cost is part of the answer."""
    res = doc.get("results") or []
    methods = method_order(dict.fromkeys(r["method"] for r in res))
    rows = []
    for m in methods:
        rs = [r for r in res if r["method"] == m]
        on = [v for v in (on_screen_error(r, "flip_hdr") for r in rs) if v is not None]
        tot = [r["metrics"]["flip_hdr"] for r in rs]
        ro = [r["rank_on_screen"] for r in rs if r.get("rank_on_screen") is not None]
        rt = [r["rank"] for r in rs if r.get("rank") is not None]
        times = [max(r["time_ms"]["total"], 1e-9) for r in rs]
        mean = lambda v: sum(v) / len(v) if v else None
        rows.append(
            {
                "method": label(m),
                "on_screen": fmt("flip_hdr", mean(on)),
                "total": fmt("flip_hdr", mean(tot)),
                "rank_on_screen": f"{mean(ro):.2f}" if ro else "–",
                "rank": f"{mean(rt):.2f}" if rt else "–",
                "time": fmt_ms(math.exp(sum(math.log(t) for t in times) / len(times)) if times else None),
            }
        )
    cases = {(r["scene"], r["roughness"]) for r in res}
    created = doc.get("config", {}).get("created", "")
    return {
        "rows": rows,
        "cases": len(cases),
        "created": created,
        "budget": budget_context(doc),
        "clock": clock(doc.get("config") or {}),
    }


def _bench(doc) -> dict:
    return {
        "targets": [
            {
                "name": t["name"],
                "limit": t["limit"],
                "measured": "–" if t.get("measured") is None else f"{t['measured']:.2f}",
                "met": t.get("met"),
            }
            for t in doc.get("targets") or []
        ],
        "scene": (doc.get("config") or {}).get("scene", ""),
    }


def _stability(doc) -> dict:
    counts = {}
    for c in doc.get("cases") or []:
        m = c.get("method", "?")
        st = c.get("status") or ("pass" if c.get("passed") else "fail")
        counts.setdefault(m, {}).setdefault(st, 0)
        counts[m][st] += 1
    rank = {"pass": 0, "limitation": 1, "fail": 2}
    statuses = sorted({s for v in counts.values() for s in v}, key=lambda s: (rank.get(s, 9), s))
    return {
        "statuses": statuses,
        "rows": [{"method": label(m), "counts": [counts[m].get(s, 0) for s in statuses]} for m in method_order(counts)],
    }


def _number(v) -> float | None:
    """``v`` where it is a real finite number (what the page formats), else None (shown as "–")."""
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    return float(v) if ok else None


def temporal_rows(doc) -> dict:
    """The hub's temporal table from a temporal.json document: per method, the temporal error's
    mean and max and the change ratio (None where the document holds no number there)."""
    rows = []
    for name, s in (doc.get("methods") or {}).items():
        te = (s.get("summary") or {}).get("temporal_error") or {}
        rows.append(
            {
                "method": label(name),
                "mean": te.get("mean"),
                "max": te.get("max"),
                "ratio": (s.get("summary") or {}).get("change_ratio"),
            }
        )
        acc = s.get("accumulation") or {}
        # a temporal --accumulate run: the per-frame-seed series (stochastic methods) and the accumulated one
        for key, suffix in (("without", SEEDED_SUFFIX), ("with", ACCUMULATED_SUFFIX)):
            a = acc.get(key)
            if not a or (key == "without" and acc.get("seeds") is None):
                continue
            te = (a.get("summary") or {}).get("temporal_error") or {}
            rows.append(
                {
                    "method": label(name) + suffix,
                    "mean": te.get("mean"),
                    "max": te.get("max"),
                    "ratio": (a.get("summary") or {}).get("change_ratio"),
                }
            )
    for key, title in (("oracle", "oracle"), ("reference_floor", "reference noise")):
        s = doc.get(key)
        if s:
            te = s["summary"]["temporal_error"]
            rows.append(
                {
                    "method": title,
                    "mean": te.get("mean"),
                    "max": te.get("max"),
                    "ratio": s["summary"].get("change_ratio"),
                }
            )
    for r in rows:
        r.update({k: _number(r[k]) for k in ("mean", "max", "ratio")})
    cfg = doc.get("config") or {}
    res = cfg.get("resolution")
    ok = isinstance(res, list) and len(res) == 2 and all(isinstance(v, int) for v in res)
    frames = cfg.get("frames")
    return {"rows": rows, "frames": frames if isinstance(frames, int) else "?", "resolution": res if ok else ["?", "?"]}


_READERS = {
    "compare": ("results.json", _compare),
    "bench": ("bench.json", _bench),
    "stability": ("stability.json", _stability),
    "temporal": ("temporal.json", temporal_rows),
}


def collect(root) -> list:
    """The reports under `root` that exist: [{key, title, href, headline}]."""
    root = Path(root)
    out = []
    for key, folder, page, title in REPORTS:
        if not (root / folder / page).exists():
            continue
        doc = _load(root / folder / _READERS[key][0])
        try:
            head = _READERS[key][1](doc) if isinstance(doc, dict) else None
        except (KeyError, TypeError, ValueError, AttributeError) as e:  # an older or foreign JSON: link it anyway
            log.warning("hub: cannot read %s's headline: %s", key, e)
            head = None
        out.append({"key": key, "title": title, "href": f"{folder}/{page}", "head": head})
    return out


def render_hub(root) -> str:
    reports = collect(root)
    return (
        env().get_template("hub.html.j2").render(reports=reports, marker=HUB_MARKER, page_title="ssct-harness reports")
    )


def write_hub(root) -> Path:
    """Write ``root/index.html`` linking every report under `root`; returns its path."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    write_atomically(root / "index.html", render_hub(root))
    return root / "index.html"


def refresh_hub(report_dir) -> Path | None:
    """Rewrite the hub in `report_dir`'s parent if one is there (a report was just written beside it)."""
    root = Path(report_dir).resolve().parent
    if (root / "index.html").exists() and is_hub(root / "index.html"):
        return write_hub(root)
    return None
