"""The budget view (harness/scoring/budget.py, harness/report/budget.py): the fronts against a
brute-force numpy check, the best-at-budget rows of a hand-made document whose answers are known
(a budget nothing fits included), the geometric mean over cases, results.json's ``budget`` from
the engine, and the page in headless Chromium (the table and fronts above the per-method plots)."""

import copy
import json

import numpy as np
import pytest
from report_fakes import fake_case, fake_method
from test_report import Page, browser  # noqa: F401  (the Chromium fixture)

from harness import report as R
from harness.frames import synthetic
from harness.report.budget import budget_context, budget_svg
from harness.scoring import budget as B
from harness.scoring import compare as C
from harness.scoring.fronts import pareto_front, spread_front

# -- fronts -------------------------------------------------------------------------


def _brute_plain(t, e) -> set:
    """i is on the front iff no j is no slower and no worse and better in one, and no identical
    point comes before it (the first of equal points stands for them)."""
    le = (t[:, None] <= t[None, :]) & (e[:, None] <= e[None, :])
    lt = (t[:, None] < t[None, :]) | (e[:, None] < e[None, :])
    n = len(t)
    same = (t[:, None] == t[None, :]) & (e[:, None] == e[None, :]) & (np.arange(n)[:, None] < np.arange(n)[None, :])
    beaten = (le & lt) | same  # [j, i]: j beats i
    return {i for i in range(n) if not beaten[:, i].any()}


def _brute_spread(t, lo, hi, e) -> set:
    n = len(t)
    faster = hi[:, None] < lo[None, :]  # [j, i]: j faster than i beyond overlap
    overlap = ~faster & ~faster.T
    idx = np.arange(n)
    tie = (e[:, None] == e[None, :]) & (
        (t[:, None] < t[None, :]) | ((t[:, None] == t[None, :]) & (idx[:, None] < idx[None, :]))
    )
    beaten = (faster & (e[:, None] <= e[None, :])) | (overlap & ((e[:, None] < e[None, :]) | tie))
    np.fill_diagonal(beaten, False)
    return {i for i in range(n) if not beaten[:, i].any()}


@pytest.mark.parametrize("seed", range(12))
def test_fronts_match_a_brute_force_check(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 60))
    # coarse values: ties in time, in error and whole duplicates happen
    t = np.round(rng.lognormal(1.0, 0.8, n), 1 if seed % 2 else 3)
    e = np.round(rng.uniform(0.1, 0.6, n), 2 if seed % 3 else 4)
    front = pareto_front(list(zip(t.tolist(), e.tolist())))
    assert set(front) == _brute_plain(t, e)
    assert [t[i] for i in front] == sorted(t[i] for i in front)  # by increasing time
    assert all(e[a] > e[b] for a, b in zip(front, front[1:]))  # each later point is better
    # no spread: the spread-aware front is the plain one
    assert spread_front([(a, a, a, b) for a, b in zip(t.tolist(), e.tolist())]) == front
    # a spread: the pairwise definition, and the error never rises along the front
    w = rng.uniform(0, 0.5, n) * t * (rng.random(n) < 0.8)
    lo, hi = t - w * rng.random(n), t + w * rng.random(n)
    sf = spread_front(list(zip(t.tolist(), lo.tolist(), hi.tolist(), e.tolist())))
    assert set(sf) == _brute_spread(t, lo, hi, e)
    assert sf and [t[i] for i in sf] == sorted(t[i] for i in sf)
    assert all(e[a] >= e[b] for a, b in zip(sf, sf[1:]))


def test_overlapping_iqrs_are_not_ranked_apart_by_time():
    # b is slower by its median but its IQR overlaps a's: equally fast, and better, so it beats a
    assert spread_front([(10.0, 8.0, 12.0, 0.5), (11.0, 9.0, 13.0, 0.4)]) == [1]
    # apart beyond overlap: the faster stays on the front
    assert spread_front([(10.0, 9.0, 10.5, 0.5), (11.0, 10.6, 13.0, 0.4)]) == [0, 1]
    # a point without a finite time or error is never on it
    assert spread_front([(float("nan"), 1.0, 2.0, 0.1), (2.0, 1.0, 3.0, 0.5)]) == [1]


# -- a hand-made document ------------------------------------------------------------


def _entry(scene, method, time, total, on=None, *, settings=None, fetches=None, median=None):
    rough = 0.1 if scene == "a" else 0.0
    e = {
        "scene": scene,
        "method": method,
        "roughness": rough,
        "settings": settings or {"s": 8},
        "time_ms": {"total": time} | ({"median": median} if median is not None else {}),
        "metrics": {"flip_hdr": total, "relmse": 9.0},
    }
    if on is not None:
        e["classes"] = {"on_screen": {"fraction": 0.5, "metrics": {"flip_hdr": on}}}
    if fetches is not None:
        e["work"] = {"fetches": fetches, "rays": 1}
    return e


