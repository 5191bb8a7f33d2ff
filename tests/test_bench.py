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
    assert cfg["methods"] == ["ssct", "hzct", "sslr", "sssr", "ssct@paper", "hzct@paper", "sslr@paper"]
    assert len(doc["rows"]) == 2 * 2 * 7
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
    assert len(names) == 11 and any("Mitsuba's ray cast" in n for n in names)
    assert sum("fetches per pixel" in n for n in names) == 4  # the work twin of each time growth
    for t in doc["targets"]:  # all measured: every method and the peer ran
        assert t["measured"] is not None and math.isfinite(t["measured"]) and t["met"] in (True, False), t
        assert t["met"] == (t["measured"] <= t["limit"])


def test_targets_are_the_measured_ratios():
    """The speed goals read the rows' minima: SSCT over HZCT, SSLR over its preset, time per pixel
    from the smallest to the largest resolution, HZCT over Mitsuba's ray cast at the largest."""
    from harness.suites import bench_targets

    def row(res, method, ms, fetches=None):
        r = {"resolution": list(res), "roughness": 0.0, "method": method, "min_ms": ms}
        return {**r, "fetches_per_reflective_pixel": fetches} if fetches else r

    small, big = (8, 8), (16, 16)  # 4x the pixels
    rows = [
        row(small, "hzct", 10.0, 40.0),
        row(small, "ssct", 12.0),
        row(small, "sslr", 30.0),
        row(small, "sslr@paper", 20.0),
        row(big, "hzct", 44.0, 52.0),
        row(big, "ssct", 66.0),
        row(big, "sslr", 100.0),
        row(big, "sslr@paper", 80.0),
        row(small, "sssr", 5.0),
    ]
    peers = [
        {"resolution": list(small), "roughness": 0.0, "min_ms": 9.0},
        {"resolution": list(big), "roughness": 0.0, "min_ms": 40.0},
    ]
    got = {
        x["name"].split(" ")[0]
        + ("/px" if "time per pixel" in x["name"] else "/fetch" if "fetches per" in x["name"] else ""): (
            x["measured"],
            x["met"],
        )
        for x in bench_targets.targets(rows, peers)
    }
    assert got["SSCT"] == (pytest.approx(1.5), False)  # 66 / 44 is the worse cell (12 / 10 = 1.2)
    assert got["SSLR"] == (pytest.approx(1.5), True)  # 30 / 20; 100 / 80 = 1.25
    assert got["HZCT/px"] == (pytest.approx(1.1), True)  # (44 / 256) / (10 / 64)
    assert got["SSCT/px"] == (pytest.approx(1.375), False) and got["SSLR/px"] == (pytest.approx(100 / 120), True)
    assert got["SSSR/px"] == (None, None)  # one resolution: not measured
    # the work counters' growth: 52 / 40 fetches per pixel (time grows 1.1x, work 1.3x)
    assert got["HZCT/fetch"] == (pytest.approx(1.3), False) and got["SSCT/fetch"] == (None, None)
    assert got["HZCT's"] == (pytest.approx(1.1), True)  # 44 / 40 at the largest resolution
    assert bench_targets.targets([], []) and all(t["met"] is None for t in bench_targets.targets([], []))


def test_targets_report_the_median_of_per_round_ratios():
    """``round_median``: per cell the median over the rounds of one round's two runs' ratio (both
    ran in the same spell of the machine), the worst cell's; the verdict stays on the minima. A
    round where both ran slow moves the minima's ratio but not the per-round one."""
    from harness.suites import bench_targets

    def row(res, method, runs, fetches=None):
        r = {"resolution": list(res), "roughness": 0.0, "method": method, "min_ms": min(runs), "runs_ms": runs}
        return {**r, "fetches_per_reflective_pixel": fetches} if fetches else r

    small, big = (8, 8), (16, 16)  # 4x the pixels
    # hzct's fastest run (8) falls in a round where ssct ran slow (14): minima 12 / 8 = 1.5,
    # per round 12/10, 14/8, 13/10 -> median 1.3 (the big cell: 1.1 either way)
    rows = [
        row(small, "hzct", [10.0, 8.0, 10.0], 40.0),
        row(small, "ssct", [12.0, 14.0, 13.0]),
        row(big, "hzct", [40.0, 40.0, 48.0], 52.0),
        row(big, "ssct", [44.0, 44.0, 52.8]),
        row(small, "sslr", [30.0, 30.0, 30.0]),
        row(small, "sslr@paper", [20.0, 25.0, 30.0]),
    ]
    peers = [{"resolution": list(big), "roughness": 0.0, "min_ms": 20.0, "runs_ms": [20.0, 40.0, 24.0]}]
    got = {
        t["name"].split(" ")[0]
        + ("/px" if "time per pixel" in t["name"] else "/fetch" if "fetches" in t["name"] else ""): t
        for t in bench_targets.targets(rows, peers)
    }
    assert got["SSCT"]["measured"] == pytest.approx(1.5) and got["SSCT"]["round_median"] == pytest.approx(1.3)
    assert got["SSCT"]["met"] is False  # the verdict reads the minima (1.5 > 1.3)
    assert got["SSLR"]["measured"] == pytest.approx(1.5) and got["SSLR"]["round_median"] == pytest.approx(1.2)
    # per pixel: (40 / 256) / (10 / 64) = 1.0, (40 / 256) / (8 / 64) = 1.25, (48 / 256) / (10 / 64) = 1.2
    assert got["HZCT/px"]["round_median"] == pytest.approx(1.2)
    assert got["HZCT/px"]["measured"] == pytest.approx((40 / 256) / (8 / 64))
    assert got["HZCT's"]["measured"] == pytest.approx(2.0) and got["HZCT's"]["round_median"] == pytest.approx(2.0)
    assert "round_median" not in got["HZCT/fetch"]  # exact counters have no rounds
    # rows without per-round runs: not measured per round
    bare = [{k: v for k, v in r.items() if k != "runs_ms"} for r in rows]
    assert bench_targets.targets(bare, [])[0]["round_median"] is None


def test_html(bench_run):
    out, _ = bench_run
    html = (out / "bench.html").read_text()
    assert html.startswith("<!doctype html>") and html.count("<svg") >= 2
    assert "Table 1" in html and "Hermanns" in html and "Mitsuba" in html
    assert "http://" not in html.replace("http://www.w3.org", "")  # self-contained
    # the targets table: each timed goal's median of per-round ratios beside its ratio of minima
    doc = json.loads((out / "bench.json").read_text())
    timed = [t for t in doc["targets"] if t.get("round_median") is not None]
    assert "<th>per round</th>" in html and timed
    assert all(f"{t['round_median']:.3f}" in html for t in timed)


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
