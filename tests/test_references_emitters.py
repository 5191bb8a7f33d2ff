"""References of scenes whose camera sees an area light: a rectangle light
in direct view above a glossy floor, and one standing on a mirror floor (seen directly and in the
mirror, with a glossy BSDF of its own). The light's own pixels were NaN in ``reflection`` (an area
light sampled from a point in its own plane: a pdf near 1e20 whose square overflowed the power
heuristic to inf/inf); now a light without a reflection lobe is not a reflective pixel (0 in every
mode, as in the G-buffer) and a light with one has its reflection defined. Both scenes are checked
against stock Mitsuba ``path`` as tests/test_references.py does (``path(3) - path(1)`` on the
conductor pixels), here through the same exact pixel centres so that 24x16 pixels are enough."""

from __future__ import annotations

import numpy as np
import pytest
from mitsuba_path import path_minus_emission

pytestmark = pytest.mark.usefixtures("cpu_backend")

W, H = 24, 16

_HEAD = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="60"/>
    <transform name="to_world"><lookat origin="0, 1.5, -3.6" target="0, 0.8, 1" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="24"/><integer name="height" value="16"/></film>
  </sensor>
  <shape type="rectangle" id="wall">
    <transform name="to_world"><scale x="4" y="2"/><rotate y="1" angle="180"/><translate y="2" z="3"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.5, 0.4"/></bsdf>
  </shape>
"""

#: A diffuse (two-sided) rectangle light in view above a GGX conductor floor.
LAMP_IN_VIEW = (
    _HEAD
    + """  <shape type="rectangle" id="floor">
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="4"/></transform>
    <bsdf type="roughconductor"><string name="distribution" value="ggx"/><float name="alpha" value="0.08"/></bsdf>
  </shape>
  <shape type="rectangle" id="lamp">
    <transform name="to_world"><scale x="0.7" y="0.4"/><rotate y="1" angle="180"/><translate x="0.3" y="1.5" z="1.5"/></transform>
    <bsdf type="twosided"><bsdf type="diffuse"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="6"/></emitter>
  </shape>
</scene>
"""
)

#: A glossy rectangle light standing on a mirror floor (in view and in the mirror), lit from above.
LAMP_IN_MIRROR = (
    _HEAD
    + """  <shape type="rectangle" id="floor">
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="4"/></transform>
    <bsdf type="conductor"/>
  </shape>
  <shape type="rectangle" id="lamp">
    <transform name="to_world"><scale x="0.6" y="0.35"/><rotate y="1" angle="180"/><translate x="-0.4" y="0.6" z="1.2"/></transform>
    <bsdf type="roughconductor"><string name="distribution" value="ggx"/><float name="alpha" value="0.2"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="5"/></emitter>
  </shape>
  <shape type="rectangle" id="top">
    <transform name="to_world"><scale x="1.0" y="0.6"/><rotate x="1" angle="100"/><translate x="0.5" y="3.2" z="1.0"/></transform>
    <emitter type="area"><rgb name="radiance" value="6"/></emitter>
  </shape>
