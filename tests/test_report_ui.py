"""The report's reading aids: the hub's marks, the terminal summary's width,
the machine statement, fetches per pixel and the below-limit flag, the plots' IQR and legend,
stability's terminal labels, and the case viewer in headless Chromium (the readout's place, Space,
the display modes, the signed difference, the histograms and the maps' float values).

Synthetic frames and fake methods (tests/report_fakes.py), as in tests/test_report.py."""

import copy
import json
import re

import numpy as np
import pytest
from report_fakes import fake_case, fake_method
from test_report import Page, browser  # noqa: F401  (the browser fixture)

from harness import report as R
from harness.frames import synthetic
from harness.report import layers as L
from harness.report.runinfo import machine_context
from harness.report.stability import OUTCOME_STYLE, outcome_lines, render_stability_page
from harness.report.summary_text import TERMINAL_WIDTH
from harness.scoring import compare as C
from harness.scoring.display import aces_flip

EIGHT = ("sslr", "sslr@paper", "hzct", "hzct@paper", "ssct", "ssct@paper", "sssr", "sssr@paper")


def oetf(x):
    """The exact sRGB OETF in float64, after a clip to [0, 1] (the page computes in doubles)."""
    x = np.clip(np.asarray(x, np.float64), 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def to8(x):
    return np.floor(np.asarray(x, np.float64) * 255 + 0.5)


@pytest.fixture(scope="module")
def comparison():
    """The two synthetic cases of tests/test_report.py with SSLR, HZCT and SSCT fakes, sweeps included."""
    s1, sc1 = fake_case("floor", 64, 48, 0.1)
    s2, sc2 = fake_case("down", 80, 48, 0.0, synthetic.looking_down)
    scenes = {(48, 64): sc1, (48, 80): sc2}
    methods = {n: fake_method(n, q, scenes=scenes) for n, q in (("sslr", 0.6), ("hzct", 0.8), ("ssct", 1.0))}
    return C.compare([s1, s2], methods, runs=1, progress=False)


def _with_extras(comparison):
    """A copy of `comparison` whose results.json carries work counts (not for sslr: a dash), the
    below-limit flag on hzct's first result, IQRs on every timed run and a recorded CPU model."""
    comp = C.Comparison(copy.deepcopy(comparison.data), comparison.cases)
    for r in comp.data["results"]:
        if r["method"] != "sslr":
            r["work"] = {"fetches": 1000 * len(r["method"]) + 7, "rays": 10}
        r["limit"] = "oracle"
        r["below_limit"] = r["method"] == "hzct" and r["scene"] == "floor"
    comp.data["config"]["machine"].update(cpu="Test CPU 9000", threads=3)
    return comp


@pytest.fixture(scope="module")
def eight(tmp_path_factory):
    """All eight method names on one 160x90 case: the main view and the grid as large as a
    320x180 case's (640 and 320 px wide), the readout with its 11 rows."""
    spec, scene = fake_case("floor", 160, 90, 0.1)
    q = dict(zip(EIGHT, (0.6, 0.5, 0.8, 0.7, 1.0, 0.9, 0.95, 0.85)))
    methods = {n: fake_method(n, v, scenes={(90, 160): scene}) for n, v in q.items()}
    comp = C.compare([spec], methods, runs=1, sweep=False, progress=False)
    out = tmp_path_factory.mktemp("eight")
    R.write_compare_report(comp, out)
    return out, comp


@pytest.fixture(scope="module")
def report_dir(comparison, tmp_path_factory):
    out = tmp_path_factory.mktemp("ui")
    R.write_compare_report(_with_extras(comparison), out)
    return out


# -- the hub -----------------------------------------------------------------------------


def _hub_row(html, method):
    """The classes of a method's cells after its name in the hub's compare table."""
    row = re.search(rf'<tr><td class="l">{re.escape(method)}</td>(.*?)</tr>', html).group(1)
    return [m or "" for m in re.findall(r'<td(?: class="([^"]*)")?>', row)]


def test_hub_leads_with_the_budget_answer_and_names_no_winner_by_error_alone(tmp_path):
    # C has the lowest mean errors, but the hub's first table is the budget answer (cost counts):
    # the means below it carry no "best" mark
    on = {"a": [0.10, 0.50], "b": [0.20, 0.10], "c": [0.05, 0.05]}
    tot = {"a": [0.70, 0.80], "b": [0.75, 0.70], "c": [0.60, 0.65]}
    times = {"a": 1.0, "b": 2.0, "c": 8.0}
    results = [
        {
            "scene": f"s{k}",
            "roughness": 0.1,
            "method": m,
            "settings": {},
            "metrics": {"flip_hdr": tot[m][k]},
            "classes": {"on_screen": {"fraction": 0.5, "metrics": {"flip_hdr": on[m][k]}}},
            "rank_on_screen": 1,
            "rank": 1,
            "time_ms": {"total": times[m]},
        }
        for m in "abc"
        for k in range(2)
    ]
    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "index.html").write_text("<html></html>")
    (tmp_path / "compare" / "results.json").write_text(
        json.dumps({"config": {"methods": list("abc")}, "results": results})
    )
    html = R.render_hub(tmp_path)
    assert html.index('id="answer"') < html.index("mean on screen")  # the answer leads
    for m in "ABC":
        assert _hub_row(html, m) == ["", "", "", "", ""]
    assert "CPU times, not GPU times" in html and "SSLR, HZCT, SSCT, SSSR" in html


