"""Real materials: the scene's own roughness ("scene") through the CLI, per-pixel roughness
in every method (analytic Frames with two roughness halves), a textured alpha read texel by
texel, the materials scene, and the error for a textured alpha on a BSDF that cannot take one."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from harness.cli.parse import parse_roughness_list
from harness.errors import HarnessError
from harness.frames import synthetic
from harness.io.labels import SCENE_ROUGHNESS, roughness_alpha, roughness_label

# ---------------------------------------------------------------------------------------------
# the label and the parser


def test_roughness_list_mixes_alphas_and_scene():
    assert parse_roughness_list("0,0.1,scene") == [0.0, 0.1, SCENE_ROUGHNESS]
    assert parse_roughness_list(" Scene ") == [SCENE_ROUGHNESS]
    with pytest.raises(HarnessError, match="duplicate roughness 'scene'"):
        parse_roughness_list("scene,0.1,SCENE")
    with pytest.raises(HarnessError, match="not a number .*'scene'"):
        parse_roughness_list("0.1,own")
    with pytest.raises(HarnessError, match="GGX alphas in \\[0, 1\\] only"):
        parse_roughness_list("0,scene", allow_scene=False)


def test_one_label_for_every_roughness():
    from harness.io.exchange import case_dirname

    assert [roughness_label(r) for r in (0, 0.1, 0.30000001, "scene", None)] == ["0", "0.1", "0.3", "scene", "scene"]
    assert roughness_alpha("scene") is None and roughness_alpha(0.25) == 0.25
    assert case_dirname("materials", "scene") == "materials_rscene"
    assert case_dirname("cornell", 0.1) == "cornell_r0.1"


# ---------------------------------------------------------------------------------------------
# every method honours per-pixel roughness: two roughness halves against the uniform frames

W, H = 64, 48
LEFT, RIGHT = 0.05, 0.3


def _footprint(name: str) -> float:
    """How far (pixels, across the seam) a method's output at a pixel may depend on other pixels'
    roughness: 0 for the cone methods (each lane's own alpha sizes its own cone; the pre-convolved
    colour does not depend on roughness) and the corrected SSLR (its trace and its trace buffer do
    not depend on alpha; only the composite's own level does); SSSR's resolve radius (a pixel reuses
    its neighbours' rays, sampled from their own lobes, at offsets rounded to whole pixels);
    the published SSLR's trace stride depends on each pixel's alpha (Hermanns' lerp(0.001, 0.1,
    alpha) uv) and its composite reads the trace buffer at lod 2 mips alpha 5 min(d_uv, 1), up
    to the top of the chain: the whole frame."""
    from ssct.methods import METHODS, PAPER

    base = name.split("@")[0]
    s = PAPER[base] if "@" in name else METHODS[name].default_settings()
    if base == "sssr":
        return math.floor(s.resolve_radius + 0.5) if s.resolve_samples > 0 else 0
    if name == "sslr@paper":
        return math.inf
    return 0


@pytest.fixture(scope="module")
def halves(llvm_kernels):
    """Every method's radiance on the split frame and on the two uniform frames."""
    from ssct import METHODS

    f0 = synthetic.floor_and_wall(W, H, roughness=LEFT).frame()
    f1 = synthetic.floor_and_wall(W, H, roughness=RIGHT).frame()
    fs = synthetic.roughness_halves(f0, LEFT, RIGHT)
    out = {}
    for name, m in METHODS.items():
        out[name] = tuple(np.asarray(m(f).radiance, np.float64) for f in (fs, f0, f1))
    return fs, out


def test_roughness_halves_frame():
    f = synthetic.floor_and_wall(W, H, roughness=0.0).frame()
    s = synthetic.roughness_halves(f, LEFT, RIGHT, seam=20)
    refl = f.reflective
    assert np.all(s.roughness[:, :20][refl[:, :20]] == np.float32(LEFT))
    assert np.all(s.roughness[:, 20:][refl[:, 20:]] == np.float32(RIGHT))
    assert np.all(s.roughness[~refl] == f.roughness[~refl])
    np.testing.assert_array_equal(s.depth, f.depth)
    with pytest.raises(ValueError, match="seam"):
        synthetic.roughness_halves(f, LEFT, RIGHT, seam=W)


@pytest.mark.parametrize(
    "name", ["sslr", "sslr@paper", "hzct", "hzct@paper", "ssct", "ssct@paper", "sssr", "sssr@paper"]
)
def test_each_half_is_its_uniform_frame_beyond_the_footprint(halves, name):
    """Away from the seam by more than the method's footprint, the split frame gives, pixel for
    pixel, what the uniform frame of that half's roughness gives (the same kernels on the same
    inputs: equal to float32 rounding, 1e-6 relative)."""
    fs, out = halves
    split, u0, u1 = out[name]
    cols = np.arange(W)[None, :]
    own = np.where((cols < W // 2)[..., None], u0, u1)
    reach = _footprint(name)
    far = fs.reflective & (np.abs(cols + 0.5 - W // 2) > reach + 0.5)
    scale = max(np.abs(own).max(), 1e-30)
    diff = np.abs(split - own).max(-1) / scale
    assert (diff[far] <= 1e-6).all(), f"{name}: {int((diff[far] > 1e-6).sum())} pixels beyond {reach} px differ"
    if reach == 0:  # up to the seam itself: nothing of the other half's lobe is read
        assert (diff[fs.reflective] <= 1e-6).all()
    near = fs.reflective & ~far
    if near.any():  # within the footprint: each pixel keeps its own lobe, not the other half's
        other = np.where((cols < W // 2)[..., None], u1, u0)
        d_own = np.abs(split - own)[near].mean()
        d_other = np.abs(split - other)[near].mean()
        assert d_own < 0.5 * d_other, f"{name}: at the seam {d_own:.4g} from its own lobe, {d_other:.4g} from the other"


def test_sssr_resolve_reads_only_within_its_radius(halves):
    """SSSR's ratio estimator weights a neighbour's rays by the pixel's own BRDF over the
    neighbour's own pdf: the columns where the split frame differs are exactly those within the
    resolve radius of the seam."""
    fs, out = halves
    split, u0, u1 = out["sssr"]
    own = np.where((np.arange(W)[None, :] < W // 2)[..., None], u0, u1)
    differ = (np.abs(split - own).max(-1) > 0) & fs.reflective
    cols = np.flatnonzero(differ.any(0))
    r = _footprint("sssr")
    assert cols.size and cols.min() >= W // 2 - r and cols.max() <= W // 2 + r - 1


# ---------------------------------------------------------------------------------------------
# Mitsuba: a textured alpha texel by texel, the scene's own roughness through the CLI

ALPHA = np.array(
    [[0.02, 0.3, 0.1, 0.6], [0.3, 0.02, 0.6, 0.1], [0.05, 0.4, 0.02, 0.3], [0.4, 0.05, 0.3, 0.02]], np.float32
)

SCENE_XML = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="60"/>
    <transform name="to_world"><lookat origin="0, 2, -2.5" target="0, 0.3, 1" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/></film>
  </sensor>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><scale x="2" y="2"/><rotate x="1" angle="-90"/></transform>
    <bsdf type="{floor_type}" id="tiles">
      <string name="distribution" value="ggx"/>
      <texture type="bitmap" name="alpha">
        <string name="filename" value="alpha.exr"/>
        <string name="filter_type" value="nearest"/>
        <boolean name="raw" value="true"/>
      </texture>
    </bsdf>
  </shape>
  <shape type="rectangle" id="wall">
    <transform name="to_world"><scale x="2" y="1.5"/><rotate y="1" angle="180"/><translate y="1.5" z="2"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.4, 0.2"/></bsdf>
  </shape>
  <emitter type="directional"><vector name="direction" value="0.2, -1, 0.5"/><rgb name="irradiance" value="3, 3, 3"/></emitter>
</scene>
"""


#: ALPHA as 8-bit texels (a PNG stores these; Mitsuba evaluates texel / 255 with raw = true).
ALPHA_8BIT = np.round(ALPHA * 255).astype(np.uint8)


def _textured_scene(folder: Path, floor_type: str = "roughconductor", png: bool = False) -> Path:
    import mitsuba as mi

    folder.mkdir(parents=True, exist_ok=True)
    if png:
        mi.Bitmap(ALPHA_8BIT[..., None], pixel_format=mi.Bitmap.PixelFormat.Y).write(str(folder / "alpha.png"))
    else:
        mi.Bitmap(ALPHA[..., None]).write(str(folder / "alpha.exr"))
    p = folder / "tiles.xml"
    text = SCENE_XML.format(floor_type=floor_type)
    p.write_text(text.replace("alpha.exr", "alpha.png") if png else text)
    return p


def _expected_alpha(mi_scene, width, height, table=ALPHA) -> np.ndarray:
    """Each pixel-centre ray's texel of ALPHA: bitmap row floor(4 v), column floor(4 u) of the
    hit's uv (Mitsuba's own ray cast)."""
    import mitsuba as mi

    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    pos = mi.Point2f((xs / width).ravel().astype(np.float32), (ys / height).ravel().astype(np.float32))
    ray, _ = mi_scene.sensors()[0].sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    si = mi_scene.ray_intersect(ray)
    u, v = (np.asarray(c, dtype=np.float64) for c in (si.uv.x, si.uv.y))
    i = np.clip(np.floor(np.nan_to_num(v) * 4), 0, 3).astype(int)
    j = np.clip(np.floor(np.nan_to_num(u) * 4), 0, 3).astype(int)
    return table[i, j].reshape(height, width)


@pytest.mark.usefixtures("cpu_backend")
def test_textured_alpha_reaches_the_frame_texel_by_texel(tmp_path):
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.scene_file import load_scene_file

    sc = load_scene_file(_textured_scene(tmp_path))
    mi_scene = sc.load(48, 32)  # roughness None: the file's own materials
    g = trace_gbuffer(mi_scene)
    floor = g.shape == "floor"
    assert floor.sum() > 300
    expected = _expected_alpha(mi_scene, 48, 32)
    np.testing.assert_array_equal(g.roughness[floor], expected[floor])
    assert set(np.unique(g.roughness[floor])) == set(np.unique(ALPHA))
    # an override replaces the texture by one alpha on every glossy surface
    g2 = trace_gbuffer(load_scene_file(tmp_path / "tiles.xml", roughness=0.2).load(48, 32))
    np.testing.assert_allclose(g2.roughness[g2.shape == "floor"], 0.2, atol=1e-7)


@pytest.mark.usefixtures("cpu_backend")
def test_textured_alpha_on_roughplastic_names_the_bsdf(tmp_path, cli):
    p = _textured_scene(tmp_path, "roughplastic")
    with pytest.raises(HarnessError) as e:
        from harness.frames.scene_file import load_scene_file

        load_scene_file(p)
    msg = str(e.value)
    for word in ("'tiles'", "'floor'", "'roughplastic'", "textured 'alpha'", "roughconductor", "principled"):
        assert word in msg, msg
    r = cli(["compare", "--scene-file", p, "--scenes", "none", "--roughness", "scene", "--out", tmp_path / "o"])
    assert r.rc == 2 and r.err.count("\n") == 1 and "roughplastic" in r.err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.usefixtures("cpu_backend")
def test_export_and_compare_keep_the_files_own_materials(tmp_path, cli):
    """Done when: export --scene-file F --scenes none --roughness scene writes a roughness.exr
    holding the file's texture values, and compare with the same flags scores F with them."""
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.scene_file import load_scene_file
    from harness.io.exr import read_exr

    p = _textured_scene(tmp_path / "scene")
    flags = ["--scene-file", p, "--scenes", "none", "--roughness", "scene", "--resolution", "48x32", "--spp", "16"]
    cache = tmp_path / "cache"
    r = cli(["export", *flags, "--cache-dir", cache, "--out", tmp_path / "x"])
    assert r.rc == 0, r.err
    case = tmp_path / "x" / "tiles_rscene"
    rough = read_exr(case / "roughness.exr")["Y"]
    mi_scene = load_scene_file(p).load(48, 32)
    g = trace_gbuffer(mi_scene)
    expected = _expected_alpha(mi_scene, 48, 32)
    floor = g.shape == "floor"
    np.testing.assert_array_equal(rough[floor], expected[floor])
    assert json.loads((case / "camera.json").read_text())["roughness"] == "scene"
    assert "--roughness scene" in (case / "README.txt").read_text()
    assert [d.name for d in cache.iterdir() if "_rscene_" in d.name]
    r = cli(["compare", *flags, "--cache-dir", cache, "--out", tmp_path / "c", "--no-sweep", "--runs", "1"])
    assert r.rc == 0, r.err
    doc = json.loads((tmp_path / "c" / "results.json").read_text())
    assert {e["roughness"] for e in doc["results"]} == {"scene"}
    assert (tmp_path / "c" / "tiles-rscene.html").exists()


@pytest.mark.slow
@pytest.mark.usefixtures("cpu_backend")
def test_an_8bit_png_roughness_map_is_read_as_mitsuba_evaluates_it(tmp_path, cli):
    """A roughconductor whose alpha is an 8-bit PNG (raw): its texels (up to 153 here) are no
    alphas, what Mitsuba evaluates (texel / 255) is; the file is accepted, also with an override,
    export's roughness.exr holds the evaluated alphas, and compare scores it at --roughness scene."""
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.scene_file import load_scene_file
    from harness.io.exr import read_exr

    p = _textured_scene(tmp_path / "scene", png=True)
    load_scene_file(p, roughness=0.3)  # accepted with an override too
    flags = ["--scene-file", p, "--scenes", "none", "--roughness", "scene", "--resolution", "48x32", "--spp", "16"]
    cache = tmp_path / "cache"
    r = cli(["export", *flags, "--cache-dir", cache, "--out", tmp_path / "x"])
    assert r.rc == 0, r.err
    rough = read_exr(tmp_path / "x" / "tiles_rscene" / "roughness.exr")["Y"]
    mi_scene = load_scene_file(p).load(48, 32)
    floor = trace_gbuffer(mi_scene).shape == "floor"
    expected = _expected_alpha(mi_scene, 48, 32, ALPHA_8BIT / np.float32(255))
    np.testing.assert_allclose(rough[floor], expected[floor], rtol=1e-6)
    assert rough[floor].max() <= 1 and abs(float(rough[floor].max()) - 153 / 255) < 1e-6
    r = cli(["compare", *flags, "--cache-dir", cache, "--out", tmp_path / "c", "--no-sweep", "--runs", "1"])
    assert r.rc == 0, r.err
    assert {e["roughness"] for e in json.loads((tmp_path / "c" / "results.json").read_text())["results"]} == {"scene"}


# ---------------------------------------------------------------------------------------------
# the materials scene


@pytest.mark.usefixtures("cpu_backend")
def test_materials_scene_keeps_its_own_alphas():
    from harness.frames.gbuffer import trace_gbuffer
    from scenes import SCENES, get_scene

    s = get_scene("materials")
    assert "materials" in SCENES and s.default_roughness is None and s.resolve_roughness(None) is None
    assert s.content_hash(32, 18, None) != s.content_hash(32, 18, 0.1)
    g = trace_gbuffer(s.load(96, 54))
    alphas = {float(a) for a in np.unique(np.round(g.roughness[g.reflective].astype(np.float64), 6))}
    assert alphas == {0.0, 0.02, 0.05, 0.3}
    floor = g.shape == "floor"
    # both tile alphas on the floor, near the camera (bottom rows) and far off (grazing, top of the floor)
    rows = np.flatnonzero(floor.any(1))
    near, far = np.zeros_like(floor), np.zeros_like(floor)
    near[rows[-8:]] = True
    far[rows[:4]] = True
    for band in (near & floor, far & floor):
        assert set(np.round(g.roughness[band].astype(np.float64), 6).tolist()) == {0.02, 0.3}
    # a number overrides every glossy surface, the floor's texture included
    g1 = trace_gbuffer(s.load(48, 27, 0.1))
    np.testing.assert_allclose(g1.roughness[g1.reflective], 0.1, atol=1e-6)


def test_default_report_scores_materials_at_its_own_roughness(monkeypatch):
    """compare's and report's defaults: the uniform scenes at their lists, materials at 'scene'."""
    import argparse

    from harness.cli.commands import compare as cmd
    from harness.frames import cases as compare

    calls = []
    monkeypatch.setattr(
        compare, "mitsuba_cases", lambda names, res, rs, **kw: calls.append((list(names), list(rs))) or []
    )
    args = argparse.Namespace(roughness=None, spp=None, force_references=False, cache_dir=None)
    cmd.case_specs(args, ["atrium", "materials"], [], (32, 18), [0.0, 0.1])
    assert calls == [(["atrium"], [0.0, 0.1]), (["materials"], ["scene"]), ([], [0.0, 0.1])]
    calls.clear()
    args.roughness = "0.1,scene"
    cmd.case_specs(args, ["atrium", "materials"], [], (32, 18), [0.1, "scene"])
    assert calls == [(["atrium", "materials"], [0.1, "scene"])]
    assert "materials" in cmd.DEFAULT_SCENES.split(",")


# ---------------------------------------------------------------------------------------------
# the stability suite's roughness seam


def test_stability_seam_case_passes_every_corrected_method(llvm_kernels):
    from harness.suites import stability
    from harness.suites.stability_cases import SEAM_ALPHAS, get_case
    from harness.suites.stability_checks import SEAM_REACH_MAX
    from ssct import METHODS

    case = get_case("roughness_seam")
    built = case.build()
    left, right, col = built.seam
    r = built.frame.roughness[built.frame.reflective.nonzero()]
    assert (
        set(np.unique(r).tolist()) == {np.float32(a).item() for a in SEAM_ALPHAS} and col == built.frame.shape[1] // 2
    )
    for name in ("sslr", "ssct", "hzct", "sssr"):
        res, _ = stability.run_case(case, built, name, METHODS[name], thumbnails=False)
        seam = res.checks["seam"]
        assert res.status == "pass" and seam["passed"], (name, res.note)
        assert seam["reach_px"] <= SEAM_REACH_MAX and seam["own_over_other"] < 0.5
    # the published SSLR bleeds across by design: a documented limitation, measured
    res, _ = stability.run_case(case, built, "sslr@paper", METHODS["sslr@paper"], thumbnails=False)
    assert res.status == "limitation" and not res.checks["seam"]["passed"] and res.checks["seam"]["reach_px"] > 4


@pytest.mark.usefixtures("cpu_backend")
def test_anisotropic_alpha_is_seen_as_its_geometric_mean():
    """docs/report.md: the methods see an anisotropic (alpha_u, alpha_v) as sqrt(alpha_u alpha_v)."""
    import mitsuba as mi

    from harness.frames.gbuffer import trace_gbuffer
    from scenes import base as b

    bsdf = {"type": "roughconductor", "distribution": "ggx", "alpha_u": 0.1, "alpha_v": 0.4}
    objs = {
        "floor": b.rectangle([0, 0, 0], "+y", [8, 8], bsdf),
        "sun": b.directional_light([0.3, -1.0, 0.6], [3.0, 3.0, 3.0]),
    }
    sensor = b.perspective(32, 18, origin=[0.0, 2.0, -3.0], target=[0.0, 0.0, 1.0])
    g = trace_gbuffer(mi.load_dict(b.scene_dict(32, 18, sensor, objs)))
    floor = g.shape == "floor"
    assert floor.sum() > 100
    np.testing.assert_allclose(g.roughness[floor], 0.2, rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# 'scene' on the other commands


def test_scene_roughness_on_the_other_commands(cli, tmp_path):
    r = cli(["temporal", "--synthetic", "--roughness", "scene", "--out", tmp_path / "t"])
    assert r.rc == 2 and r.err.count("\n") == 1 and "GGX alphas in [0, 1] only" in r.err
    r = cli(["temporal", "--roughness", "0.1,scene", "--out", tmp_path / "t"])
    assert r.rc == 2 and "one GGX alpha or 'scene'" in r.err
    for cmd in (["bench"], ["ablation"]):
        r = cli([*cmd, "--roughness", "scene", "--out", tmp_path / "b"])
        assert r.rc == 2 and "GGX alphas in [0, 1] only" in r.err, r.err
    assert not (tmp_path / "t").exists() and not (tmp_path / "b").exists()


def test_ci_table_takes_scene_roughness():
    import tomllib

    from harness.suites import gate

    text = "[ci]\nscenes = ['materials']\nresolution = [8, 8]\nroughness = '{r}'\n"
    th = gate.parse_thresholds(tomllib.loads(text.format(r="scene")), known_scenes=["materials"], known_methods=[])
    assert th.ci.roughness == "scene"
    with pytest.raises(HarnessError, match="a number \\(GGX alpha\\) or 'scene'"):
        gate.parse_thresholds(tomllib.loads(text.format(r="own")), known_scenes=["materials"], known_methods=[])
