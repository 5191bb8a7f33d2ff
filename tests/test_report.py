"""The comparison engine, results.json, the HTML report and its behaviour in a headless browser.

Everything here runs on synthetic frames (harness.frames.synthetic) with fake references and fake
methods behind the real Method interface (tests/report_fakes.py): no Mitsuba, no kernels.
"""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from report_fakes import fake_case, fake_method

from harness import report as R
from harness.errors import HarnessError
from harness.frames import synthetic
from harness.frames.cases import CaseSpec
from harness.scoring import compare as C
from harness.scoring import metrics

CHROMIUM = "/usr/bin/chromium-headless-shell"
KEYS = {"relmse", "flip_hdr", "flip_ldr", "ssim", "psnr", "delta_e_itp", "nonfinite"}


def _setup(nan_method=False):
    s1, sc1 = fake_case("floor", 64, 48, 0.1)
    s2, sc2 = fake_case("down", 80, 48, 0.0, synthetic.looking_down)
    scenes = {(48, 64): sc1, (48, 80): sc2}
    methods = {n: fake_method(n, q, scenes=scenes) for n, q in (("sslr", 0.6), ("hzct", 0.8), ("ssct", 1.0))}
    if nan_method:
        methods["ssct"] = fake_method("ssct", 1.0, nan=True, scenes=scenes)
    return [s1, s2], methods


@pytest.fixture(scope="module")
def comparison():
    specs, methods = _setup()
    return C.compare(specs, methods, runs=2, progress=False)