# -- the terminal ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def eight_two_cases():
    s1, sc1 = fake_case("floor", 40, 24, 0.1)
    s2, sc2 = fake_case("floor_with_a_long_scene_name", 48, 24, 0.0)
    scenes = {(24, 40): sc1, (24, 48): sc2}
    methods = {n: fake_method(n, 0.5 + 0.05 * k, scenes=scenes) for k, n in enumerate(EIGHT)}
    return C.compare([s1, s2], methods, runs=1, sweep=False, progress=False)


def test_terminal_summary_fits_120_columns_and_wide_keeps_the_full_table(eight_two_cases):
    text = R.format_summary(eight_two_cases)
    assert max(len(line) for line in text.splitlines()) <= TERMINAL_WIDTH == 120
    for m in EIGHT:  # every method, its on-screen and total error on each case
        assert R.label(m) in text
    case = eight_two_cases.cases[0]
    first = next(l for l in text.splitlines() if l.startswith("floor · roughness 0.1"))  # the case's SSLR line
    assert "SSLR" in first and R.fmt("flip_hdr", case.runs["sslr"].on_screen()) in first
    assert R.fmt("flip_hdr", case.runs["sslr"].metrics["flip_hdr"]) in first
    wide = R.format_summary(eight_two_cases, wide=True)
    assert max(len(line) for line in wide.splitlines()) > 400  # today's table: a column per method
    assert len(wide.splitlines()) == 1 + 1 + 2 + 2 + 1  # legend, head, 2 cases, 2 rules, means


def test_compare_and_report_print_within_120_columns_unless_wide(eight_two_cases, tmp_path, monkeypatch, capsys):
    from harness.cli import main as M
    from harness.cli.commands import compare as cmd
    from harness.cli.commands import report as rep

    done = lambda args, **k: (eight_two_cases, tmp_path / "index.html", 0.1)  # noqa: E731
    monkeypatch.setattr(cmd, "execute", done)
    monkeypatch.setattr(rep, "execute", done)  # report imported it by name (when another test loaded it first)
    # a line naming a file is as long as the user's folder makes it: count that folder as one character
    width = lambda out: max(len(line.replace(str(tmp_path), "/")) for line in out.splitlines())
    for argv in (["compare", "--out", str(tmp_path)], ["report", "--out", str(tmp_path)]):
        assert M.main(argv) == 0
        out = capsys.readouterr().out
        assert out and width(out) <= 120, argv[0]
        assert M.main(argv + ["--wide"]) == 0
        assert width(capsys.readouterr().out) > 120
    for sub in ("compare", "report"):
        with pytest.raises(SystemExit):
            M.build_parser().parse_args([sub, "--help"])
        assert "--wide" in capsys.readouterr().out


# -- stability's terminal -----------------------------------------------------------------


def test_stability_terminal_labels_every_result_as_its_page_does():
    import dataclasses

    from harness.suites import stability
    from harness.suites.stability_cases import get_case
    from ssct.frame import Reflection

    def blind(frame):
        H, W = frame.shape
        return Reflection(np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.float32), {}, {})

    suite = stability.run_suite([get_case("roughness_0")], {"blind": blind})
    failed = suite.results[0]
    assert failed.status == "fail"
    noted = dataclasses.replace(failed, method="noted", passed=True, status="pass", note="accuracy 99 %")
    limited = dataclasses.replace(failed, method="limited", passed=True, status="limitation", note="by design")
    suite.results = [failed, noted, limited]
    suite.methods = ["blind", "noted", "limited"]
    lines = outcome_lines(suite)
    page = render_stability_page(suite)
    assert [l.split()[0] for l, _ in lines] == ["FAIL", "PASS", "LIMITATION"]
    assert [f for _, f in lines] == [True, False, False]
    for (line, _), r in zip(lines, suite.results):
        badge = OUTCOME_STYLE[r.status][1]
        assert line.startswith(badge) and f'<span class="badge {OUTCOME_STYLE[r.status][0]}">{badge}</span>' in page
    assert not any("WARN" in l for l, _ in lines)