def _doc() -> dict:
    """Two cases (a: 100 reflective pixels, b: 400). Over both: fast 2 ms (geo-mean of 1 and the
    median 4), on-screen 0.2, total 0.6, 10 fetches/px; slow 8 ms,
    0.05, 0.4, 80/px; fast@paper 2 ms, 0.25, 0.55, 5/px; fast's sweep point s=2: 1 ms, no
    on-screen error, 0.8, 3/px. A sweep entry of fast's default settings repeats its results entry; slow's
    s=99 is on case a only."""
    oracle = [
        {"scene": "a", "roughness": 0.1, "resolution": [10, 10], "pixels": 100, "metrics": {}},
        {"scene": "b", "roughness": 0.0, "resolution": [20, 20], "pixels": 400, "metrics": {}},
    ]
    results = [
        _entry("a", "fast", 1.0, 0.5, 0.30, fetches=1000),
        _entry("a", "fast@paper", 2.0, 0.55, 0.25, settings={"s": 4}, fetches=500),
        _entry("a", "slow", 4.0, 0.4, 0.05, settings={"s": 32}, fetches=8000),
        _entry("b", "fast", 99.0, 0.7, 0.10, median=4.0, fetches=4000),
        _entry("b", "fast@paper", 2.0, 0.55, 0.25, settings={"s": 4}, fetches=2000),
        _entry("b", "slow", 16.0, 0.4, 0.05, settings={"s": 32}, fetches=32000),
    ]
    sweep = [
        _entry("a", "fast", 0.5, 0.8, settings={"s": 2}, fetches=300),
        _entry("b", "fast", 2.0, 0.8, settings={"s": 2}, fetches=1200),
        _entry("a", "fast", 100.0, 0.01, fetches=1),  # the default's own run again: results[] wins
        _entry("a", "slow", 0.01, 0.01, 0.01, settings={"s": 99}),  # on one case only
    ]
    return {"config": {}, "results": results, "oracle": oracle, "sweep": sweep}


def _by(points, method, **changed):
    return next(p for p in points if p["method"] == method and p["changed"] == changed)


def test_points_over_cases_use_geo_mean_time_and_mean_error():
    b = B.budget_view(_doc(), "flip_hdr")
    assert b["cases"] == 2 and len(b["points"]) == 4  # slow s=99 is not on every case
    fast = _by(b["points"], "fast")
    assert fast["time_ms"] == pytest.approx(2.0)  # sqrt(1 * 4): the median, not the total 99
    assert fast["on_screen"] == pytest.approx(0.2) and fast["total"] == pytest.approx(0.6)
    assert fast["fetches_per_pixel"] == pytest.approx(10.0) and fast["kind"] == "default"
    s2 = _by(b["points"], "fast", s=2)
    assert s2["on_screen"] is None and s2["time_ms"] == pytest.approx(1.0) and s2["kind"] == "sweep"
    assert _by(b["points"], "fast@paper")["kind"] == "preset"
    # random times on three cases: the geometric mean, as numpy computes it
    rng = np.random.default_rng(3)
    times = rng.lognormal(1, 1, 3)
    doc = {
        "oracle": [{"scene": f"c{i}", "roughness": 0.0, "pixels": 10} for i in range(3)],
        "results": [_entry(f"c{i}", "m", float(x), 0.1 * i, 0.2) for i, x in enumerate(times)],
    }
    p = B.budget_view(doc, "flip_hdr")["points"][0]
    assert p["time_ms"] == pytest.approx(float(np.exp(np.mean(np.log(times)))))
    assert p["total"] == pytest.approx(0.1) and p["fetches_per_pixel"] is None


def _row(rows, factor, by):
    return next(r for r in rows if r["factor"] == factor and r["by"] == by)


