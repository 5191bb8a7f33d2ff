"""--scene-file: a user's Mitsuba XML behind the Scene interface; bad files fail early and cleanly."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from harness.errors import HarnessError

pytestmark = pytest.mark.usefixtures("cpu_backend")


GOOD = """<scene version="3.0.0">
  <default name="resx" value="640"/>
  <integrator type="path"/>
  <sensor type="perspective">
    <float name="fov" value="60"/>
    <transform name="to_world"><lookat origin="0, 2, -4" target="0, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm">
      <integer name="width" value="$resx"/><integer name="height" value="360"/>
      <rfilter type="gaussian"/>
    </film>
  </sensor>
  <bsdf type="twosided" id="metal">
    <bsdf type="roughconductor"><float name="alpha" value="0.2"/><string name="distribution" value="beckmann"/></bsdf>
  </bsdf>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="4"/></transform>
    <ref id="metal"/>
  </shape>
  <shape type="obj" id="tile">
    <string name="filename" value="tile.obj"/>
    <transform name="to_world"><translate x="0" y="0.01" z="1"/></transform>
    <bsdf type="plastic"/>
  </shape>
  <shape type="sphere" id="ball">
    <point name="center" x="1" y="0.5" z="1"/><float name="radius" value="0.5"/>
    <bsdf type="principled"><float name="roughness" value="0.3"/></bsdf>
  </shape>
  <shape type="cube" id="box">
    <transform name="to_world"><translate x="-1" y="0.4" z="1"/><scale value="0.4"/></transform>
    <bsdf type="diffuse"/>
  </shape>
  <emitter type="directional"><vector name="direction" x="0.3" y="-1" z="0.5"/></emitter>