# -- what the compare pages say beside the scores ------------------------------------------


def test_pages_state_the_machine_and_that_cpu_times_are_not_gpu_times(report_dir):
    for name in ("index.html", "floor-r0.1.html"):
        html = (report_dir / name).read_text()
        para = re.search(r'<p class="machine small" id="machine">(.*?)</p>', html, re.S).group(1)
        for word in ("backend <code>cpu</code>", "CPU Test CPU 9000", "3 threads", "load average", "not GPU times"):
            assert word in para, (name, word)
    cuda = machine_context({"backend": "cuda", "machine": {"cpus": 4, "load_before": [0.5, 0.4, 0.3]}})
    assert cuda["gpu"] and "GPU" in cuda["device"] and "GPU times" in cuda["note"] and cuda["threads"] == 4
    old = machine_context({"backend": "cpu", "machine": {"cpus": 2}})  # an older results.json
    assert old["cpu"] is None and old["threads"] == 2 and old["load_before"] is None


def test_every_ms_column_names_the_clock_of_the_runs_backend(comparison):
    """A CPU run's pages and terminal call their times CPU times; the same document from a CUDA
    run calls them GPU times, nowhere CPU times."""
    cpu = R.render_compare_pages(comparison)
    assert "ms, CPU" in cpu["index.html"] and "CPU times of this machine (Dr.Jit on LLVM)" in cpu["index.html"]
    assert "ms (CPU)" in R.format_summary(comparison)
    gpu = C.Comparison(copy.deepcopy(comparison.data), comparison.cases)
    gpu.data["config"]["backend"] = "cuda"
    gpu.data["config"]["machine"] = {"cpus": 4}
    pages = R.render_compare_pages(gpu)
    for name, html in pages.items():
        for word in ("ms (CPU)", "ms, CPU", "CPU time per frame", "median CPU times", '<span class="small">CPU</span>'):
            assert word not in html, (name, word)
    assert "GPU times of this machine (Dr.Jit on CUDA)" in pages["index.html"]
    assert "ms (GPU)" in R.format_summary(gpu) and "ms (CPU)" not in R.format_summary(gpu)


def test_fetches_per_reflective_pixel_and_a_dash_without_work(report_dir, comparison):
    index = (report_dir / "index.html").read_text()
    for case in comparison.cases:
        n = int(case.mask.sum())
        page = (report_dir / f"{case.scene}-r{case.roughness:g}.html").read_text()
        for m in ("hzct", "ssct"):
            want = f"{(1000 * len(m) + 7) / n:.3g}"
            assert f"{want} fetches per reflective pixel" in index and f"<td>{want}</td>" in page, (case.scene, m)
    assert index.count("; – fetches per reflective pixel") == 2  # sslr reports no work: a dash in both cases


def _with_times(comparison, change):
    """A copy of `comparison` whose sweep points' time_ms are ``change(time_ms)``."""
    comp = copy.copy(comparison)
    comp.cases = [copy.copy(c) for c in comparison.cases]
    for c in comp.cases:
        c.sweep = {m: [copy.copy(r) for r in runs] for m, runs in c.sweep.items()}
        for runs in c.sweep.values():
            for r in runs:
                r.time_ms = change(r.time_ms)
    return comp


def test_plots_draw_the_iqr_when_the_times_have_one(comparison):
    older = _with_times(comparison, lambda t: {k: v for k, v in t.items() if k not in ("q1", "q3")})
    assert "IQR" not in R.error_time_svg(older)  # an older results.json: no bar
    comp = _with_times(comparison, lambda t: dict(t, q1=0.8 * t["total"], q3=1.3 * t["total"]))
    svg = R.error_time_svg(comp)
    assert svg.count("IQR ") >= sum(len(runs) for c in comp.cases for runs in c.sweep.values())
    pts = R.across_cases(comp.cases, "ssct")
    assert all(p[4] is not None and p[4][0] == pytest.approx(0.8 * p[0]) for p in pts)