</scene>
"""
)

SCENES = {"lamp_in_view": LAMP_IN_VIEW, "lamp_in_mirror": LAMP_IN_MIRROR}


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("emitter_scenes")
    out = {}
    for name, text in SCENES.items():
        p = d / f"{name}.xml"
        p.write_text(text)
        out[name] = p
    return out


def _load(path):
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.scene_file import load_scene_file

    sc = load_scene_file(path).load(W, H)
    return sc, trace_gbuffer(sc)


def _lamp_rows(g) -> tuple[int, int]:
    rows = np.nonzero((g.shape == "lamp").any(axis=1))[0]
    return int(rows[0]) * W, int(rows[-1] + 1) * W


@pytest.mark.parametrize("name", sorted(SCENES))
def test_the_lights_own_pixels_are_finite(scene_files, name):
    """4096 lobe samples on the rows of the light, four seeds: every pixel finite (seed 0 gave a
    NaN in both scenes before), and 0 wherever the pixel is not reflective."""
    from harness.frames.integrators import make_integrator, render_pixel_centres

    sc, g = _load(scene_files[name])
    lamp = g.shape == "lamp"
    assert lamp.sum() >= 12
    # the diffuse light has no reflection lobe; the glossy one has
    assert g.reflective[lamp].all() == (name == "lamp_in_mirror")
    p0, p1 = _lamp_rows(g)
    refl = g.reflective.reshape(-1)[p0:p1]
    for mode in ("reflection", "white"):
        for seed in range(4):
            img = render_pixel_centres(sc, make_integrator(mode), 4096, seed=seed, pixels=(p0, p1))
            assert np.isfinite(img).all(), (mode, seed, int((~np.isfinite(img)).any(-1).sum()))
            assert (img >= 0).all()
            assert (img[~refl] == 0).all()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCENES))
def test_reflection_matches_path_tracer_with_the_light_in_view(scene_files, name):
    """All of a conductor's BSDF is its glossy lobe, so on the conductor pixels path(3) - path(1)
    is the lobe integral of emission + direct light at each reflected ray's hit: the reflection
    reference with emitters. Floor within 2.5 % (mean) at 512 spp; the glossy light's own 15
    pixels (dim, noisy) within 10 % at 16384 spp; the diffuse light's pixels are 0."""
    from harness.frames.integrators import make_integrator, render_pixel_centres

    sc, g = _load(scene_files[name])
    ours = render_pixel_centres(sc, make_integrator("reflection"), 512, seed=3)
    ref = path_minus_emission(sc, 512, seed=7)
    assert np.isfinite(ours).all() and np.isfinite(ref).all()
    floor = g.shape == "floor"  # every floor pixel: no film filter blurs the edges here
    assert floor.sum() >= 100
    assert ref[floor].mean() > 0.1
    assert abs(ours[floor].mean() / ref[floor].mean() - 1) < 0.025
    np.testing.assert_allclose(ours[floor].mean(0), ref[floor].mean(0), rtol=0.04)
    lamp = g.shape == "lamp"
    if name == "lamp_in_view":
        assert (ours[lamp] == 0).all() and not g.reflective[lamp].any()
        return
    p0, p1 = _lamp_rows(g)
    on = lamp.reshape(-1)[p0:p1]
    ours = render_pixel_centres(sc, make_integrator("reflection"), 16384, seed=2, pixels=(p0, p1))
    ref = path_minus_emission(sc, 16384, seed=12, pixels=(p0, p1))
    assert ref[on].mean() > 0.005
    assert abs(ours[on].mean() / ref[on].mean() - 1) < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCENES))
def test_references_and_compare_score_the_scene(scene_files, name, tmp_path, cli):
    """``references`` and ``compare`` run with exit 0; the cached Frame and references agree on
    the light's pixels (not reflective and 0, or reflective and finite)."""
    from harness.frames.cache import load_entry

    cache, out = tmp_path / "cache", tmp_path / "out"
    common = ["--scene-file", scene_files[name], "--resolution", f"{W}x{H}", "--spp", "16", "--cache-dir", cache]
    r = cli(["references", *common, "--no-progress"])
    assert r.rc == 0, r.err
    (entry,) = list(cache.iterdir())
    frame, refs = load_entry(entry)
    _, g = _load(scene_files[name])
    lamp = g.shape == "lamp"
    for k in ("reflection", "reflection_seed2", "oracle"):
        img = getattr(refs, k)
        assert np.isfinite(img).all()
        assert (img[~frame.reflective] == 0).all()
    assert (frame.reflective[lamp] == (name == "lamp_in_mirror")).all()
    assert (frame.specular_albedo[~frame.reflective] == 0).all()
    r = cli(["compare", "--scenes", "none", *common, "--methods", "sslr", "--no-sweep", "--runs", "1", "--out", out])
    assert r.rc == 0, r.err
    assert (out / "index.html").is_file() and (out / "results.json").is_file()
