"""The budget view: which method, at which setting, to ship for the frame time (or the texel
fetches) one has. Pure functions over the results.json document (:func:`budget_view`), written
into it as ``budget`` by :func:`harness.scoring.compare.compare`; docs/report.md, "The budget
view", describes the layout.

Every timed point of a case is a contestant: each method's default (``results[]``, ``x`` for a
method's own defaults, ``x@preset`` for a preset) and every sweep and cone-step point
(``sweep[]``). A point's numbers, read with fallbacks so that older documents work too:

- time: ``time_ms.median``, else ``time_ms.total``; its spread ``time_ms.q1`` .. ``q3`` when kept;
- fetches per reflective pixel: ``work.fetches / oracle[].pixels`` (absent without work counters);
- on-screen error: ``classes.on_screen.metrics[metric]`` (the pixels whose lobe is on screen);
  total error: ``metrics[metric]``; both against the reference.

Over all cases a *setting* is a (method, settings) pair that every case has; its time, spread
and fetches per pixel are geometric means over the cases (a case twice as expensive counts alike
in every case), its errors arithmetic means (as the summary's mean errors). Fronts against time
use :func:`harness.scoring.fronts.spread_front` (IQRs that overlap do not rank two points by
time); fronts against fetches (deterministic counts) :func:`harness.scoring.fronts.pareto_front`.

Each budget row names its pick and the runner-up (``next``: the best other setting that fits) and
says whether the pick is ``separated`` from it beyond the noise: the 95 % interval of their
difference (the paired bootstrap of :mod:`harness.scoring.verdict`, the mean of the per-case
differences over the cases) excludes 0. ``separated`` is None for a document scored without
bootstrap samples (read back from results.json); such a row claims no winner.
"""

from __future__ import annotations

import json
import math

import numpy as np

from harness.io.method_names import is_variant
from harness.scoring.fronts import pareto_front, spread_front
from harness.scoring.verdict import difference_interval

#: The budgets, as multiples of the fastest default's geo-mean time (or of the default with the
#: fewest geo-mean fetches per pixel).
BUDGET_FACTORS = (0.5, 1.0, 2.0, 4.0, 8.0)
#: The point's error columns, as the fronts and the rows name them.
ERRORS = ("on_screen", "total")


def _num(v):
    """A finite float, or None."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _case_key(entry) -> tuple:
    return (entry.get("scene"), json.dumps(entry.get("roughness")))


def _setting_key(entry) -> tuple:
    return (entry["method"], json.dumps(entry.get("settings") or {}, sort_keys=True))


def sample_key(entry) -> tuple:
    """The key of a results[] or sweep[] entry's bootstrap samples: (case key, setting key)."""
    return (_case_key(entry), _setting_key(entry))


def on_screen_error(entry, key: str):
    """A results[] or sweep[] entry's error ``key`` on its on-screen class (None without one)."""
    c = (entry.get("classes") or {}).get("on_screen") or {}
    return (c.get("metrics") or {}).get(key)


def point_of(entry, key: str, pixels, kind: str) -> dict:
    """One results[] or sweep[] entry as a budget point: method, settings, kind (``default``,
    ``preset`` or ``sweep``), time_ms, q1, q3, fetches_per_pixel, on_screen, total (None where
    absent) and ``key`` (:func:`sample_key`)."""
    t = entry.get("time_ms") or {}
    time = _num(t.get("median", t.get("total")))
    fetches = _num((entry.get("work") or {}).get("fetches"))
    return {
        "method": entry["method"],
        "settings": entry.get("settings") or {},
        "kind": kind,
        "time_ms": time,
        "q1": _num(t.get("q1")),
        "q3": _num(t.get("q3")),
        "fetches_per_pixel": fetches / pixels if fetches is not None and pixels else None,
        "on_screen": _num(on_screen_error(entry, key)),
        "total": _num((entry.get("metrics") or {}).get(key)),
        "key": sample_key(entry),
    }


def case_points(data: dict, key: str) -> dict:
    """{case key: {"case": {scene, roughness, resolution, pixels}, "points": {setting key: point}}},
    cases in the order of ``oracle[]`` (else of first appearance). A sweep entry of a default's
    own settings is the same run as the results[] entry, which is kept (it has every metric)."""
    cases = {}
    for o in data.get("oracle") or []:
        cases[_case_key(o)] = {
            "case": {k: o.get(k) for k in ("scene", "roughness", "resolution", "pixels")},
            "points": {},
        }
    for list_name in ("results", "sweep"):
        for e in data.get(list_name) or []:
            c = cases.setdefault(
                _case_key(e),
                {"case": {k: e.get(k) for k in ("scene", "roughness", "resolution")} | {"pixels": None}, "points": {}},
            )
            kind = "sweep" if list_name == "sweep" else ("preset" if is_variant(e["method"]) else "default")
            c["points"].setdefault(_setting_key(e), point_of(e, key, c["case"]["pixels"], kind))
    return cases