@pytest.fixture(scope="module")
def report_dir(comparison, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    R.write_compare_report(comparison, out)
    return out


def test_results_json_shape(report_dir):
    doc = json.loads((report_dir / "results.json").read_text())
    assert set(doc) == {"config", "results", "oracle", "ratio_oracle", "reference_noise", "sweep", "budget"}
    assert len(doc["ratio_oracle"]) == 2  # a diagnostic per case, like the oracle
    assert {"versions", "backend", "metrics"} <= set(doc["config"])
    assert doc["config"]["metrics"]["relmse"]["eps"] == 0.01
    assert len(doc["results"]) == 2 * 3
    for r in doc["results"]:
        assert set(r) == {
            "scene",
            "method",
            "resolution",
            "roughness",
            "settings",
            "metrics",
            "classes",
            "interval",
            "time_ms",
            "trace",
            "work",
            "work_passes",
            "rank",
            "rank_on_screen",
        }
        assert r["work"] is None and r["work_passes"] is None  # the fakes count no work
        assert set(r["metrics"]) == KEYS and set(r["classes"]) == {"on_screen", "partial", "off_screen"}
        assert set(r["time_ms"]) == {"total", "min", "median", "q1", "q3", "rounds", "passes"}
        assert r["time_ms"]["passes"] == {
            "trace": pytest.approx(0.8),
            "cone": pytest.approx(0.07),
            "composite": pytest.approx(0.05),
        }
        # the fakes report the same pass times every round: every statistic is their sum
        for stat in ("total", "min", "median", "q1", "q3"):
            assert r["time_ms"][stat] == pytest.approx(0.92), stat
        assert r["time_ms"]["rounds"] == doc["config"]["timing"]["rounds"] == 2
        assert r["trace"] is None  # the fakes report no rays, hits or unfinished counts
        assert r["settings"] == {"steps": 8, "blur": 0.0, "resolution_scale": 1.0, "cone_steps": 7}
    assert {tuple(r["resolution"]) for r in doc["results"]} == {(64, 48), (80, 48)}
    for key in ("oracle", "reference_noise"):
        assert len(doc[key]) == 2
        for r in doc[key]:
            if key == "oracle":  # a diagnostic scored like a method; it counts the reflective pixels
                assert set(r) == {"scene", "resolution", "roughness", "metrics", "classes", "interval", "pixels"}
            else:
                assert set(r) == {"scene", "resolution", "roughness", "metrics", "adaptive"}
            assert set(r["metrics"]) >= KEYS
    # each method's 4 sweep settings in both cases, plus 3 cone-step settings in the glossy case only
    assert len(doc["sweep"]) == 2 * 3 * 4 + 3 * 3
    for r in doc["sweep"]:
        assert set(r) == {
            "scene",
            "method",
            "roughness",
            "settings",
            "time_ms",
            "time_tied",
            "metrics",
            "classes",
            "interval",
            "trace",
            "work",
            "work_passes",
        }
        assert set(r["time_ms"]) == {"total", "min", "median", "q1", "q3", "rounds", "passes"}
        # the default settings carry every metric, the other sweep points the sweep's metrics,
        # against the reference, with classes and intervals
        full = r["settings"] == {"steps": 8, "blur": 0.0, "resolution_scale": 1.0, "cone_steps": 7}
        want = KEYS if full else set(doc["config"]["sweep_metrics"]) | {"nonfinite"}
        assert set(r["metrics"]) == want and set(r["interval"]) == set(doc["config"]["sweep_metrics"])
    cone = [r for r in doc["sweep"] if r["settings"]["cone_steps"] != 7]
    assert {r["scene"] for r in cone} == {"floor"} and {r["roughness"] for r in cone} == {0.1}
    # strict JSON: an infinite PSNR (identical images) is written as null, never as Infinity
    assert "Infinity" not in (report_dir / "results.json").read_text()


def test_scores_tell_the_truth(comparison):
    for case in comparison.cases:
        # a method that finds more of the hits scores better, and the oracle beats every method
        e = {m: case.runs[m].metrics["relmse"] for m in ("sslr", "hzct", "ssct")}
        assert e["ssct"] < e["hzct"] < e["sslr"]
        assert case.oracle_metrics["relmse"] <= e["ssct"]
        assert case.noise_metrics["relmse"] < case.oracle_metrics["relmse"] or case.scene == "floor"
        # the sweep is ordered by time and reaches the default settings
        times = [r.time_ms["total"] for r in case.sweep["ssct"]]
        assert times == sorted(times)
        assert case.runs["ssct"] in case.sweep["ssct"]


def test_pareto_front():
    pts = [(1.0, 0.5), (2.0, 0.6), (3.0, 0.3), (0.5, 0.9), (4.0, 0.3), (5.0, 0.1)]
    assert C.pareto_front(pts) == [3, 0, 2, 5]
    assert C.pareto_front([]) == []


def test_nonfinite_output_fails_loudly_and_keeps_the_old_report(report_dir, tmp_path):
    out = tmp_path / "r"
    shutil.copytree(report_dir, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    specs, methods = _setup(nan_method=True)
    with pytest.raises(HarnessError, match=r"ssct on floor \(roughness 0.1, 64x48\): 1 of 3072 radiance pixels"):
        C.compare(specs, methods, runs=1, progress=False, sweep=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_failed_render_leaves_existing_files(comparison, report_dir, tmp_path, monkeypatch):
    out = tmp_path / "r"
    shutil.copytree(report_dir, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise RuntimeError("template failed")

    monkeypatch.setattr(R.compare, "render_compare_pages", boom)
    with pytest.raises(RuntimeError):
        R.write_compare_report(comparison, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no temp files either


def _pages(report_dir):
    return {p.name: p.read_text() for p in sorted(report_dir.glob("*.html"))}


def test_html_is_self_contained_and_complete(report_dir):
    pages = _pages(report_dir)
    assert set(pages) == {"index.html", "floor-r0.1.html", "down-r0.html"}  # one page per case
    for name, html in pages.items():
        assert "http://" not in html.replace('"http://www.w3.org/', "") and "https://" not in html, name
        assert "<script src" not in html and "<link" not in html, name
        assert "default-src 'none'" in html, name
        assert "/tmp/" not in html and str(report_dir) not in html, name  # no absolute paths
    index = pages["index.html"]
    assert metrics.RELMSE_FORMULA in index
    for word in (
        "Summary",
        "Error against run time",
        "noise floor",
        "oracle",
        "Metric configuration",
        'href="floor-r0.1.html"',
        'href="down-r0.html"',
    ):
        assert word in index, word
    case = pages["floor-r0.1.html"]
    assert case.count("<h3>Cone steps") == 1 and "<h3>Cone steps" not in pages["down-r0.html"]
    for word in (
        "Time per pass",
        "Coverage",
        "Settings",
        'aria-label="exposure"',
        "HDR-FLIP vs the reference",
        "relMSE vs the reference",
        "lobe on screen",
        "Reference metadata",
    ):
        assert word in case, word
    assert "(default) (default)" not in case and "<pre>{" not in case  # metadata is a table


def test_summary_shows_the_scorings_ranks_beside_both_errors(comparison):
    s = R.summary_rows(comparison)
    for row, case in zip(s["rows"], comparison.cases):
        for c in row["cells"]:
            run = case.runs[c["method"]]
            assert c["error"] == run.metrics["flip_hdr"] and c["on_screen"] == run.on_screen()
            assert (c["rank"], c["rank_on_screen"]) == run.rank  # computed once, in scoring
            assert c["interval"][0] <= c["error"] <= c["interval"][1]
        assert set(row["fractions"]) == {"on_screen", "partial", "off_screen"}
    doc = json.loads(comparison.json_text())
    for r in doc["results"]:  # results.json carries the same ranks
        row = s["rows"][[(c.scene, c.roughness) for c in comparison.cases].index((r["scene"], r["roughness"]))]
        cell = next(c for c in row["cells"] if c["method"] == r["method"])
        assert (r["rank"], r["rank_on_screen"]) == (cell["rank"], cell["rank_on_screen"])


def test_plot_svg_is_deterministic(comparison):
    assert R.error_time_svg(comparison) == R.error_time_svg(comparison)
    assert R.error_time_svg(comparison).startswith("<svg")


def test_summary_text(comparison):
    text = R.format_summary(comparison)
    assert "SSCT" in text and "noise floor" in text and "#1" in text


def test_unknown_names_are_harness_errors(capsys):
    from harness.cli.main import main

    assert main(["compare", "--methods", "sslr,bogus", "--out", "/nonexistent/x"]) == 2
    assert "unknown method 'bogus'" in capsys.readouterr().err


# -- the pages in headless Chromium ------------------------------------------------------


def _srgb8(linear):
    """harness.scoring.display.display's transform to 8 bits, as the page draws it."""
    x = np.clip(np.asarray(linear, np.float64), 0, 1)
    return np.floor(np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055) * 255 + 0.5)


def _linear(v8):
    x = np.asarray(v8, np.float64) / 255
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is not installed: `make setup` installs it, and CI must run this test")
        pytest.skip(f"{CHROMIUM} is not installed (make setup)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def site(report_dir, tmp_path_factory):
    """A reports folder as `make report` leaves it: compare/ and the hub, plus a stability report."""
    from harness.suites import stability
    from harness.suites.stability_cases import get_case
    from ssct.frame import Reflection

    root = tmp_path_factory.mktemp("reports")
    shutil.copytree(report_dir, root / "compare")
    R.write_hub(root)

    def blind(frame):  # finds nothing: every safety check passes, the accuracy check fails
        H, W = frame.shape
        return Reflection(np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.float32), {}, {})

    suite = stability.run_suite([get_case("roughness_0")], {"blind": blind})
    from harness.report.stability import write_stability_report

    write_stability_report(suite, root / "stability")  # refreshes the hub beside it
    from test_temporal import Half

    from harness.suites import temporal

    frames, path = temporal.synthetic_path(48, 27, frames=3, roughness=0.0, step=0.1)
    images = {}
    doc = temporal.evaluate(frames, {"half": Half()}, path=path, images=images)
    from harness.report.temporal import write_temporal_report

    write_temporal_report(doc, root / "temporal", images)
    return root


class Page:
    """A page open in Chromium, with every console error and every blocked request recorded."""

    def __init__(self, browser, path, size=(1280, 720)):
        self.errors, self.blocked = [], []
        self.page = browser.new_page(viewport={"width": size[0], "height": size[1]})

        def route(r):
            if r.request.url.startswith(("file:", "data:")):
                r.continue_()
            else:
                self.blocked.append(r.request.url)
                r.abort()

        self.page.route("**/*", route)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.goto(Path(path).as_uri())
        self.page.wait_for_function("document.body.dataset.ready !== '0'", timeout=20000)

    def state(self, viewer="c0-viewer"):
        return json.loads(self.page.locator(f"#{viewer}").get_attribute("data-state"))

    def pixels(self, selector, x, y, w=1, h=1, away=True):
        """RGB of a canvas's pixels (device pixels; the tests run at devicePixelRatio 1), by default
        with the mouse off the images (the hovered pixel is outlined)."""
        if away:
            self.page.locator("h1").hover()
        data = self.page.locator(selector).evaluate(
            f"""c => {{ const d = c.getContext('2d').getImageData({x}, {y}, {w}, {h}).data; let s = '';
                       for (let i = 0; i < d.length; i += 8192) s += String.fromCharCode.apply(null, d.subarray(i, i + 8192));
                       return btoa(s); }}"""
        )
        import base64

        return np.frombuffer(base64.b64decode(data), np.uint8).astype(np.float64).reshape(h, w, 4)[..., :3]

    def close(self):
        self.page.close()
        assert self.errors == [] and self.blocked == []


@pytest.mark.browser
def test_exposure_scales_the_canvas_by_the_expected_factor(browser, report_dir, comparison):
    pg = Page(browser, report_dir / "floor-r0.1.html")
    case = comparison.cases[0]
    ref = np.asarray(case.references.reflection, np.float16).astype(np.float64)  # what the page stores
    H, W = case.mask.shape
    base = 5  # 64 px wide: the grid draws it at 5 device pixels per image pixel
    canvas = "canvas[data-layer=c0-ref]"
    assert pg.state()["ev"] == 3.0
    shown3 = pg.pixels(canvas, 0, 0, W * base, H * base)[::base, ::base]
    assert np.abs(shown3 - _srgb8(ref * 8)).max() <= 1  # +3 EV = x8, then clip and sRGB
    pg.page.locator("#c0-viewer input.exposure").fill("1")  # the range input, as a user drags it
    assert pg.state()["ev"] == 1.0
    shown1 = pg.pixels(canvas, 0, 0, W * base, H * base)[::base, ::base]
    assert np.abs(shown1 - _srgb8(ref * 2)).max() <= 1
    # where neither is clipped nor too dark to resolve, the linear values scale by 2^(3 - 1) = 4
    ok = (shown3 < 250) & (shown1 > 40)
    assert ok.sum() > 100
    assert np.median(_linear(shown3[ok]) / _linear(shown1[ok])) == pytest.approx(4.0, rel=0.03)
    # keys: e / E step by half a stop; the label says it
    pg.page.locator("#c0-viewer canvas.main").hover()
    pg.page.keyboard.press("e")
    assert pg.state()["ev"] == 1.5 and "+1.5 EV" in pg.page.locator("#c0-viewer .ev-value").inner_text()
    pg.close()


@pytest.mark.browser
def test_zoom_and_pan_stay_in_sync_and_draw_whole_pixels(browser, report_dir):
    pg = Page(browser, report_dir / "floor-r0.1.html")
    canvases = pg.page.locator("#c0-viewer canvas")
    n = canvases.count()
    # the main view; 8 images (3 methods, reference, 2 oracles, the lobe fraction, the frame); 2 maps
    # against the reference for each method and each oracle
    assert n == 1 + 8 + 2 * 5
    grid = pg.page.locator("#c0-viewer canvas[data-layer=c0-sslr]")
    grid.scroll_into_view_if_needed()
    box = grid.bounding_box()
    pg.page.mouse.move(box["x"] + 60, box["y"] + 50)
    pg.page.mouse.wheel(0, -100)  # zoom in about the mouse
    st = pg.state()
    assert st["z"] == 2 and (st["cx"], st["cy"]) != (32.0, 24.0)
    views = [
        json.loads("[" + canvases.nth(i).get_attribute("data-center") + "]")
        + [canvases.nth(i).get_attribute("data-zoom")]
        for i in range(n)
    ]
    assert all(v == views[0] for v in views)  # every canvas shows the same place at the same zoom
    # the image point under the mouse stayed under it: (60, 50) css px at 5 px per pixel = (12, 10)
    assert st["cx"] + (60 - 160) / 10 == pytest.approx(12.0) and st["cy"] + (50 - 120) / 10 == pytest.approx(10.0)
    # drag another canvas: everything pans by the same amount of image pixels
    pg.page.locator("#c0-viewer canvas[data-layer=c0-oracle]").scroll_into_view_if_needed()
    other = pg.page.locator("#c0-viewer canvas[data-layer=c0-oracle]").bounding_box()
    pg.page.mouse.move(other["x"] + 100, other["y"] + 100)
    pg.page.mouse.down()
    pg.page.mouse.move(other["x"] + 140, other["y"] + 80, steps=4)
    pg.page.mouse.up()
    st2 = pg.state()
    assert st2["cx"] == pytest.approx(st["cx"] - 40 / 10) and st2["cy"] == pytest.approx(st["cy"] + 20 / 10)
    assert len({canvases.nth(i).get_attribute("data-center") for i in range(n)}) == 1
    # integer zoom, nearest-neighbour: every image pixel is a flat 10x10 block in the grid
    pg.page.locator("#c0-viewer button[data-zoom='2']").click()
    px = pg.pixels("#c0-viewer canvas[data-layer=c0-ref]", 0, 0, 320, 240)
    st3 = pg.state()
    s = 10
    ox, oy = 160 - st3["cx"] * s, 120 - st3["cy"] * s
    x0, y0 = int(np.ceil(ox)) % s, int(np.ceil(oy)) % s
    blocks = px[y0 : y0 + 200, x0 : x0 + 300].reshape(20, s, 30, s, 3)
    assert np.ptp(blocks, axis=(1, 3)).max() == 0
    pg.page.locator("#c0-viewer button[data-zoom='1']").click()
    assert pg.state()["z"] == 1 and (pg.state()["cx"], pg.state()["cy"]) == (32.0, 24.0)
    pg.close()


@pytest.mark.browser
def test_hover_shows_the_value_stored_in_the_exr(browser, report_dir, comparison, tmp_path):
    from harness.frames.backend import ensure_backend
    from harness.io.exr import read_exr, write_exr

    ensure_backend()  # the EXR io is Mitsuba's Bitmap
    case = comparison.cases[0]
    ref = np.asarray(case.references.reflection, np.float32)
    write_exr(tmp_path / "reflection.exr", {"R": ref[..., 0], "G": ref[..., 1], "B": ref[..., 2]})
    exr = read_exr(tmp_path / "reflection.exr")
    pg = Page(browser, report_dir / "floor-r0.1.html")
    pg.page.locator("#c0-viewer canvas[data-layer=c0-ref]").scroll_into_view_if_needed()
    box = pg.page.locator("#c0-viewer canvas[data-layer=c0-ref]").bounding_box()
    ys, xs = np.nonzero(case.mask & (ref.max(axis=-1) > 0.01))
    checked = 0
    for k in (0, len(xs) // 3, len(xs) - 1):
        x, y = int(xs[k]), int(ys[k])
        pg.page.mouse.move(box["x"] + (x + 0.5) * 5, box["y"] + (y + 0.5) * 5)
        assert pg.page.locator("#c0-viewer .pixel").inner_text() == f"pixel x {x}, y {y}"
        shown = [float(v) for v in pg.page.locator("#c0-viewer td[data-value=c0-ref]").inner_text().split()]
        want = [exr[c][y, x] for c in "RGB"]
        assert shown == pytest.approx(want, rel=2**-11, abs=1e-7)  # half-float precision
        # the maps read back on their scale: the SSLR's HDR-FLIP at that pixel, as it was scored
        own = pg.page.locator("#c0-viewer td[data-value=c0-SSLR-flip_hdr]").inner_text()
        want_own = case.runs["sslr"].score.maps["flip_hdr"][y, x]
        assert float(own.lstrip("≤≥ ")) == pytest.approx(want_own, abs=0.5 / 254 + 1e-6)
        checked += 1
    assert checked == 3
    pg.close()


@pytest.mark.browser
def test_flipbook_slider_and_difference(browser, report_dir):
    pg = Page(browser, report_dir / "floor-r0.1.html")
    v = pg.page.locator("#c0-viewer")
    st = pg.state()
    # it opens on the reference against the first method, at the display exposure
    assert (st["mode"], st["a"], st["b"], st["ev"]) == ("flip", "c0-ref", "c0-sslr", 3.0)
    main = "#c0-viewer canvas.main"
    ref_px = pg.pixels(main, 0, 0, 640, 480)
    pg.page.locator(main).hover()
    pg.page.keyboard.press(" ")  # flip to B
    assert pg.state()["a"] == "c0-sslr" and "SSLR" in v.locator(".shown").inner_text()
    sslr_px = pg.pixels(main, 0, 0, 640, 480)
    assert np.abs(sslr_px - ref_px).max() > 0
    pg.page.keyboard.press("3")
    assert pg.state()["a"] == "c0-hzct"
    # the flip-book goes on into the maps, and its buttons pick them too
    flip = json.loads(v.locator("script.viewer-data").inner_text())["flip"]
    pg.page.keyboard.press("9")
    assert pg.state()["a"] == flip[8] and "HDR-FLIP" in v.locator(".shown").inner_text()
    for _ in range(len(flip) - 9):
        pg.page.keyboard.press("ArrowRight")
    assert pg.state()["a"] == flip[-1]
    v.locator(f".fb button[data-layer={flip[5]}]").click()
    assert pg.state()["a"] == flip[5]
    # slider: reference left, SSLR right; dragging the divider moves it
    v.locator("select.sel-a").select_option("c0-ref")
    v.locator("select.sel-b").select_option("c0-sslr")
    v.locator("button[data-mode=slider]").click()
    box = pg.page.locator(main).bounding_box()
    pg.page.mouse.move(box["x"] + 320, box["y"] + 200)
    pg.page.mouse.down()
    pg.page.mouse.move(box["x"] + 160, box["y"] + 200, steps=4)
    pg.page.mouse.up()
    assert pg.state()["split"] == pytest.approx(0.25, abs=0.01)
    px = pg.pixels(main, 0, 0, 640, 480)
    assert np.array_equal(px[:, :150], ref_px[:, :150]) and np.array_equal(px[:, 170:], sslr_px[:, 170:])
    assert pg.state()["cx"] == 32.0  # dragging the divider does not pan
    # |A - B| of an image with itself is black; of reference and SSLR it is not
    v.locator("button[data-mode=diff]").click()
    assert pg.pixels(main, 0, 0, 640, 480).max() > 0
    v.locator("select.sel-b").select_option("c0-ref")
    assert pg.pixels(main, 0, 0, 640, 480).max() == 0
    pg.close()


@pytest.mark.browser
def test_hub_and_navigation_links_resolve(browser, site, tmp_path):
    weights = {}
    for path in [
        site / "index.html",
        site / "compare" / "index.html",
        site / "compare" / "floor-r0.1.html",
        site / "stability" / "stability.html",
        site / "temporal" / "temporal.html",
    ]:
        pg = Page(browser, path)
        hrefs = pg.page.eval_on_selector_all("a[href]", "as => as.map(a => a.getAttribute('href'))")
        for h in hrefs:
            if h.startswith("#"):
                assert pg.page.locator(h).count() == 1, (path, h)
                continue
            target = (path.parent / h.split("#")[0]).resolve()
            assert target.is_file(), (path, h)
        weights[str(path.relative_to(site))] = {
            "bytes": path.stat().st_size,
            "height_px": pg.page.evaluate("document.documentElement.scrollHeight"),
            "width_px": pg.page.evaluate("document.documentElement.scrollWidth"),
        }
        assert weights[str(path.relative_to(site))]["width_px"] <= 1280, path  # no sideways scrolling
        pg.close()
    stab = (site / "stability" / "stability.html").read_text()
    assert 'class="cell fail"' in stab and "inaccurate: found 0 of" in stab and "expected mirror" in stab
    hub = (site / "index.html").read_text()
    assert 'href="compare/index.html"' in hub and 'href="stability/stability.html"' in hub
    assert (
        "mean rank on screen" in hub
        and "What to ship at which frame budget" in hub
        and "SSCT" in hub
        and 'href="temporal/temporal.html"' in hub
    )
    # the temporal page: the arrows play the reference's frames, then the method's
    pg = Page(browser, site / "temporal" / "temporal.html")
    pg.page.locator("#t-viewer canvas.main").hover()
    seen = [pg.state("t-viewer")["a"]]
    for _ in range(3):
        pg.page.keyboard.press("ArrowRight")
        seen.append(pg.state("t-viewer")["a"])
    assert seen == ["t-reference-0", "t-reference-1", "t-reference-2", "t-half-0"]
    pg.close()
    # the summary is on the first screen at 1280x720
    pg = Page(browser, site / "compare" / "index.html")
    table = pg.page.locator("#summary-table").bounding_box()
    assert table["y"] + table["height"] <= 720
    pg.page.mouse.wheel(0, 2000)
    pg.page.wait_for_timeout(100)
    nav = pg.page.locator("nav.top").bounding_box()
    assert nav["y"] == 0  # the navigation stays on screen
    pg.close()
    (tmp_path / "page_weight.json").write_text(json.dumps(weights, indent=1))
    print("page weight:", json.dumps(weights))


def test_real_methods_on_an_analytic_frame(tmp_path):
    """The real kernels through the engine and the report: the looking-down mirror has
    camera-facing rays, so the report gets its camera-facing panel and ray-path maps."""
    from ssct import METHODS

    spec, _ = fake_case("down", 64, 48, 0.0, synthetic.looking_down)
    result = C.compare([spec], METHODS, runs=1, sweep=False, progress=False)
    case = result.cases[0]
    assert set(case.runs) == set(METHODS)  # the corrected defaults and the published presets
    for m, run in case.runs.items():
        assert run.time_ms["passes"] and run.time_ms["total"] > 0, m
    assert case.runs["ssct"].reflection.diagnostics["camera_facing_rays"] > 0
    # SSCT traces the camera-facing rays that HZCT fades out: it finds more of the on-screen hits
    assert case.runs["ssct"].metrics["relmse"] < case.runs["hzct"].metrics["relmse"]
    html = "".join(R.render_compare_pages(result).values())
    assert "Camera-facing rays" in html and "fallback (camera-facing or retried" in html
    assert "<h3>Cone steps" not in html  # roughness 0: no cone-step sweep


def test_busy_machine_is_flagged(comparison):
    import copy

    c = C.Comparison(copy.deepcopy(comparison.data), comparison.cases)
    c.data["config"]["machine"] = {"cpus": 2, "load_before": [0.3, 0.2, 0.1], "load_after": [0.5, 0.3, 0.1]}
    assert "Busy machine" not in R.render_compare_index(c)
    c.data["config"]["machine"]["load_after"] = [5.5, 4.0, 2.0]
    assert "load average reached 5.5 on 2 CPU cores" in R.render_compare_index(c)


def test_across_cases_matches_settings_not_positions(comparison):
    import copy

    cases = [copy.copy(c) for c in comparison.cases]
    for c in cases:
        c.sweep = {m: list(runs) for m, runs in c.sweep.items()}
    cases[1].sweep["ssct"].reverse()  # another case, another time order
    pts = R.across_cases(cases, "ssct")
    assert len(pts) == 4 and sum(p[2] for p in pts) == 1  # the default is found in both cases
    assert {p[3].steps for p in pts} == {2, 4, 8, 16}
    by_steps = {}
    for c in cases:
        for r in c.sweep["ssct"]:
            by_steps.setdefault(r.settings.steps, []).append(r.metrics["flip_hdr"])
    assert sorted(p[1] for p in pts) == pytest.approx(sorted(float(np.mean(v)) for v in by_steps.values()))


def test_presets_pair_with_their_method():
    names = ["sslr", "hzct", "ssct", "sslr@paper", "hzct@paper", "ssct@paper", "sssr"]
    assert R.method_order(names) == ["sslr", "sslr@paper", "hzct", "hzct@paper", "ssct", "ssct@paper", "sssr"]
    assert R.method_groups(names)[0] == ("sslr", ["sslr", "sslr@paper"]) and R.method_groups(names)[-1] == (
        "sssr",
        ["sssr"],
    )
    assert R.label("ssct@paper") == "SSCT @paper" and R.label("sssr") == "SSSR"


@pytest.fixture(scope="module")
def seven(tmp_path_factory):
    """Seven methods (three with an @paper preset, and a stochastic newcomer) on eight cases."""
    s1, sc1 = fake_case("floor", 64, 48, 0.1)
    s2, sc2 = fake_case("down", 80, 48, 0.0, synthetic.looking_down)
    scenes = {(48, 64): sc1, (48, 80): sc2}
    quality = {
        "sslr": 0.6,
        "sslr@paper": 0.5,
        "hzct": 0.8,
        "hzct@paper": 0.7,
        "ssct": 1.0,
        "ssct@paper": 0.9,
        "sssr": 0.95,
    }
    methods = {n: fake_method(n, q, scenes=scenes) for n, q in quality.items()}
    two = C.compare([s1, s2], methods, runs=1, sweep=False, progress=False)
    comp = C.Comparison(two.data, two.cases * 4)
    out = tmp_path_factory.mktemp("seven")
    R.write_compare_report(comp, out)
    return out, comp


def test_seven_methods_fill_the_summary(seven):
    out, comp = seven
    html = (out / "index.html").read_text()
    for m in ("sslr", "sslr@paper", "hzct@paper", "ssct@paper", "sssr"):
        assert f'data-method="{m}"' in html, m
    s = R.summary_rows(comp)
    assert s["methods"][:2] == ["sslr", "sslr@paper"] and len(s["rows"]) == 8
    assert len(list(out.glob("*.html"))) == 1 + 8  # duplicate cases get their own page names
    case = (out / "floor-r0.1.html").read_text()
    assert "SSCT @paper · HDR-FLIP vs the reference" in case


@pytest.mark.browser
def test_first_screen_leads_with_the_budget_answer_and_the_summary_fits_the_width(browser, seven):
    out, _ = seven
    for size in ((1280, 720), (1440, 900)):
        pg = Page(browser, out / "index.html", size)
        answer = pg.page.locator("#answer table").bounding_box()
        assert answer["y"] + answer["height"] <= size[1], (size, answer)  # the answer on the first screen
        box = pg.page.locator("#summary-table").bounding_box()
        assert box["x"] + box["width"] <= size[0] and answer["y"] < box["y"], (size, box)
        assert pg.page.evaluate("document.documentElement.scrollWidth") <= size[0]
        pg.close()
    pg = Page(browser, out / "floor-r0.1.html")
    assert pg.page.evaluate("document.documentElement.scrollWidth") <= 1280
    assert pg.page.locator("canvas[data-layer='c0-ssct_paper']").count() == 1
    pg.close()


def test_the_report_command_links_the_hub_it_is_about_to_write(comparison, tmp_path):
    root = tmp_path / "reports"
    R.write_compare_report(comparison, root / "compare", hub=True)
    assert 'href="../index.html">hub<' in (root / "compare" / "floor-r0.1.html").read_text()
    assert not (root / "index.html").exists()  # the hub itself comes after, from write_hub
    R.write_hub(root)
    hub = (root / "index.html").read_text()
    assert 'href="compare/index.html"' in hub and "bench/bench.html" not in hub  # only what exists


@pytest.mark.browser
def test_hover_matches_a_real_cache_entry(browser, tmp_path):
    """With a rendered reference in the cache (SSCT_CACHE_DIR or references/cache), the viewer's
    readout of the reference equals its reflection.exr to half-float precision."""
    from harness.frames.backend import ensure_backend
    from harness.frames.cache import CorruptEntry, cache_root, load_entry
    from harness.io.exr import read_exr

    entries = (
        sorted(p for p in cache_root().glob("*_320x180_r0.1_*") if (p / "reflection.exr").is_file())
        if cache_root().is_dir()
        else []
    )
    ensure_backend()
    loaded = None
    for entry in entries:  # the first entry this harness reads (older formats are refused)
        try:
            loaded = entry, *load_entry(entry)
            break
        except CorruptEntry:
            continue
    if loaded is None:
        pytest.skip("no readable 320x180 roughness-0.1 entry in the reference cache")
    entry, frame, refs = loaded
    spec = CaseSpec(entry.name.split("_")[0], 0.1, (320, 180), lambda: (frame, refs))
    comp = C.compare([spec], {"half": fake_method("half")}, runs=1, sweep=False, progress=False)
    R.write_compare_report(comp, tmp_path)
    exr = read_exr(entry / "reflection.exr")
    pg = Page(browser, next(tmp_path.glob("*-r0.1.html")))
    canvas = pg.page.locator("#c0-viewer canvas[data-layer=c0-ref]")
    canvas.scroll_into_view_if_needed()
    box = canvas.bounding_box()
    ys, xs = np.nonzero(frame.reflective & (exr["R"] > 1e-3))
    for k in (0, len(xs) // 2, len(xs) - 1):
        x, y = int(xs[k]), int(ys[k])
        pg.page.mouse.move(box["x"] + x + 0.5, box["y"] + y + 0.5)  # the grid draws 320 px at 1:1
        shown = [float(v) for v in pg.page.locator("#c0-viewer td[data-value=c0-ref]").inner_text().split()]
        assert shown == pytest.approx([exr[c][y, x] for c in "RGB"], rel=2**-11, abs=1e-7), (x, y)
    pg.close()


@pytest.mark.parametrize(
    "folder, name, doc",
    [
        ("stability", "stability.json", {"cases": ["x"]}),
        ("temporal", "temporal.json", {"methods": ["a"]}),
        ("temporal", "temporal.json", {"methods": {"a": {"summary": {"temporal_error": {"mean": "x", "max": []}}}}}),
        ("bench", "bench.json", {"targets": [{"name": "t", "limit": 1, "measured": "fast"}]}),
        ("compare", "results.json", {"results": [{"method": "sslr"}]}),
        ("stability", "stability.json", [1, 2]),
    ],
)
def test_the_hub_links_a_report_whose_json_it_cannot_read(tmp_path, folder, name, doc):
    """A malformed report JSON beside the hub (an older or foreign file) is linked without its
    headline table, with a warning: the hub is written whole, never an internal error."""
    from harness.report import hub

    page = dict((k, p) for k, f, p, _ in R.common.REPORTS if f == folder)[folder]
    (tmp_path / folder).mkdir()
    (tmp_path / folder / page).write_text("<html></html>")
    (tmp_path / folder / name).write_text(json.dumps(doc))
    html = hub.write_hub(tmp_path).read_text()
    assert f'href="{folder}/{page}"' in html


def test_a_case_page_says_how_far_its_reference_was_refined():
    spec, scene = fake_case("floor", 64, 48)
    frame, refs = spec.load()
    refs.meta = dict(refs.meta, adaptive={"rounds": 1, "mean_spp": 4907.8, "max_spp": 29440})
    spec = CaseSpec(spec.scene, spec.roughness, spec.resolution, lambda: (frame, refs))
    comp = C.compare([spec], {"m": fake_method("m", scenes={(48, 64): scene})}, runs=1, sweep=False, progress=False)
    page = R.render_compare_pages(comp)["floor-r0.1.html"]
    assert "reference 64 spp, refined to 4908 on average per reflective pixel (up to 29440) in 1 round" in page
    refs.meta["adaptive"] = {"rounds": 0, "mean_spp": 64.0, "max_spp": 64}  # converged at once: no claim
    page = R.render_compare_pages(C.compare([spec], {"m": fake_method("m")}, runs=1, sweep=False, progress=False))
    assert "refined to" not in page["floor-r0.1.html"]