def test_best_at_budget_rows_have_the_known_answers():
    b = B.budget_view(_doc(), "flip_hdr")
    t = b["time"]
    assert t["base"]["method"] == "fast" and t["base"]["time_ms"] == pytest.approx(2.0)  # a default, not the preset
    assert [r["budget_ms"] for r in t["rows"][::2]] == pytest.approx([1, 2, 4, 8, 16])
    nothing = _row(t["rows"], 0.5, "on_screen")  # only the sweep point fits 1 ms, and it has no on-screen error
    assert nothing["method"] is None and nothing["on_screen"] is None and nothing["total"] is None
    assert "nothing fits" in nothing["note"] and "2 ms" in nothing["note"]
    r = _row(t["rows"], 0.5, "total")
    assert (r["method"], r["changed"], r["total"]) == ("fast", {"s": 2}, pytest.approx(0.8))
    assert r["settings"] == {"s": 2}
    for f in (1.0, 2.0):
        assert _row(t["rows"], f, "on_screen")["method"] == "fast"
        r = _row(t["rows"], f, "total")
        assert (r["method"], r["on_screen"], r["total"]) == ("fast@paper", pytest.approx(0.25), pytest.approx(0.55))
    for f in (4.0, 8.0):
        for by in ("on_screen", "total"):
            r = _row(t["rows"], f, by)
            assert (r["method"], r["on_screen"], r["total"], r["time_ms"]) == ("slow", 0.05, 0.4, pytest.approx(8.0))
    # in fetches per pixel: the base is the default with the fewest (fast, 10/px)
    fe = b["fetches"]
    assert fe["base"]["method"] == "fast" and [r["budget_fetches"] for r in fe["rows"][::2]] == pytest.approx(
        [5, 10, 20, 40, 80]
    )
    assert (
        _row(fe["rows"], 0.5, "on_screen")["method"] == "fast@paper"
        and _row(fe["rows"], 1.0, "on_screen")["method"] == "fast"
    )
    assert _row(fe["rows"], 8.0, "total")["method"] == "slow"
    # a budget under which nothing at all fits: rows that say so
    none = B.budget_rows(B.across_cases(B.case_points(_doc(), "flip_hdr")), "fetches_per_pixel", factors=(0.1,))
    assert [r["method"] for r in none["rows"]] == [None, None]
    assert all("nothing fits" in r["note"] and "fetches per pixel" in r["note"] for r in none["rows"])
    # every row carries the contract's keys
    for r in t["rows"]:
        assert {"budget_ms", "method", "settings", "on_screen", "total"} <= set(r)


def test_fronts_of_the_hand_made_document():
    b = B.budget_view(_doc(), "flip_hdr")
    pts = b["points"]

    def names(idx):
        return [(pts[i]["method"], pts[i]["changed"]) for i in idx]

    # fast and fast@paper take 2 ms each: the lower on-screen error wins the tie
    assert names(b["time"]["fronts"]["on_screen"]) == [("fast", {}), ("slow", {})]
    assert names(b["time"]["fronts"]["total"]) == [("fast", {"s": 2}), ("fast@paper", {}), ("slow", {})]
    assert names(b["fetches"]["fronts"]["on_screen"]) == [("fast@paper", {}), ("fast", {}), ("slow", {})]
    # per case: case a's front has slow's s=99 (0.01 ms, 0.01), which beats everything there
    a = b["per_case"][0]
    assert (a["scene"], a["pixels"]) == ("a", 100)
    for err in ("on_screen", "total"):
        assert [(a["points"][i]["method"], a["points"][i]["changed"]) for i in a["fronts"]["time"][err]] == [
            ("slow", {"s": 99})
        ]
    assert a["fronts"]["fetches"]["on_screen"] and all(p["time_ms"] is not None for p in a["points"])


def test_a_document_without_work_or_on_screen_errors_still_has_a_view():
    doc = _doc()
    for e in doc["results"] + doc["sweep"]:
        e.pop("work", None)
        e.pop("classes", None)
        e["time_ms"] = {"total": e["time_ms"]["total"]}
    for o in doc["oracle"]:
        del o["pixels"]
    b = B.budget_view(doc, "flip_hdr")
    assert b["fetches"]["base"] is None and b["fetches"]["rows"] == [] and "note" in b["fetches"]
    assert all(r["method"] is None for r in b["time"]["rows"] if r["by"] == "on_screen")
    assert "no setting has an on-screen error" in b["time"]["rows"][0]["note"]
    assert b["time"]["fronts"]["on_screen"] == [] and b["time"]["fronts"]["total"]
    ctx = budget_context(doc)  # the page: a figure without the fetches row, one table
    assert [t["cost"] for t in ctx["tables"]] == ["time"] and ctx["svg"].startswith("<svg")
    assert budget_context({"results": []}) is None
    for e in doc["results"] + doc["sweep"]:  # untimed too (an external method that gave no time)
        e["time_ms"] = {"total": None, "passes": {}}
    b = B.budget_view(doc, "flip_hdr")
    assert (
        b["time"]["base"] is None and b["time"]["rows"] == [] and b["time"]["fronts"] == {"on_screen": [], "total": []}
    )
    ctx = budget_context(doc)
    assert ctx["svg"] == "" and ctx["tables"] == []