def _geomean(values):
    if not values or any(v is None for v in values):
        return None
    return math.exp(sum(math.log(max(v, 1e-12)) for v in values) / len(values))


def _mean(values):
    return sum(values) / len(values) if values and all(v is not None for v in values) else None


def across_cases(cases: dict) -> list:
    """The settings every case has, each as one point: geo-mean time, q1, q3 and fetches per
    pixel, mean on-screen and total error (None where a case lacks the number), ``keys`` (the
    sample key of each case); in the first case's order."""
    per = [c["points"] for c in cases.values()]
    if not per:
        return []
    out = []
    for sk, first in per[0].items():
        if not all(sk in p for p in per[1:]):
            continue
        series = [p[sk] for p in per]
        pt = {"method": first["method"], "settings": first["settings"], "kind": first["kind"]}
        pt["keys"] = [s["key"] for s in series]
        for f in ("time_ms", "q1", "q3", "fetches_per_pixel"):
            pt[f] = _geomean([s[f] for s in series])
        for f in ERRORS:
            pt[f] = _mean([s[f] for s in series])
        out.append(pt)
    return out


def fronts(points: list) -> dict:
    """The four fronts of a scope: {"time": {"on_screen": [...], "total": [...]}, "fetches": {...}},
    each a list of indices into `points` by increasing cost."""
    out = {"time": {}, "fetches": {}}
    for err in ERRORS:
        idx = [i for i, p in enumerate(points) if p["time_ms"] is not None and p[err] is not None]
        pts = []
        for i in idx:
            p = points[i]
            lo, hi = p["q1"], p["q3"]
            if lo is None or hi is None:  # no spread kept: the median alone
                lo = hi = p["time_ms"]
            pts.append((p["time_ms"], min(lo, p["time_ms"]), max(hi, p["time_ms"]), p[err]))
        out["time"][err] = [idx[k] for k in spread_front(pts)]
        idx = [i for i, p in enumerate(points) if p["fetches_per_pixel"] is not None and p[err] is not None]
        out["fetches"][err] = [
            idx[k] for k in pareto_front([(points[i]["fetches_per_pixel"], points[i][err]) for i in idx])
        ]
    return out


def _pick(points: list, cost: str, limit: float, err: str):
    """The two points with the lowest `err` among those whose `cost` is within `limit` (equal
    errors: the cheaper, then the first), best first; (None, None) if none fits."""
    fits = sorted(
        (p for p in points if p[cost] is not None and p[err] is not None and p[cost] <= limit),
        key=lambda p: (p[err], p[cost]),
    )
    return (fits + [None, None])[:2]


def separation(samples: dict | None, a: dict, b: dict, err: str):
    """(interval of a's minus b's error `err`, separated) from the bootstrap ``samples``
    {sample key: {err: (RESAMPLES,)}}: the mean over the cases of the paired per-case
    differences; (None, None) without samples for every case of both."""
    if not samples:
        return None, None
    keys_a, keys_b = a.get("keys") or [a.get("key")], b.get("keys") or [b.get("key")]
    diffs = []
    for ka, kb in zip(keys_a, keys_b):
        sa, sb = (samples.get(ka) or {}).get(err), (samples.get(kb) or {}).get(err)
        if sa is None or sb is None:
            return None, None
        diffs.append(np.asarray(sa, np.float64) - np.asarray(sb, np.float64))
    iv = difference_interval(np.mean(diffs, axis=0), 0.0)
    return iv, None if iv is None else not (iv[0] <= 0.0 <= iv[1])


