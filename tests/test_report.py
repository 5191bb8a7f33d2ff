"""The comparison engine, results.json, the HTML report and its behaviour in a headless browser.

Everything here runs on synthetic frames (harness.synthetic) with fake references and fake
methods behind the real Method interface (tests/report_fakes.py): no Mitsuba, no kernels.
"""
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from harness import compare as C
from harness import metrics
from harness import report as R
from harness import synthetic
from harness.errors import HarnessError
from report_fakes import fake_case, fake_method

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
    R.write_report(comparison, out)
    return out


def test_results_json_shape(report_dir):
    doc = json.loads((report_dir / "results.json").read_text())
    assert set(doc) == {"config", "results", "oracle", "reference_noise", "sweep"}
    assert {"versions", "backend", "metrics"} <= set(doc["config"])
    assert doc["config"]["metrics"]["relmse"]["eps"] == 0.01
    assert len(doc["results"]) == 2 * 3
    for r in doc["results"]:
        assert set(r) == {"scene", "method", "resolution", "roughness", "settings", "metrics",
                          "metrics_vs_oracle", "time_ms"}
        assert set(r["metrics"]) == KEYS and set(r["metrics_vs_oracle"]) == KEYS
        assert set(r["time_ms"]) == {"total", "passes"}
        assert r["time_ms"]["passes"] == {"trace": pytest.approx(0.8), "cone": pytest.approx(0.07),
                                          "composite": pytest.approx(0.05)}
        assert r["time_ms"]["total"] == pytest.approx(0.92)
        assert r["settings"] == {"steps": 8, "blur": 0.0, "resolution_scale": 1.0, "cone_steps": 7}
    assert {tuple(r["resolution"]) for r in doc["results"]} == {(64, 48), (80, 48)}
    for key in ("oracle", "reference_noise"):
        assert len(doc[key]) == 2
        for r in doc[key]:
            assert set(r) == {"scene", "resolution", "roughness", "metrics"} and set(r["metrics"]) == KEYS
    # each method's 4 sweep settings in both cases, plus 3 cone-step settings in the glossy case only
    assert len(doc["sweep"]) == 2 * 3 * 4 + 3 * 3
    for r in doc["sweep"]:
        assert set(r) == {"scene", "method", "roughness", "settings", "time_ms", "metrics"}
        # the default settings carry every metric, the other sweep points the sweep's metrics
        full = r["settings"] == {"steps": 8, "blur": 0.0, "resolution_scale": 1.0, "cone_steps": 7}
        assert set(r["metrics"]) == (KEYS if full else set(doc["config"]["sweep_metrics"]) | {"nonfinite"})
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
    monkeypatch.setattr(R, "render_html", boom)
    with pytest.raises(RuntimeError):
        R.write_report(comparison, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before      # no temp files either


def test_html_is_self_contained_and_complete(report_dir):
    html = (report_dir / "index.html").read_text()
    assert "http://" not in html.replace('"http://www.w3.org/', "") and "https://" not in html
    assert "<script src" not in html and "<link" not in html
    assert html.count("data:image/webp;base64,") >= 2 * (5 + 8 + 3)
    assert metrics.RELMSE_FORMULA in html
    assert html.count("<h3>Cone steps") == 1          # the glossy case only: a mirror needs no cone steps
    for word in ("Summary", "Error against run time", "noise floor", "oracle", "Time per pass", "Coverage",
                 "Settings", "Metric configuration", "floor · roughness 0.1", "down · roughness 0"):
        assert word in html, word


def test_plot_svg_is_deterministic(comparison):
    assert R.error_time_svg(comparison) == R.error_time_svg(comparison)
    assert R.error_time_svg(comparison).startswith("<svg")


def test_summary_text(comparison):
    text = R.format_summary(comparison)
    assert "SSCT" in text and "noise floor" in text and "#1" in text


def test_unknown_names_are_harness_errors(capsys):
    from harness.cli import main
    assert main(["compare", "--methods", "sslr,bogus", "--out", "/nonexistent/x"]) == 2
    assert "unknown method 'bogus'" in capsys.readouterr().err


@pytest.mark.browser
def test_report_in_headless_chromium(report_dir, tmp_path):
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is not installed: `make setup` installs it, and CI must run this test")
        pytest.skip(f"{CHROMIUM} is not installed (make setup)")
    sync_api = pytest.importorskip("playwright.sync_api")
    errors, blocked = [], []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})

            def route(r):
                if r.request.url.startswith(("file:", "data:")):
                    r.continue_()
                else:
                    blocked.append(r.request.url)
                    r.abort()
            page.route("**/*", route)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto((report_dir / "index.html").as_uri())
            assert page.locator("body").get_attribute("data-ready") == "1"

            # slider: moving it changes the clip of the top image and the divider
            slider = page.locator("#c0-slider")
            top = slider.locator("img.top")
            assert "50%" in top.evaluate("e => e.style.clipPath")
            slider.locator("input[type=range]").fill("20")
            assert "20%" in top.evaluate("e => e.style.clipPath")
            assert slider.locator(".divider").evaluate("e => e.style.left") == "20%"
            # choosing another right-hand image swaps its source
            slider.locator("select.sel-b").select_option("c0-ref")
            assert top.get_attribute("src") == page.locator("#c0-ref").get_attribute("src")

            # flip-book: number keys and buttons switch the image
            fb = page.locator("#c0-flipbook")
            shown = fb.locator("img.shown")
            first = shown.get_attribute("src")
            shown.click()            # takes the focus from the select, marks this flip-book active
            page.keyboard.press("3")
            assert shown.get_attribute("src") == page.locator("#c0-oracle").get_attribute("src") != first
            assert "oracle" in fb.locator(".fb-label").inner_text()
            fb.locator("button[data-img=c0-ssct]").click()
            assert shown.get_attribute("src") == page.locator("#c0-ssct").get_attribute("src")
            assert fb.locator("button.on").inner_text().endswith("SSCT")
            # the second case's flip-book is independent
            page.locator("#c1-flipbook").hover()
            page.keyboard.press("2")
            assert page.locator("#c1-flipbook img.shown").get_attribute("src") == \
                page.locator("#c1-ref").get_attribute("src")
            assert shown.get_attribute("src") == page.locator("#c0-ssct").get_attribute("src")
            page.screenshot(path=str(tmp_path / "report.png"), full_page=False)
        finally:
            browser.close()
    assert errors == []
    assert blocked == []


