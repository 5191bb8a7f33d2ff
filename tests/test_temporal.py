"""Temporal stability (harness/suites/temporal.py, `ssct-harness temporal`), on synthetic frames:
a static camera gives temporal error 0 for every (deterministic) method, a moving one gives
finite errors, and the report files are complete. Camera-path geometry without rendering."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harness.errors import HarnessError
from harness.frames.poses import posed_scene
from harness.report.temporal import render_temporal_svg, write_temporal_report
from harness.scoring.display import display
from harness.suites import temporal
from ssct import METHODS

pytestmark = pytest.mark.usefixtures("llvm_kernels")


def test_temporal_error_definition():
    rng = np.random.default_rng(0)
    a, b = (rng.uniform(0, 0.2, (6, 7, 3)).astype(np.float32) for _ in range(2))
    mask = np.ones((6, 7), bool)
    e, dI, dR = temporal.temporal_error(a, b, a, b, mask)  # the method changes exactly like the reference
    assert e == 0.0 and dI == dR > 0
    # a method frozen while the reference changes: error = the reference's change
    e, dI, dR = temporal.temporal_error(a, a, a, b, mask)
    assert dI == 0.0 and e == pytest.approx(dR)
    assert dR == pytest.approx(float(np.abs(display(b).astype(np.float64) - display(a)).mean()))
    assert all(math.isnan(v) for v in temporal.temporal_error(a, b, a, b, np.zeros((6, 7), bool)))


def test_static_camera_gives_zero_temporal_error():
    frames, path = temporal.synthetic_path(64, 36, frames=3, step=0.0)
    doc = temporal.evaluate(frames, METHODS, path=path)
    for name, s in doc["methods"].items():
        assert s["temporal"]["error"] == [0.0, 0.0], name
        assert s["temporal"]["test_change"] == [0.0, 0.0] and s["temporal"]["reference_change"] == [0.0, 0.0]
        assert s["summary"]["temporal_error"]["mean"] == 0.0
        # identical frames score identically; numpy's std of equal values may round to ~1e-17
        rel = s["per_frame"]["relmse"]
        assert len(rel) == 3 and rel[0] > 0 and rel[0] == rel[1] == rel[2], (name, rel)
        assert s["summary"]["relmse"]["std"] == pytest.approx(0.0, abs=1e-15)
    assert doc["oracle"] is None and doc["reference_floor"] is None


def test_moving_camera_and_report_files(tmp_path):
    frames, path = temporal.synthetic_path(64, 36, frames=4, step=0.15)
    # the frames really differ, and the reference changes between them
    assert not np.array_equal(frames[0].frame.color, frames[1].frame.color)
    doc = temporal.evaluate(frames, {"sslr": METHODS["sslr"], "ssct": METHODS["ssct"]}, path=path)
    for s in doc["methods"].values():
        errs = s["temporal"]["error"]
        assert len(errs) == 3 and all(math.isfinite(e) and e >= 0 for e in errs)
        assert all(r > 0 for r in s["temporal"]["reference_change"])
        assert 0 <= s["summary"]["coverage"]["mean"] <= 1
    jp, hp = write_temporal_report(doc, tmp_path / "t")
    loaded = json.loads(jp.read_text())
    assert loaded["config"]["frames"] == 4 and set(loaded["methods"]) == {"sslr", "ssct"}
    assert loaded["config"]["path"]["kind"] == "truck"
    page = hp.read_text()
    assert page.count("<svg") == 1 and "temporal error" in page and "sslr" in page
    assert (tmp_path / "t" / "temporal.svg").read_text().startswith("<svg")
    # deterministic output: the SVG is byte-identical on a second write
    svg = render_temporal_svg(doc)
    assert svg == render_temporal_svg(doc)


def test_path_checks():
    frames, _ = temporal.synthetic_path(32, 18, frames=2, step=0.0)
    with pytest.raises(HarnessError, match="at least 2"):
        temporal.evaluate(frames[:1], METHODS)
    other, _ = temporal.synthetic_path(40, 18, frames=1)
    with pytest.raises(HarnessError, match="one resolution"):
        temporal.evaluate([frames[0], other[0]], METHODS)


def test_orbit_matrices_keep_the_pivot_distance():
    M0 = np.eye(4)
    M0[:3, 3] = [0.0, 2.6, -3.4]
    pivot = np.array([0.0, 0.45, 0.9])
    mats = temporal.orbit_matrices(M0, pivot, 5, 2.0)
    assert np.array_equal(mats[0], M0)
    for M in mats:
        assert np.allclose(M[:3, :3] @ M[:3, :3].T, np.eye(3))
        assert np.linalg.norm(M[:3, 3] - pivot) == pytest.approx(np.linalg.norm(M0[:3, 3] - pivot))
        assert M[1, 3] == pytest.approx(2.6)  # about the vertical axis
    # consecutive frames are 2 degrees apart about the pivot
    a, b = mats[1][:3, 3] - pivot, mats[2][:3, 3] - pivot
    ang = math.degrees(math.atan2(a[2] * b[0] - a[0] * b[2], a[0] * b[0] + a[2] * b[2]))
    assert abs(ang) == pytest.approx(2.0)


def test_posed_scene_moves_only_the_camera():
    from harness.frames.backend import init_backend

    init_backend("cpu")
    import scenes

    base = scenes.get_scene("cylinder")
    M0 = temporal._camera_to_world(base, 32, 18, 0.1)
    M1 = temporal.orbit_matrices(M0, M0[:3, 3] + 4 * M0[:3, 2], 2, 3.0)[1]
    posed = posed_scene(base, M1, "test-1")
    d0, d1 = base.mitsuba_dict(32, 18, 0.1), posed.mitsuba_dict(32, 18, 0.1)
    assert set(d0) == set(d1)
    assert np.allclose(np.asarray(d1["sensor"]["to_world"].matrix).reshape(4, 4), M1, atol=1e-6)
    assert posed.content_hash(32, 18, 0.1) != base.content_hash(32, 18, 0.1)
    same = posed_scene(base, M0, "test-0")
    assert np.allclose(
        np.asarray(same.mitsuba_dict(32, 18, 0.1)["sensor"]["to_world"].matrix).reshape(4, 4), M0, atol=1e-6
    )


def test_temporal_command_synthetic(tmp_path, monkeypatch, capsys):
    from harness.cli import main as cli

    assert "temporal" in cli.COMMANDS
    out = tmp_path / "tmp"
    assert (
        cli.main(
            [
                "temporal",
                "--synthetic",
                "--frames",
                "3",
                "--resolution",
                "48x27",
                "--methods",
                "hzct",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "temporal.json").is_file() and (out / "temporal.html").is_file()
    assert "hzct" in capsys.readouterr().out
    bad = tmp_path / "bad"
    for argv in (
        ["--frames", "1"],
        ["--resolution", "4x4"],
        ["--scene", "kitchen"],
        ["--roughness", "0,0.1"],
        ["--methods", "rtx"],
    ):
        assert cli.main(["temporal", "--out", str(bad)] + argv) == 2
    assert not bad.exists()


class Half:
    """A stand-in method: half the mirror image (so it changes like the reference, at half the size)."""

    def default_settings(self):
        return None

    def __call__(self, frame, settings):
        from ssct.frame import Reflection

        H, W = frame.shape
        return Reflection(np.full((H, W, 3), 0.5, np.float32) * frame.color, np.ones((H, W), np.float32), {}, {})


def test_temporal_page_has_frames_and_error_maps(tmp_path):
    frames, path = temporal.synthetic_path(48, 27, frames=3, roughness=0.0, step=0.1)
    images = {}
    doc = temporal.evaluate(frames, {"half": Half()}, path=path, images=images)
    assert len(images["half"]) == 3 and len(images["reference"]) == 3
    # the per-pixel map is where the temporal error comes from
    emap = temporal.temporal_error_map(images["half"][:2], images["reference"][:2], images["mask"][:2])
    both = images["mask"][0] & images["mask"][1]
    assert np.nanmean(emap[both]) == pytest.approx(doc["methods"]["half"]["temporal"]["error"][0], rel=1e-6)
    assert np.isnan(emap[~both]).all()
    _, hp = write_temporal_report(doc, tmp_path / "t", images)
    page = hp.read_text()
    assert page.count('class="viewer-data">{') == 1 and 'aria-label="exposure"' in page
    assert 'data-layer="t-half-temporal"' in page and 'data-layer="t-reference-2"' in page
    assert "http://" not in page.replace("http://www.w3.org", "")


def test_accumulation_with_and_without_on_a_static_camera(tmp_path):
    """--accumulate: a deterministic method accumulates to itself on a static camera; SSSR runs
    with seed = base + frame index, its noise changes every frame before accumulation and far less
    after it; both series are in the JSON and on the page."""
    from harness.suites.accumulate import AccumulateSettings

    frames, path = temporal.synthetic_path(48, 27, frames=3, step=0.0, roughness=0.1)
    images = {}
    st = AccumulateSettings(blend=0.2)
    doc = temporal.evaluate(
        frames, {"sssr": METHODS["sssr"], "sslr": METHODS["sslr"]}, path=path, images=images, accumulate=st
    )
    assert doc["config"]["accumulation"]["blend"] == 0.2 and doc["config"]["accumulation"]["clamp"] == "minmax"
    sl = doc["methods"]["sslr"]
    a = sl["accumulation"]
    assert a["seeds"] is None and a["history_used"][0] == 0.0 and a["history_used"][1] > 0.9
    assert a["without"]["temporal"]["error"] == sl["temporal"]["error"] == [0.0, 0.0]
    assert max(a["with"]["temporal"]["error"]) < 1e-6
    assert a["with"]["per_frame"]["relmse"] == pytest.approx(sl["per_frame"]["relmse"], rel=1e-5)
    ss = doc["methods"]["sssr"]
    b = ss["accumulation"]
    base = METHODS["sssr"].default_settings().seed
    assert b["seeds"] == [base, base + 1, base + 2]
    assert ss["temporal"]["error"] == [0.0, 0.0]  # one seed: the noise is frozen
    assert b["without"]["per_frame"]["relmse"][0] == ss["per_frame"]["relmse"][0]  # frame 0 has the base seed
    wo, wi = b["without"]["summary"]["temporal_error"]["mean"], b["with"]["summary"]["temporal_error"]["mean"]
    assert wo > 0 and wi < 0.5 * wo, (wi, wo)
    assert b["with"]["summary"]["history_used"]["mean"] > 0.9
    assert {"sssr:seeded", "sssr:accumulated", "sslr:accumulated"} <= set(images) and "sslr:seeded" not in images
    jp, hp = write_temporal_report(doc, tmp_path / "t", images)
    loaded = json.loads(jp.read_text())
    assert loaded["methods"]["sssr"]["accumulation"]["with"]["summary"]["flip_hdr"]["mean"] > 0
    page = hp.read_text()
    assert "SSSR + accumulation" in page and "SSSR, seed per frame" in page and "SSLR + accumulation" in page
    assert "SSLR, seed per frame" not in page and 'data-layer="t-sssr_accumulated-temporal"' in page
    from harness.report.hub import temporal_rows

    hub = [r["method"] for r in temporal_rows(loaded)["rows"]]
    assert hub == ["SSSR", "SSSR, seed per frame", "SSSR + accumulation", "SSLR", "SSLR + accumulation"]
    with pytest.raises(TypeError, match="AccumulateSettings"):
        temporal.evaluate(frames, {"sslr": METHODS["sslr"]}, accumulate={"blend": 0.1})


def test_temporal_command_accumulate(tmp_path, capsys):
    from harness.cli import main as cli

    out = tmp_path / "acc"
    assert (
        cli.main(
            [
                "temporal",
                "--synthetic",
                "--frames",
                "2",
                "--resolution",
                "32x18",
                "--methods",
                "sslr",
                "--accumulate",
                "--blend",
                "0.5",
                "--clamp",
                "variance",
                "--motion",
                "reflection",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads((out / "temporal.json").read_text())
    assert doc["config"]["accumulation"]["blend"] == 0.5 and doc["config"]["accumulation"]["clamp"] == "variance"
    assert doc["config"]["accumulation"]["motion"] == "reflection"
    assert "sslr + accumulation" in capsys.readouterr().out
    bad = tmp_path / "bad"
    for argv in (
        ["--blend", "0"],
        ["--blend", "2"],
        ["--depth-tolerance", "-1"],
        ["--clamp-k", "0"],
        ["--normal-cos", "3"],
    ):
        assert cli.main(["temporal", "--synthetic", "--accumulate", "--out", str(bad)] + argv) == 2
    assert "--normal-cos: AccumulateSettings.normal_cos" in capsys.readouterr().err
    assert not bad.exists()