def _nothing_fits(points: list, cost: str, err: str) -> str:
    """Why a budget has no pick: the cheapest point with that error needs more (or none has one)."""
    unit = "ms" if cost == "time_ms" else "fetches per pixel"
    name = err.replace("_", "-")
    cheapest = min((p[cost] for p in points if p[err] is not None), default=None)
    if cheapest is None:
        return f"nothing fits: no setting has {_article(name)} {name} error"
    return f"nothing fits: the cheapest setting with {_article(name)} {name} error needs {cheapest:.4g} {unit}"


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def budget_rows(points: list, cost: str, factors=BUDGET_FACTORS, samples: dict | None = None) -> dict:
    """The "best at budget" table in one currency (`cost`: ``time_ms`` or ``fetches_per_pixel``):
    {"base": the default that sets the budgets (the cheapest of the results[] entries of a method's
    own defaults, else of any results[] entry), "rows": two rows per budget, ``by`` ``own`` and
    ``by`` ``total``}. A row has the budget (``budget_ms``, or ``budget_fetches`` per reflective
    pixel), ``factor``, the pick's method, settings, kind, time_ms, fetches_per_pixel, on_screen
    and total, ``next`` (the runner-up: method, settings, its error; None if it stands alone),
    ``difference`` (interval of pick minus runner-up) and ``separated`` (:func:`separation`;
    :func:`budget_view` adds ``changed``); where nothing fits, method, settings, on_screen and
    total are None and ``note`` says so."""
    budget_key = "budget_ms" if cost == "time_ms" else "budget_fetches"
    costed = [p for p in points if p[cost] is not None]
    defaults = [p for p in costed if p["kind"] == "default"] or [p for p in costed if p["kind"] != "sweep"]
    base = min(defaults, key=lambda p: p[cost], default=None)
    if base is None:
        return {"base": None, "rows": [], "note": f"no default has a {cost}"}
    rows = []
    for f in factors:
        limit = f * base[cost]
        for err in ERRORS:
            p, q = _pick(points, cost, limit, err)
            row = {budget_key: limit, "factor": f, "by": err}
            if p is None:
                row.update(method=None, settings=None, kind=None, time_ms=None, fetches_per_pixel=None, on_screen=None)
                row.update(
                    total=None, next=None, difference=None, separated=None, note=_nothing_fits(costed, cost, err)
                )
            else:
                row.update({k: p[k] for k in ("method", "settings", "kind", "time_ms", "fetches_per_pixel")})
                row.update(on_screen=p["on_screen"], total=p["total"])
                row["next"] = None if q is None else {"method": q["method"], "settings": q["settings"], err: q[err]}
                row["difference"], row["separated"] = (None, True) if q is None else separation(samples, p, q, err)
            rows.append(row)
    return {"base": {k: base[k] for k in ("method", "settings", cost)}, "rows": rows}


def changed(settings: dict, base: dict | None) -> dict:
    """The settings that differ from `base` (the method's default on that case); all of them
    without a base."""
    if base is None:
        return dict(settings)
    return {k: v for k, v in settings.items() if base.get(k) != v}


def _defaults(cases: list) -> dict:
    """{method: its default settings (its results[] entry) on the first case that has it}."""
    base = {}
    for c in cases:
        for p in c["points"].values():
            if p["kind"] != "sweep":
                base.setdefault(p["method"], p["settings"])
    return base


def _compact(points: list, keep: list, cases: list) -> list:
    """The points at indices `keep`, each with ``changed`` (against its method's default settings
    on the first of `cases`) in place of its full ``settings``."""
    base = _defaults(cases)
    out = []
    for i in keep:
        p = {k: v for k, v in points[i].items() if k not in ("settings", "key", "keys")}
        p["changed"] = changed(points[i]["settings"], base.get(p["method"]))
        out.append(p)
    return out


def _scope(points: list, cases: list, whole: bool) -> dict:
    """A scope's points (all of them if `whole`, else only those on a front) and its fronts,
    indices into those points."""
    f = fronts(points)
    keep = list(range(len(points))) if whole else sorted({i for x in f.values() for l in x.values() for i in l})
    at = {i: k for k, i in enumerate(keep)}
    return {
        "points": _compact(points, keep, cases),
        "fronts": {x: {e: [at[i] for i in l] for e, l in v.items()} for x, v in f.items()},
    }


def budget_view(data: dict, key: str, samples: dict | None = None) -> dict:
    """The budget view of a results.json document, on metric `key` (lower is better):

    ``{"metric", "factors", "cases": N, "points": [...], "time": {"base", "rows", "fronts"},
    "fetches": {"base", "rows", "fronts"}, "per_case": [{"scene", "roughness", "resolution",
    "pixels", "points", "fronts": {"time": {"on_screen", "total"}, "fetches": {...}}}]}``. ``points``:
    every setting that every case has (over all cases); a case's ``points``: those on one of its
    fronts; a point names its settings by ``changed`` (those that differ from its method's
    default), a row by its full ``settings``. Fronts are indices into their scope's points.
    ``samples``: {:func:`sample_key`: {error: bootstrap samples}} for the rows' ``separated``."""
    cases = case_points(data, key)
    points = across_cases(cases)
    whole = _scope(points, list(cases.values()), True)
    base = _defaults(list(cases.values()))
    out = {"metric": key, "factors": list(BUDGET_FACTORS), "cases": len(cases), "points": whole["points"]}
    for cost, name in (("time_ms", "time"), ("fetches_per_pixel", "fetches")):
        out[name] = budget_rows(points, cost, samples=samples) | {"fronts": whole["fronts"][name]}
        for row in out[name]["rows"]:
            row["changed"] = None if row["method"] is None else changed(row["settings"], base.get(row["method"]))
            if row.get("next"):
                nxt = row["next"]
                row["next"] = {k: v for k, v in nxt.items() if k != "settings"}
                row["next"]["changed"] = changed(nxt["settings"], base.get(nxt["method"]))
    out["per_case"] = []
    for c in cases.values():
        out["per_case"].append(dict(c["case"], **_scope(list(c["points"].values()), [c], False)))
    return out
