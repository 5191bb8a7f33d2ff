"""The bench command: a tiny run end to end (analytic frames, two small resolutions, two
repeats) through the CLI, checking bench.json's schema and that every number is finite and
positive, and that bench.html is written. No timing thresholds: the machine is shared."""

from __future__ import annotations

import json
import math

import pytest

from harness.cli.main import main

RES = [[48, 32], [64, 40]]


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    rc = main(
        [
            "bench",
            "--out",
            str(out),
            "--scene",
            "synthetic:floor_and_wall",
            "--resolutions",
            "48x32,64x40",
            "--roughness",
            "0,0.1",
            "--repeats",
            "2",
        ]
    )
    assert rc == 0
    return out, json.loads((out / "bench.json").read_text())


def _positive(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0


def test_schema(bench_run):
    _, doc = bench_run
    assert {"config", "rows", "ratios", "peer"} <= set(doc)
    cfg = doc["config"]
    assert cfg["scene"] == "synthetic:floor_and_wall" and cfg["repeats"] == 2
    assert cfg["resolutions"] == RES and cfg["roughness"] == [0.0, 0.1]
    assert cfg["methods"] == ["ssct", "hzct", "sslr", "ssct@paper", "hzct@paper", "sslr@paper"]
    assert len(doc["rows"]) == 2 * 2 * 6
    for r in doc["rows"]:
        assert {
            "resolution",
            "roughness",
            "method",
            "median_ms",
            "min_ms",
            "max_ms",
            "passes",
            "iterations_mean",
        } <= set(r)
        assert r["resolution"] in RES and r["method"] in cfg["methods"]
        assert _positive(r["median_ms"]) and _positive(r["min_ms"]) and _positive(r["max_ms"])
        assert r["min_ms"] <= r["median_ms"] <= r["max_ms"]
        assert r["passes"] and all(math.isfinite(v) and v >= 0 for v in r["passes"].values())
        assert _positive(r["iterations_mean"])
        assert _positive(r["wall_median_ms"]) and len(r["runs_ms"]) == 2
        assert r["paper_ms"] is None  # these resolutions are not in Table 1
    passes = {r["method"]: set(r["passes"]) for r in doc["rows"] if r["roughness"] == 0.1}
    assert {"hiz", "hiz_trace", "cone_trace"} <= passes["hzct"]
    assert {"linear_march"} <= passes["sslr"]
    assert len(doc["ratios"]) == 4
    for q in doc["ratios"]:
        assert {
            "resolution",
            "roughness",
            "ssct_over_hzct",
            "sslr_over_hzct",
            "paper_ssct_over_hzct",
            "paper_sslr_over_hzct",
        } <= set(q)
        assert _positive(q["ssct_over_hzct"]) and _positive(q["sslr_over_hzct"])
        assert _positive(q["preset_paper_ssct_over_hzct"]) and _positive(q["preset_paper_sslr_over_hzct"])
        assert q["paper_ssct_over_hzct"] is None and q["paper_sslr_over_hzct"] is None
    assert len(doc["peer"]) == 4
    for p in doc["peer"]:
        assert p["resolution"] in RES and _positive(p["mitsuba_reflection_rays_ms"])
        assert p["rays"] > 0 and 0 <= p["hits"] <= p["rays"]
    for f in doc["scaling"]:
        assert f["slope"] is None or math.isfinite(f["slope"])
    names = [t["name"] for t in doc["targets"]]
    assert len(names) == 10 and any("hiz_trace at most 1.0x" in n for n in names)
    for t in doc["targets"]:  # all measured: every method and the peer ran
        assert t["measured"] is not None and math.isfinite(t["measured"]) and t["met"] in (True, False), t
        assert t["met"] == (t["measured"] <= t["limit"])


def test_targets_are_the_measured_ratios():
    """The speed goals read the rows: hiz_trace over the peer at roughness 0, SSCT over HZCT, HZCT over SSLR."""
    from harness.suites import bench

    cell = {"resolution": [8, 8], "roughness": 0.0}
    rows = [
        dict(cell, method="hzct", median_ms=12.0, passes={"hiz_trace": 9.0}),
        dict(cell, method="hzct@paper", median_ms=6.0, passes={"hiz_trace": 4.0}),
    ]
    ratios = [
        dict(
            cell,
            ssct_over_hzct=1.5,
            sslr_over_hzct=2.0,
            preset_paper_ssct_over_hzct=1.1,
            preset_paper_sslr_over_hzct=1.25,
        )
    ]
    peers = [dict(cell, median_ms=10.0)]
    got = [(x["name"], x["measured"], x["met"]) for x in bench.targets(rows, ratios, [], peers)]
    assert got[0][1:] == (0.9, True) and got[1][1:] == (1.2, True)  # hzct: 9/10, 12/10
    assert got[2][1:] == (0.4, True) and got[3][1:] == (0.6, True)  # hzct@paper: 4/10, 6/10
    assert got[4][1:] == (0.5, True) and got[5][1:] == (0.8, False)  # 1/2.0, 1/1.25
    assert got[6][1:] == (1.5, False) and got[7][1:] == (1.1, True)
    assert got[8][2] is None and got[9][2] is None  # no scaling fits: not measured


def test_html(bench_run):
    out, _ = bench_run
    html = (out / "bench.html").read_text()
    assert html.startswith("<!doctype html>") and html.count("<svg") >= 2
    assert "Table 1" in html and "Hermanns" in html and "Mitsuba" in html
    assert "http://" not in html.replace("http://www.w3.org", "")  # self-contained


def test_paper_table_and_ratios():
    from harness.suites import bench

    assert len(bench.PAPER_TABLE1) == 10
    assert bench.paper_ms(960, 540, 0.0, "hzct") == 1.10
    rows = [
        {"resolution": [640, 480], "roughness": 0.0, "method": m, "median_ms": v}
        for m, v in (("hzct", 2.0), ("ssct", 2.2), ("sslr", 4.0))
    ]
    rows += [
        {"resolution": [1280, 960], "roughness": 0.0, "method": m, "median_ms": 4 * v}
        for m, v in (("hzct", 2.0), ("ssct", 2.2), ("sslr", 4.0))
    ]
    fits = bench.scaling_fits(rows)
    assert all(abs(f["slope"] - 1.0) < 1e-9 and abs(f["per_pixel_largest_over_smallest"] - 1.0) < 1e-9 for f in fits)


def test_bad_arguments_write_nothing(tmp_path):
    out = tmp_path / "b"
    assert main(["bench", "--out", str(out), "--scene", "synthetic:nope", "--resolutions", "8x8"]) == 2
    assert main(["bench", "--out", str(out), "--resolutions", "0x8"]) == 2
    assert main(["bench", "--out", str(out), "--repeats", "0"]) == 2
    assert main(["bench", "--out", str(out), "--methods", "sslr,xyz"]) == 2
    assert not out.exists()


def test_time_per_ray_and_sssr_ray_counts(tmp_path):
    """--rays-per-pixel adds one SSSR column per count; every row reports its time per traced ray,
    and a glossy frame traces N rays per reflective pixel in the N-ray column (a mirror frame one)."""
    out = tmp_path / "b"
    rc = main(
        [
            "bench",
            "--out",
            str(out),
            "--scene",
            "synthetic:floor_and_wall",
            "--resolutions",
            "48x32",
            "--roughness",
            "0,0.1",
            "--methods",
            "ssct",
            "--rays-per-pixel",
            "1,4",
            "--repeats",
            "1",
            "--no-peer",
        ]
    )
    assert rc == 0
    doc = json.loads((out / "bench.json").read_text())
    assert doc["config"]["methods"] == ["ssct", "sssr/1rpp", "sssr/4rpp"]
    assert doc["config"]["settings"]["sssr/4rpp"]["rays_per_pixel"] == 4
    by = {(r["method"], r["roughness"]): r for r in doc["rows"]}
    for r in doc["rows"]:
        assert _positive(r["ns_per_ray"])
        assert r["ns_per_ray"] == pytest.approx(r["median_ms"] * 1e6 / r["rays"])
    assert by[("sssr/4rpp", 0.1)]["rays"] == 4 * by[("sssr/1rpp", 0.1)]["rays"]
    assert by[("sssr/4rpp", 0.1)]["rays_per_reflective_pixel"] == pytest.approx(4.0)
    assert by[("sssr/4rpp", 0.0)]["rays"] == by[("sssr/1rpp", 0.0)]["rays"] == by[("ssct", 0.0)]["rays"]
    html = (out / "bench.html").read_text()
    assert 'id="per-ray"' in html and "SSSR/4rpp" in html


@pytest.mark.parametrize("bad", ["0", "4,4", "x", "5000", "1,,4"])
def test_bad_ray_counts_are_named(bad, tmp_path, capsys):
    rc = main(
        [
            "bench",
            "--out",
            str(tmp_path / "b"),
            "--scene",
            "synthetic:floor_and_wall",
            "--resolutions",
            "48x32",
            "--rays-per-pixel",
            bad,
            "--repeats",
            "1",
            "--no-peer",
        ]
    )
    assert rc == 2
    assert "--rays-per-pixel" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