</scene>
"""

TILE = "v -0.5 0 -0.5\nv 0.5 0 -0.5\nv 0.5 0 0.5\nv -0.5 0 0.5\nf 1 4 3\nf 1 3 2\n"


@pytest.fixture()
def good(tmp_path) -> pathlib.Path:
    (tmp_path / "tile.obj").write_text(TILE)
    p = tmp_path / "good.xml"
    p.write_text(GOOD)
    return p


def _write(tmp_path, text, name="s.xml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_file_detection_and_overrides(good):
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.scene_file import load_scene_file

    s = load_scene_file(good)
    assert s.name == "good" and s.default_roughness is None
    found = {g["shape"]: g for g in s.glossy}
    assert set(found) == {"floor", "tile", "ball"}  # the cube is diffuse
    assert found["floor"]["alpha"] == pytest.approx(0.2) and found["tile"]["alpha"] == 0.0
    assert found["ball"]["alpha"] == pytest.approx(0.09)  # principled: alpha = roughness^2
    assert any("principled" in w for w in s.warnings)
    # resolution and filter come from the CLI, not the file
    sc = s.load(40, 24)
    film = sc.sensors()[0].film()
    assert tuple(film.size()) == (40, 24) and film.rfilter().class_name() == "BoxFilter"
    g = trace_gbuffer(sc)
    assert g.roughness[g.shape == "floor"] == pytest.approx(0.2)
    # a roughness override reaches every glossy BSDF (smooth plastic becomes rough, principled by sqrt)
    s3 = load_scene_file(good, roughness=0.25)
    assert not [w for w in s3.warnings if "did not reach" in w]
    g3 = trace_gbuffer(s3.load(40, 24))
    for name in ("floor", "tile", "ball"):
        np.testing.assert_allclose(g3.roughness[g3.shape == name], 0.25, rtol=1e-5)
    assert g3.reflective[g3.shape == "tile"].all() and not g3.reflective[g3.shape == "box"].any()
    # and 0 makes them mirrors
    g0 = trace_gbuffer(load_scene_file(good, roughness=0.0).load(40, 24))
    assert np.all(g0.roughness[(g0.shape == "floor") | (g0.shape == "tile")] == 0)


def test_content_hash_follows_the_file_and_what_it_references(good):
    from harness.frames.scene_file import load_scene_file

    s = load_scene_file(good)
    h = s.content_hash(40, 24)
    assert h == load_scene_file(good).content_hash(40, 24)
    assert h != s.content_hash(41, 24) and h != s.content_hash(40, 24, 0.3)
    (good.parent / "tile.obj").write_text(TILE.replace("0.5 0 0.5", "0.6 0 0.5"))
    assert load_scene_file(good).content_hash(40, 24) != h
    assert s.mitsuba_dict(40, 24)["type"] == "scene"


@pytest.mark.parametrize(
    "kind,match",
    [
        ("missing", "does not exist"),
        ("directory", "not a regular file"),
        ("binary", "not UTF-8"),
        ("malformed", r"not well-formed XML \(line 3"),
        ("not-a-scene", "root element is <shape>"),
        ("unknown-plugin", "Mitsuba cannot load scene file .*wobble"),
        ("missing-mesh", "Mitsuba cannot load scene file .*nope.obj"),
        ("no-glossy", "has no glossy surface"),
        ("rough-principled-only", "has no glossy surface"),
        ("orthographic", "only 'perspective'"),
        ("no-sensor", "has no <sensor>"),
    ],
)
def test_bad_files_raise_harness_error(tmp_path, kind, match):
    from harness.frames.scene_file import load_scene_file

    diffuse_only = (
        GOOD.replace('<ref id="metal"/>', '<bsdf type="diffuse"/>')
        .replace('<bsdf type="plastic"/>', '<bsdf type="diffuse"/>')
        .replace('<float name="roughness" value="0.3"/>', '<float name="roughness" value="0.9"/>')
    )
    (tmp_path / "tile.obj").write_text(TILE)
    path = {
        "missing": lambda: tmp_path / "nope.xml",
        "directory": lambda: tmp_path,
        "binary": lambda: (tmp_path / "b.xml").write_bytes(b"\xff\xfe<scene>\x00") and tmp_path / "b.xml",
        "malformed": lambda: _write(tmp_path, '<scene version="3.0.0">\n  <shape type="sphere">\n  </scene>\n'),
        "not-a-scene": lambda: _write(tmp_path, '<shape type="sphere"/>'),
        "unknown-plugin": lambda: _write(tmp_path, GOOD.replace('type="cube"', 'type="wobble"')),
        "missing-mesh": lambda: _write(tmp_path, GOOD.replace("tile.obj", "nope.obj")),
        "no-glossy": lambda: _write(
            tmp_path,
            diffuse_only.replace(
                '<bsdf type="principled"><float name="roughness" value="0.9"/></bsdf>', '<bsdf type="diffuse"/>'
            ),
        ),
        "rough-principled-only": lambda: _write(tmp_path, diffuse_only),
        "orthographic": lambda: _write(
            tmp_path, GOOD.replace('<sensor type="perspective">', '<sensor type="orthographic">')
        ),
        "no-sensor": lambda: _write(tmp_path, '<scene version="3.0.0"><shape type="sphere"/></scene>'),
    }[kind]()
    with pytest.raises(HarnessError, match=match):
        load_scene_file(path)


def test_unreadable_file(good, monkeypatch):
    import os

    from harness.frames.scene_file import load_scene_file

    real_open = os.open

    def denied(path, *args, **kw):  # the scene file alone is refused, as by its permissions
        if os.fspath(path) == os.fspath(good):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_open(path, *args, **kw)

    monkeypatch.setattr(os, "open", denied)
    with pytest.raises(HarnessError, match="cannot read scene file .*Permission denied"):
        load_scene_file(good)


def test_bad_roughness():
    from harness.frames.scene_file import load_scene_file

    with pytest.raises(HarnessError, match="roughness"):
        load_scene_file("whatever.xml", roughness=1.5)


def test_cli_bad_file_writes_nothing(tmp_path, capsys):
    """A bad file fails before anything is rendered or written, even with a good scene before it."""
    from harness.cli.main import main

    bad = _write(tmp_path, "<scene><oops></scene>", "bad.xml")
    cache = tmp_path / "cache"
    rc = main(
        [
            "references",
            "--scenes",
            "cornell",
            "--scene-file",
            str(bad),
            "--resolution",
            "16x9",
            "--spp",
            "1",
            "--cache-dir",
            str(cache),
            "--no-progress",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "not well-formed XML" in err and str(bad) in err
    assert not cache.exists()


@pytest.mark.slow
def test_cli_renders_a_scene_file(good, tmp_path, capsys):
    from harness.cli.main import main
    from harness.frames.cache import load_entry

    cache = tmp_path / "cache"
    assert (
        main(
            [
                "references",
                "--scene-file",
                str(good),
                "--roughness",
                "0.15",
                "--resolution",
                "32x18",
                "--spp",
                "2",
                "--cache-dir",
                str(cache),
                "--no-progress",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "good r=0.15: rendered" in out and "principled" in out
    (entry,) = [p for p in cache.iterdir()]
    frame, refs = load_entry(entry)
    assert refs.meta["scene"]["source"] == f"file:{good.resolve()}" and refs.meta["roughness"] == 0.15
    assert frame.camera.width == 32 and math.isclose(float(frame.roughness[frame.reflective].max()), 0.15, rel_tol=1e-5)