def test_bench_section_links_are_separated():
    from harness.report.common import env

    src = env().loader.get_source(env(), "bench.html.j2")[0]
    nav = re.search(r'<nav class="small">(.*?)</nav>', src).group(1)
    assert "</a><a" not in nav and nav.count("</a> · <a") == nav.count("<a ") - 1


def test_python_aces_is_flips_fit():
    # Narkowicz's curve at x * 0.6, with FLIP's pre-exposure cancellation: the same values
    x = np.array([0.0, 0.01, 0.18, 1.0, 4.0, 100.0])
    n = 0.6 * x
    want = np.clip((n * (2.51 * n + 0.03)) / (n * (2.43 * n + 0.59) + 0.14), 0, 1)
    assert aces_flip(x) == pytest.approx(want, rel=1e-12, abs=1e-15)


# -- the viewer in Chromium ---------------------------------------------------------------

SIZES = ((1280, 720), (1920, 1080))


def _box_in_view(box, size):
    return box["y"] >= 0 and box["y"] + box["height"] <= size[1] and box["x"] + box["width"] <= size[0]


@pytest.mark.browser
def test_scores_lead_and_the_readout_stays_beside_the_canvas(browser, eight):  # noqa: F811
    out, comp = eight
    case = comp.cases[0]
    for size in SIZES:
        pg = Page(browser, out / "floor-r0.1.html", size)
        classes = pg.page.locator("#c0-viewer table.classes").bounding_box()
        image = pg.page.locator("#c0-viewer canvas.main").bounding_box()
        assert _box_in_view(classes, size) and image["y"] + 0.5 * image["height"] < size[1], size  # first screen
        main = pg.page.locator("#c0-viewer canvas.main")
        nav = pg.page.locator("nav.top").bounding_box()["height"]
        pg.page.evaluate(f"window.scrollBy(0, {main.bounding_box()['y'] - nav - 4})")
        box = main.bounding_box()
        pg.page.mouse.move(box["x"] + 0.5 * box["width"], box["y"] + 0.75 * box["height"])
        readout = pg.page.locator("#c0-viewer table.readout")
        rb = readout.bounding_box()
        assert rb["x"] >= box["x"] + box["width"] and rb["y"] < box["y"] + box["height"], size  # beside it
        rows = readout.locator("tr")
        assert rows.count() == 1 + 1 + 8 + 2 + 1 + 1  # head, reference, 8 methods, 2 oracles, lobe, frame
        for i in range(rows.count()):
            assert _box_in_view(rows.nth(i).bounding_box(), size), (size, i)
        assert pg.page.locator("#c0-viewer .pixel").inner_text().startswith("pixel x ")
        # scrolling through the top row keeps it in view (sticky)
        pg.page.evaluate("window.scrollBy(0, 80)")
        assert _box_in_view(readout.bounding_box(), size), size
        # hovering the grid: the value under the hovered canvas, in view
        grid = pg.page.locator("#c0-viewer canvas[data-layer=c0-hzct]")
        grid.scroll_into_view_if_needed()
        gb = grid.bounding_box()
        ys, xs = np.nonzero(case.mask)
        x, y = int(xs[len(xs) // 2]), int(ys[len(ys) // 2])
        pg.page.mouse.move(gb["x"] + (x + 0.5) * 2, gb["y"] + (y + 0.5) * 2)  # 160 px at 2x in the grid
        val = pg.page.locator("#c0-viewer .val[data-value=c0-hzct]")
        assert _box_in_view(val.bounding_box(), size)
        shown = [float(v) for v in val.inner_text().split()]
        assert shown == pytest.approx(case.runs["hzct"].test[y, x].astype(np.float16).astype(float), rel=1e-4)
        pg.close()


@pytest.mark.browser
def test_space_presses_a_focused_button_and_swaps_only_without_focus(browser, report_dir):  # noqa: F811
    pg = Page(browser, report_dir / "floor-r0.1.html")
    v = pg.page.locator("#c0-viewer")
    flip = json.loads(v.locator("script.viewer-data").inner_text())["flip"]
    st0 = pg.state()
    button = v.locator(f".fb button[data-layer={flip[3]}]")
    button.focus()
    pg.page.keyboard.press(" ")
    st = pg.state()
    assert st["a"] == flip[3] and st["b"] == st0["b"]  # the button was pressed, nothing swapped
    v.locator("button[data-mode=diff]").focus()
    pg.page.keyboard.press(" ")
    assert pg.state()["mode"] == "diff" and pg.state()["a"] == flip[3]
    v.locator("input.gamma").focus()
    pg.page.keyboard.press(" ")
    assert pg.state()["a"] == flip[3]
    pg.page.evaluate("document.activeElement.blur()")
    pg.page.locator("#c0-viewer canvas.main").hover()
    pg.page.keyboard.press(" ")  # no focus: space swaps A and B
    assert (pg.state()["a"], pg.state()["b"]) == (st0["b"], flip[3])
    pg.close()


def _ref_shown(pg, comparison, W, H, base=5):
    return pg.pixels("canvas[data-layer=c0-ref]", 0, 0, W * base, H * base)[::base, ::base]


@pytest.mark.browser
def test_aces_gamma_offset_and_false_colour(browser, report_dir, comparison):  # noqa: F811
    pg = Page(browser, report_dir / "floor-r0.1.html")
    v = pg.page.locator("#c0-viewer")
    case = comparison.cases[0]
    H, W = case.mask.shape
    ref = np.asarray(case.references.reflection, np.float16).astype(np.float64)
    k = 2.0**3
    # ACES: the JavaScript curve equals HDR-FLIP's (harness.scoring.display.aces_flip) on a few values
    v.locator("select.tone").select_option("aces")
    assert pg.state()["tone"] == "aces"
    xs = [0.0, 0.001, 0.01, 0.05, 0.125, 0.5, 2.0, 30.0]
    js = pg.page.evaluate("xs => xs.map(x => window.ssctViewers['c0-viewer'].displayValue(x))", xs)
    assert js == pytest.approx(oetf(aces_flip(np.array(xs) * k)), rel=1e-12, abs=1e-15)
    shown = _ref_shown(pg, comparison, W, H)
    assert np.abs(shown - to8(oetf(aces_flip(ref * k)))).max() <= 1
    assert np.abs(shown - to8(oetf(ref * k))).max() > 10  # not the clip
    # HDR-FLIP's exposures: one click for ACES at +5 EV
    v.locator("button[data-flip-ev='5.0']").click()
    assert (pg.state()["tone"], pg.state()["ev"]) == ("aces", 5.0)
    v.locator("input.exposure").fill("3")
    # gamma instead of sRGB, and an offset
    v.locator("select.tone").select_option("clip")
    v.locator("input.gamma").fill("1.8")
    v.locator("input.offset").fill("0.01")
    st = pg.state()
    assert (st["curve"], st["gamma"], st["offset"]) == ("gamma", 1.8, 0.01)
    shown = _ref_shown(pg, comparison, W, H)
    assert np.abs(shown - to8(np.clip(ref * k + 0.01, 0, 1) ** (1 / 1.8))).max() <= 1
    # false colour: the luminance through viridis, after the same curve
    v.locator("input.offset").fill("0")
    v.locator("select.curve").select_option("srgb")
    v.locator("select.tone").select_option("false")
    shown = _ref_shown(pg, comparison, W, H)
    lut = np.array(L.lut("false"), np.float64)
    lum = (ref * k) @ np.array([0.2126, 0.7152, 0.0722])
    idx = np.floor(oetf(lum) * 254 + 0.5).astype(int)
    near = np.abs(oetf(lum) * 254 - np.floor(oetf(lum) * 254) - 0.5) < 1e-6  # a rounding tie: either entry
    assert np.abs(shown - lut[idx])[~near].max() <= 1
    pg.close()


@pytest.mark.browser
def test_signed_difference_is_diverging_and_centred_at_zero(browser, report_dir, comparison):  # noqa: F811
    pg = Page(browser, report_dir / "floor-r0.1.html")
    v = pg.page.locator("#c0-viewer")
    case = comparison.cases[0]
    H, W = case.mask.shape
    v.locator("select.sel-a").select_option("c0-ref")
    v.locator("select.sel-b").select_option("c0-sslr")
    v.locator("button[data-mode=signed]").click()
    assert pg.state()["mode"] == "signed" and "(signed)" in v.locator(".shown").inner_text()
    shown = pg.pixels("#c0-viewer canvas.main", 0, 0, 640, 480)[::10, ::10]  # 64 px at 10x in the main view
    lum = lambda img: np.asarray(img, np.float16).astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])
    d = np.clip((lum(case.references.reflection) - lum(case.runs["sslr"].test)) * 8, -1, 1)
    lut = np.array(L.lut("signed"), np.float64)
    want = lut[np.floor((d + 1) * 127 + 0.5).astype(int)]
    assert np.abs(shown - want).max() <= 1
    more = d > 0.2  # the reference brighter than SSLR (what it missed): red, never blue
    assert more.sum() > 50 and (shown[more][:, 0] > shown[more][:, 2]).all()
    v.locator("select.sel-b").select_option("c0-ref")  # A - A: white everywhere
    same = pg.pixels("#c0-viewer canvas.main", 0, 0, 640, 480)
    assert np.abs(same - lut[127]).max() == 0 and lut[127].min() > 240
    # two maps of one kind: on the map's scale, hatched where not scored
    v.locator("select.sel-a").select_option("c0-SSLR-flip_hdr")
    v.locator("select.sel-b").select_option("c0-SSCT-flip_hdr")
    shown = pg.pixels("#c0-viewer canvas.main", 0, 0, 640, 480)[::10, ::10]
    fa = case.runs["sslr"].score.maps["flip_hdr"].astype(np.float32)
    fb = case.runs["ssct"].score.maps["flip_hdr"].astype(np.float32)
    d = np.nan_to_num(np.clip(fa.astype(np.float64) - fb, -1, 1))
    want = lut[np.floor((d + 1) * 127 + 0.5).astype(int)]
    assert np.abs(shown[case.mask] - want[case.mask]).max() <= 1
    assert (np.ptp(shown[~case.mask], axis=-1) == 0).all()  # hatched grey
    pg.close()