def test_real_methods_on_an_analytic_frame(tmp_path):
    """The real kernels through the engine and the report: the looking-down mirror has
    camera-facing rays, so the report gets its camera-facing panel and ray-path maps."""
    from ssct import METHODS
    spec, _ = fake_case("down", 64, 48, 0.0, synthetic.looking_down)
    result = C.compare([spec], METHODS, runs=1, sweep=False, progress=False)
    case = result.cases[0]
    assert set(case.runs) == {"sslr", "hzct", "ssct"}
    for m, run in case.runs.items():
        assert run.time_ms["passes"] and run.time_ms["total"] > 0, m
    assert case.runs["ssct"].reflection.diagnostics["camera_facing_rays"] > 0
    # SSCT traces the camera-facing rays that HZCT fades out: it finds more of the on-screen hits
    assert case.runs["ssct"].metrics["relmse"] < case.runs["hzct"].metrics["relmse"]
    html = R.render_html(result)
    assert "Camera-facing rays" in html and "linear fallback" in html
    assert "<h3>Cone steps" not in html                     # roughness 0: no cone-step sweep


def test_busy_machine_is_flagged(comparison):
    import copy
    c = C.Comparison(copy.deepcopy(comparison.data), comparison.cases)
    c.data["config"]["machine"] = {"cpus": 2, "load_before": [0.3, 0.2, 0.1], "load_after": [0.5, 0.3, 0.1]}
    assert "Busy machine" not in R.render_html(c)
    c.data["config"]["machine"]["load_after"] = [5.5, 4.0, 2.0]
    assert "load average reached 5.5 on 2 CPU cores" in R.render_html(c)


def test_ranks_share_within_tolerance():
    assert R._ranks({"a": 0.30, "b": 0.10, "c": 0.20}) == {"b": 1, "c": 2, "a": 3}
    assert R._ranks({"a": 0.6632, "b": 0.6642, "c": 0.70}, rel_tol=0.005) == {"a": 1, "b": 1, "c": 3}
    assert R._ranks({"a": 30.0, "b": 20.0}, higher_better=True) == {"a": 1, "b": 2}


def test_across_cases_matches_settings_not_positions(comparison):
    import copy
    cases = [copy.copy(c) for c in comparison.cases]
    for c in cases:
        c.sweep = {m: list(runs) for m, runs in c.sweep.items()}
    cases[1].sweep["ssct"].reverse()            # another case, another time order
    pts = R.across_cases(cases, "ssct")
    assert len(pts) == 4 and sum(p[2] for p in pts) == 1       # the default is found in both cases
    by_steps = {}
    for c in cases:
        for r in c.sweep["ssct"]:
            by_steps.setdefault(r.settings.steps, []).append(r.metrics["flip_hdr"])
    assert sorted(p[1] for p in pts) == pytest.approx(sorted(float(np.mean(v)) for v in by_steps.values()))