# -- the engine and the page --------------------------------------------------------------


@pytest.fixture(scope="module")
def comparison():
    s1, sc1 = fake_case("floor", 64, 48, 0.1)
    s2, sc2 = fake_case("down", 80, 48, 0.0, synthetic.looking_down)
    scenes = {(48, 64): sc1, (48, 80): sc2}
    quality = {"sslr": 0.6, "hzct": 0.8, "ssct": 1.0, "ssct@paper": 0.9}
    methods = {n: fake_method(n, q, scenes=scenes) for n, q in quality.items()}
    return C.compare([s1, s2], methods, runs=1, progress=False)


def test_compare_writes_the_budget_view(comparison):
    data = comparison.data
    assert data["budget"] == B.budget_view(data, C.RANK_METRIC, samples=C.bootstrap_samples(comparison.cases))
    doc = json.loads(comparison.json_text())
    assert doc["budget"]["metric"] == "flip_hdr"
    for o, case in zip(doc["oracle"], comparison.cases):
        assert o["pixels"] == int(case.mask.sum())
    # the four sweep settings of each method and the defaults: every case has them; the cone-step
    # points only the glossy case (so only its own fronts)
    assert len(doc["budget"]["points"]) == 4 * 4
    rows = doc["budget"]["time"]["rows"]
    assert len(rows) == 2 * len(B.BUDGET_FACTORS) and doc["budget"]["time"]["base"]["method"] in {
        "sslr",
        "hzct",
        "ssct",
    }
    # the fakes' time is 0.1 steps + cone + composite, their error falls with steps: at 8x the
    # fastest default the slowest, best setting (steps 16 of ssct, 1.72 ms) fits
    best = _row(rows, 8.0, "total")
    assert (best["method"], best["changed"]) == ("ssct", {"steps": 16})


def test_budget_svg_is_deterministic_and_names_every_point(comparison):
    b = comparison.data["budget"]
    order = R.method_order(comparison.data["config"]["methods"])
    svg = budget_svg(b, order)
    assert svg == budget_svg(copy.deepcopy(b), order) and svg.startswith("<svg")
    assert svg.count("<title>SSCT @paper, default settings: on screen") == 2  # on-screen and total panels on time
    assert "<title>SSCT, steps=16: on screen" in svg


@pytest.mark.browser
def test_budget_renders_above_the_per_method_plots(browser, comparison, tmp_path):  # noqa: F811
    root = tmp_path / "reports"
    R.write_compare_report(comparison, root / "compare", hub=True)
    R.write_hub(root)
    pg = Page(browser, root / "compare" / "index.html")
    budget, plots = pg.page.locator("#budget"), pg.page.locator("#tradeoff")
    tables = pg.page.locator("#budget table.budget-table")
    assert tables.count() == 1 and tables.first.get_attribute("data-cost") == "time"  # the fakes count no work
    assert tables.first.locator("tr").count() == 2 + len(B.BUDGET_FACTORS)
    # the table shows what results.json's budget holds: every pick within its budget, a
    # "nothing fits" cell exactly where the document has no pick
    rows = comparison.data["budget"]["time"]["rows"]
    assert all(r["time_ms"] <= r["budget_ms"] for r in rows if r["method"] is not None)
    empty = sum(r["method"] is None for r in rows)
    assert tables.first.inner_text().count("nothing fits") == empty
    svg = pg.page.locator("#budget svg")
    assert svg.count() == 1 and pg.page.locator("#budget svg title").count() > 16
    assert budget.bounding_box()["y"] + budget.bounding_box()["height"] <= plots.bounding_box()["y"]
    assert svg.bounding_box()["width"] > 600 and pg.page.evaluate("document.documentElement.scrollWidth") <= 1280
    table = pg.page.locator("#summary-table").bounding_box()  # the summary still opens the page
    assert table["y"] + table["height"] <= 720 and table["y"] < budget.bounding_box()["y"]
    pg.page.locator("#budget details.budget-cases summary").click()  # closed until asked
    cases = pg.page.locator("#budget details.budget-cases tr")
    assert cases.count() == 1 + 2 and "floor · roughness 0.1" in cases.nth(1).inner_text()  # per case fronts
    pg.page.locator("#budget").screenshot(path=str(tmp_path / "budget.png"))
    pg.close()
    pg = Page(browser, root / "index.html")  # the hub: the same view below the report cards
    assert pg.page.locator("#budget table.budget-table").count() == 1
    assert pg.page.locator("#budget").bounding_box()["y"] > pg.page.locator("section.card").first.bounding_box()["y"]
    assert pg.page.locator("#budget svg title").count() > 16
    pg.close()