@pytest.mark.browser
def test_histograms_and_exact_map_values(browser, report_dir, comparison):  # noqa: F811
    pg = Page(browser, report_dir / "floor-r0.1.html")
    case = comparison.cases[0]
    mask = case.mask
    maps = {
        "c0-SSLR-flip_hdr": case.runs["sslr"].score.maps["flip_hdr"],
        "c0-HZCT-relmse": case.runs["hzct"].score.maps["relmse"],
    }
    for lid, m in maps.items():
        vals = np.asarray(m, np.float32)[mask].astype(np.float64)
        el = pg.page.locator(f"#c0-viewer [data-hist='{lid}']")
        got = json.loads(el.get_attribute("data-pct"))
        assert got["n"] == mask.sum()
        for key, q in (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100)):
            assert got[key] == pytest.approx(np.percentile(vals, q), rel=1e-12, abs=1e-15), (lid, key)
        text = el.locator(".pct").inner_text()
        assert text.startswith("p50 ") and " · max " in text
        sc = L.MAP_SCALES[lid.split("-")[2]]
        t = np.log10(np.maximum(vals, 1e-30)) if sc["log10"] else vals
        bins = np.clip(np.floor((t - sc["vmin"]) / (sc["vmax"] - sc["vmin"]) * 48), 0, 47).astype(int)
        assert json.loads(el.get_attribute("data-counts")) == np.bincount(bins, minlength=48).tolist()
    # the readout shows the maps' float values, not one of 255 levels
    canvas = pg.page.locator("#c0-viewer canvas[data-layer=c0-ref]")
    canvas.scroll_into_view_if_needed()
    box = canvas.bounding_box()
    ys, xs = np.nonzero(mask)
    for k in (0, len(xs) // 2, len(xs) - 1):
        x, y = int(xs[k]), int(ys[k])
        pg.page.mouse.move(box["x"] + (x + 0.5) * 5, box["y"] + (y + 0.5) * 5)
        for lid, m in maps.items():
            shown = float(pg.page.locator(f"#c0-viewer td[data-value='{lid}']").inner_text())
            assert shown == pytest.approx(float(np.float32(m[y, x])), rel=1e-5, abs=1e-12), (lid, x, y)
    pg.close()


@pytest.mark.browser
def test_plot_legend_stands_above_the_panel_titles(browser, report_dir, tmp_path):  # noqa: F811
    for size in SIZES:
        pg = Page(browser, report_dir / "index.html", size)
        boxes = pg.page.evaluate(
            """() => Array.from(document.querySelectorAll('#tradeoff ~ .plot svg text')).map(t => {
                 const b = t.getBoundingClientRect(); return [t.textContent, b.top, b.bottom]; })"""
        )
        legend = [b for b in boxes if b[0] in ("SSLR", "HZCT", "SSCT", "oracle (screen-space limit)")]
        titles = [b for b in boxes if b[0].startswith(("floor, roughness", "down, roughness"))]
        assert legend and titles
        assert max(b[2] for b in legend) <= min(b[1] for b in titles), size
        pg.page.screenshot(path=str(tmp_path / f"index-{size[0]}.png"))
        pg.close()
