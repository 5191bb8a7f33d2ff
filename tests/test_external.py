"""Export and import end to end: `export` writes a case's G-buffer, the standalone example
(examples/external_march.py: numpy + OpenEXR, no harness import) traces it, and `compare
--external` scores what it wrote exactly as it scores a built-in, beside the example plugin
(examples/plugin_march.py), which `check` also gates. Bad results (wrong size or channels,
a missing case, NaN, negative, malformed timings, not an EXR) exit 2 naming the file, writing
nothing. One Mitsuba render (cylinder, 64x36, 16 spp) in a cache of this module's own.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from harness.cli.main import main
from harness.io import exchange
from harness.scoring import metrics, verdict

REPO = Path(__file__).resolve().parents[1]
CASE = ["--scenes", "cylinder", "--resolution", "64x36", "--roughness", "0.1", "--spp", "16"]
PLUGIN = "examples.plugin_march:march"


def read(path: Path) -> dict:
    return {k: v.pixels for k, v in OpenEXR.File(str(path), separate_channels=True).channels().items()}


def write(path: Path, name: str, pixels) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {name: np.ascontiguousarray(pixels)}
    ).write(str(path))


@pytest.fixture(autouse=True)
def _repo_cwd(monkeypatch):
    monkeypatch.chdir(REPO)


# -- the export contract, on an analytic frame (no Mitsuba render) -------------------------------------


def test_export_files_hold_the_frame_and_the_matrices_project_like_it(tmp_path):
    from harness.frames.backend import init_backend

    init_backend("cpu")
    from harness.suites.stability_cases import get_case

    frame = get_case("hits_on_sky").build().frame  # 48x32: a mirror floor under an open sky
    frame = frame.replace(roughness=np.where(frame.reflective, 0.2, 0).astype(np.float32))
    files = exchange.export_files(frame, scene="floor", roughness=0.2)
    assert sorted(files) == sorted(
        f"floor_r0.2/{n}"
        for n in (
            "color.exr",
            "depth.exr",
            "normal.exr",
            "roughness.exr",
            "specular_albedo.exr",
            "reflective.exr",
            "camera.json",
            "README.txt",
        )
    )
    for name, data in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(data)
    d = tmp_path / "floor_r0.2"
    rgb = lambda ch: np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)
    assert np.array_equal(rgb(read(d / "color.exr")), frame.color)
    assert np.array_equal(read(d / "depth.exr")["Z"], frame.depth)  # inf on sky, kept
    assert np.isinf(frame.depth).any()
    geo = np.isfinite(frame.depth)
    assert np.array_equal(rgb(read(d / "normal.exr"))[geo], frame.normal[geo])
    assert np.array_equal(read(d / "roughness.exr")["Y"], frame.roughness)
    assert np.array_equal(rgb(read(d / "specular_albedo.exr")), frame.specular_albedo)
    assert np.array_equal(read(d / "reflective.exr")["Y"] > 0.5, frame.reflective)

    cam = json.loads((d / "camera.json").read_text())
    c = frame.camera
    assert (cam["width"], cam["height"], cam["fov"], cam["near"], cam["far"]) == (48, 32, c.fov_x, c.near, c.far)
    assert np.allclose(cam["world_to_view"], c.world_to_view)
    rng = np.random.default_rng(1)
    view = np.stack([rng.uniform(-2, 2, 50), rng.uniform(-1, 1, 50), rng.uniform(c.near * 2, 50, 50)], axis=-1)
    world = np.linalg.solve(c.world_to_view, np.c_[view, np.ones(50)].T).T
    want = c.project(view)
    W, H = 48, 32
    for api in ("direct3d", "opengl"):
        clip = np.array(cam[api]["projection"]) @ np.array(cam[api]["world_to_view"]) @ world.T
        ndc = clip[:3] / clip[3]
        assert np.allclose(np.c_[(ndc[0] + 1) * W / 2, (1 - ndc[1]) * H / 2], want, atol=1e-9), api
    d3d = np.array(cam["direct3d"]["projection"]) @ np.c_[view, np.ones(50)].T
    assert np.allclose(d3d[2] / d3d[3], c.post_projective_depth(view[:, 2]))  # D3D depth in [0, 1]
    gl = np.array(cam["opengl"]["projection"])
    for z, z_ndc in ((c.near, -1.0), (c.far, 1.0)):  # GL eye z = -view z
        p = gl @ np.array([0.0, 0.0, -z, 1.0])
        assert math.isclose(p[2] / p[3], z_ndc, abs_tol=1e-9)
    text = (d / "README.txt").read_text()
    assert "row 0 at the TOP" in text and "(j + 0.5, i + 0.5)" in text and "48x32" in text


# -- end to end through Mitsuba ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """export -> examples/external_march.py -> compare --external, with the plugin beside it."""
    root = tmp_path_factory.mktemp("external")
    cache, gbuf, mine, out = root / "cache", root / "gbuf", root / "mine", root / "report"
    assert main(["export", *CASE, "--cache-dir", str(cache), "--out", str(gbuf)]) == 0
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "examples/external_march.py", str(gbuf), str(mine)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert (
        main(
            [
                "compare",
                *CASE,
                "--cache-dir",
                str(cache),
                "--methods",
                f"sslr,{PLUGIN}",
                "--no-sweep",
                "--runs",
                "1",
                "--external",
                f"mine={mine}",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return {
        "root": root,
        "cache": cache,
        "gbuf": gbuf,
        "mine": mine,
        "out": out,
        "results": json.loads((out / "results.json").read_text()),
    }


def test_the_example_does_not_import_the_harness():
    src = (REPO / "examples" / "external_march.py").read_text()
    imports = {l.split()[1].split(".")[0] for l in src.splitlines() if l.startswith(("import ", "from "))}
    assert imports <= {"__future__", "argparse", "json", "sys", "time", "pathlib", "numpy", "OpenEXR"}, imports


def test_external_and_plugin_are_scored_beside_the_builtins(run):
    doc = run["results"]
    assert doc["config"]["methods"] == ["sslr", PLUGIN, "mine"]
    assert doc["config"]["external"] == {"mine": str(run["mine"])}
    by = {r["method"]: r for r in doc["results"]}
    assert set(by) == {"sslr", PLUGIN, "mine"}
    timings = json.loads((run["mine"] / "cylinder_r0.1" / "timings.json").read_text())
    assert by["mine"]["time_ms"]["total"] == timings["total_ms"] and by["mine"]["time_ms"]["passes"] == {
        "march": timings["passes_ms"]["march"]
    }
    for r in by.values():
        assert r["metrics"]["nonfinite"] == 0 and set(r["metrics"]) == set(by["sslr"]["metrics"])
        assert set(r["classes"]) == set(by["sslr"]["classes"]) and set(r["interval"]) == set(by["sslr"]["interval"])
    # both examples find most of what the oracle finds: far better than returning nothing
    html = (run["out"] / "index.html").read_text()
    assert "MINE" in html and PLUGIN.upper() in html


def test_external_is_scored_exactly_like_the_builtin_it_copies(run, tmp_path, cli):
    """The SSLR output written as an external method's files gets SSLR's scores, every metric."""
    import scenes
    from harness.frames import cache as references
    from harness.frames.backend import init_backend
    from ssct import METHODS

    init_backend("cpu")
    frame, refs = references.get_references(scenes.get_scene("cylinder"), 64, 36, 0.1, spp=16, cache_dir=run["cache"])
    r = METHODS["sslr"](frame)
    d = tmp_path / "copy" / "cylinder_r0.1"
    write(d / "radiance.exr", "RGB", r.radiance.astype(np.float32))
    write(d / "coverage.exr", "Y", r.coverage.astype(np.float32))
    rc, stdout, stderr = cli(
        [
            "compare",
            *CASE,
            "--cache-dir",
            run["cache"],
            "--methods",
            "sslr",
            "--no-sweep",
            "--runs",
            "1",
            "--external",
            f"copy={tmp_path / 'copy'}",
            "--out",
            tmp_path / "rep",
        ]
    )
    assert rc == 0, stderr
    by = {x["method"]: x for x in json.loads((tmp_path / "rep" / "results.json").read_text())["results"]}
    assert by["copy"]["metrics"] == by["sslr"]["metrics"]
    assert by["copy"]["classes"] == by["sslr"]["classes"] and by["copy"]["interval"] == by["sslr"]["interval"]
    # and the example's own score is what metrics.score gives for its file
    mine = read(run["mine"] / "cylinder_r0.1" / "radiance.exr")
    test = frame.specular_albedo * np.stack([mine["R"], mine["G"], mine["B"]], axis=-1)
    want = verdict.score_output(test, verdict.Truth.of(refs, frame.reflective)).metrics  # against both seeds
    got = {x["method"]: x for x in run["results"]["results"]}["mine"]["metrics"]
    assert got["relmse"] == pytest.approx(want["relmse"], rel=1e-6)
    assert got["flip_hdr"] == pytest.approx(want["flip_hdr"], rel=1e-6)
    nothing = metrics.score(np.zeros_like(test), refs.reflection, frame.reflective)
    assert got["relmse"] < 0.5 * nothing["relmse"]


def test_an_untimed_external_has_no_time(run, tmp_path, cli):
    d = tmp_path / "bare" / "cylinder_r0.1"
    d.mkdir(parents=True)
    shutil.copy(run["mine"] / "cylinder_r0.1" / "radiance.exr", d / "radiance.exr")  # no coverage, no timings
    rc, stdout, stderr = cli(
        [
            "compare",
            *CASE,
            "--cache-dir",
            run["cache"],
            "--methods",
            "none",
            "--no-sweep",
            "--runs",
            "1",
            "--external",
            f"bare={tmp_path / 'bare'}",
            "--out",
            tmp_path / "rep",
        ]
    )
    assert rc == 0, stderr
    (r,) = json.loads((tmp_path / "rep" / "results.json").read_text())["results"]
    assert r["method"] == "bare" and r["time_ms"] == {"total": None, "passes": {}, "source": "none given"}
    # the summary's ms column of the external's row is a dash
    assert any("bare" in line.lower() and line.split()[-1] == "–" for line in stdout.splitlines()), stdout
    cov = read(d / "radiance.exr")["R"] > 0
    assert r["metrics"]["nonfinite"] == 0 and cov.any()


def test_check_gates_a_plugin(run, tmp_path, cli):
    from harness.suites import gate

    bounds = (
        "relmse = { max = 1e3 }\nflip_hdr = { max = 1.0 }\nflip_ldr = { max = 1.0 }\n"
        "delta_e_itp = { max = 1e3 }\nssim = { min = -1.0 }\npsnr = { min = 0.0 }\n"
        "coverage = { min = 0.0 }\nnonfinite = { max = 0 }\n"
    )
    head = (
        f'[ci]\nscenes = ["cylinder"]\nmethods = ["{PLUGIN}"]\nresolution = [64, 36]\nroughness = 0.1\n'
        f'spp = 16\nmetric_config = "{gate.metric_config_digest()}"\n\n[defaults]\n{bounds}\n'
    )
    ok = tmp_path / "ok.toml"
    ok.write_text(head + f'[cylinder."{PLUGIN}"]\nrelmse = {{ max = 1.0 }}\n')
    rc, stdout, stderr = cli(["check", "--thresholds", ok, "--no-baselines", "--cache-dir", run["cache"]])
    assert rc == 0, stdout + stderr
    assert PLUGIN in stdout
    tight = tmp_path / "tight.toml"
    tight.write_text(head + f'[cylinder."{PLUGIN}"]\nrelmse = {{ max = 1e-9 }}\n')
    rc, stdout, stderr = cli(["check", "--thresholds", tight, "--no-baselines", "--cache-dir", run["cache"]])
    assert rc == 1 and PLUGIN in stdout and "relmse" in stdout


# -- bad results: exit 2 naming the file, nothing written -------------------------------------------


def _bad(kind: str, d: Path, good: Path) -> str:
    """Make the case folder ``d`` bad in one way; returns the file the message must name."""
    rad = np.stack([read(good / "radiance.exr")[c] for c in "RGB"], axis=-1)
    if kind == "missing_case":
        shutil.copytree(good, d.parent / "cylinder_r0.2")  # results for another roughness only
        return str(d)
    d.mkdir(parents=True)
    shutil.copy(good / "coverage.exr", d / "coverage.exr")
    target = d / "radiance.exr"
    if kind == "wrong_size":
        write(target, "RGB", rad[:, :-1].copy())
    elif kind == "rgba":
        write(target, "RGBA", np.concatenate([rad, np.ones_like(rad[..., :1])], axis=-1))
    elif kind == "one_channel":
        write(target, "Y", rad[..., 0].copy())
    elif kind == "nan":
        rad[3, 5, 1] = np.nan
        write(target, "RGB", rad)
    elif kind == "negative":
        rad[0, 0, 0] = -1.0
        write(target, "RGB", rad)
    elif kind == "not_exr":
        target.write_bytes(b"P6\n64 36\n255\n" + bytes(64 * 36 * 3))
    else:
        write(target, "RGB", rad)
        if kind == "coverage_above_1":
            target = d / "coverage.exr"
            write(target, "Y", np.full(rad.shape[:2], 1.5, np.float32))
        elif kind == "coverage_size":
            target = d / "coverage.exr"
            write(target, "Y", np.ones((36, 63), np.float32))
        elif kind == "timings":
            target = d / "timings.json"
            target.write_text('{"total_ms": 3.0, "passes_ms": {"trace": 1.0}}')
        elif kind == "timings_nan":
            target = d / "timings.json"
            target.write_text('{"total_ms": NaN}')
    return str(target)


BAD = {
    "missing_case": r"is missing: no results for cylinder at roughness 0.1",
    "wrong_size": r"is 63x36 pixels, expected 64x36",
    "rgba": r"has 4 channels \(A, B, G, R\), expected 3 \(R, G, B\)",
    "one_channel": r"has 1 channel \(Y\), expected 3 \(R, G, B\)",
    "nan": r": 1 of 2304 pixels are NaN",
    "negative": r": 1 of 2304 pixels are negative",
    "not_exr": r"is not an OpenEXR file",
    "coverage_above_1": r"2304 of 2304 pixels are above 1",
    "coverage_size": r"is 63x36 pixels, expected 64x36",
    "timings": r"passes_ms add up to 1 ms, total_ms is 3",
    "timings_nan": r"total_ms = nan is not a finite number",
}


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_external_results_exit_2_naming_the_file(kind, run, tmp_path, cli, snapshot):
    import re

    d = tmp_path / "ext" / "cylinder_r0.1"
    named = _bad(kind, d, run["mine"] / "cylinder_r0.1")
    out = tmp_path / "out"
    shutil.copytree(run["out"], out)  # an earlier report, to be kept byte for byte
    before = snapshot(out, run["cache"])
    rc, stdout, stderr = cli(
        [
            "compare",
            *CASE,
            "--cache-dir",
            run["cache"],
            "--methods",
            "sslr",
            "--no-sweep",
            "--runs",
            "1",
            "--external",
            f"ext={tmp_path / 'ext'}",
            "--out",
            out,
        ]
    )
    assert rc == 2, stderr
    assert "Traceback" not in stderr and named in stderr, stderr
    assert re.search(BAD[kind], stderr), stderr
    assert snapshot(out, run["cache"]) == before


@pytest.mark.parametrize(
    "args, message",
    [
        (["--external", "mine"], r"--external 'mine': expected NAME=DIR"),
        (["--external", "sslr={mine}"], r"--external 'sslr' is also a method of --methods"),
        (["--external", "a={mine}", "--external", "a={mine}"], r"--external 'a' is given twice"),
        (["--external", "a b={mine}"], r"may hold letters, digits"),
        (["--external", "a={mine}/nope"], r"is not a folder"),
    ],
)
def test_bad_external_arguments_exit_2(args, message, run, tmp_path, cli):
    import re

    out = tmp_path / "out"
    rc, stdout, stderr = cli(
        [
            "compare",
            *CASE,
            "--cache-dir",
            run["cache"],
            "--methods",
            "sslr",
            "--no-sweep",
            "--runs",
            "1",
            *[a.format(mine=run["mine"]) for a in args],
            "--out",
            out,
        ]
    )
    assert rc == 2 and re.search(message, stderr), stderr
    assert not out.exists()


def test_export_bad_input_leaves_out_unchanged(run, tmp_path, cli, snapshot):
    out = tmp_path / "gbuf"
    shutil.copytree(run["gbuf"], out)
    before = snapshot(out)
    rc, stdout, stderr = cli(["export", "--scenes", "cylinder,nosuch", "--resolution", "64x36", "--out", out])
    assert rc == 2 and "unknown scene 'nosuch'" in stderr
    rc, stdout, stderr = cli(["export", *CASE[:-2], "--spp", "0", "--out", out])
    assert rc == 2 and "--spp must be >= 1" in stderr
    assert snapshot(out) == before
