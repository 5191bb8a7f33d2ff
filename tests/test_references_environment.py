"""References with the environment: a reflected ray that leaves the scene sees the sky.

A GGX conductor floor before a wall under an environment emitter: a ``constant`` sky and an
``envmap`` (a small lat-long map written here, bright towards the horizon behind the wall and
dim elsewhere). All of a conductor's BSDF is its glossy lobe, so on its pixels stock Mitsuba
``path`` max_depth 3 minus max_depth 1 is the reference reflection: the lobe integral of what each
reflected ray finds, the wall's emission and direct light where it hits and the environment where
it misses. Both parts are checked: floor pixels whose lobe mostly leaves the scene (sky) and
those whose lobe mostly hits the wall (geometry).
"""

from __future__ import annotations

import numpy as np
import pytest
from mitsuba_path import path_minus_emission

pytestmark = pytest.mark.usefixtures("cpu_backend")

W, H = 32, 20

_SCENE = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="70"/>
    <transform name="to_world"><lookat origin="0, 1.2, -3" target="0, 0.6, 1" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{W}"/><integer name="height" value="{H}"/></film>
  </sensor>
  <shape type="rectangle" id="wall">
    <transform name="to_world"><scale x="1.2" y="0.8"/><rotate y="1" angle="180"/><translate x="-0.8" y="0.8" z="2"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.5, 0.3"/></bsdf>
  </shape>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="6"/></transform>
    <bsdf type="roughconductor"><string name="distribution" value="ggx"/><float name="alpha" value="0.1"/></bsdf>
  </shape>
  {EMITTER}
</scene>
"""

EMITTERS = {
    "constant": '<emitter type="constant"><rgb name="radiance" value="0.8, 0.9, 1.0"/></emitter>',
    "envmap": '<emitter type="envmap"><string name="filename" value="{MAP}"/></emitter>',
}


def _envmap(path) -> None:
    """A 64x32 lat-long map: a bright band at the horizon, a dim zenith, a warm sector."""
    import mitsuba as mi

    v, u = np.mgrid[0:32, 0:64]
    elev = (0.5 - (v + 0.5) / 32) * np.pi  # +pi/2 at the top row
    band = 0.3 + 2.5 * np.exp(-((elev / 0.25) ** 2))
    warm = 1.0 + 1.5 * (np.abs(u - 16) < 6)
    img = np.stack([band * warm, band, band * (2.0 - warm / 2.5)], axis=-1).astype(np.float32)
    mi.Bitmap(img).write(str(path))


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("environment_scenes")
    _envmap(d / "sky.exr")
    out = {}
    for name, em in EMITTERS.items():
        p = d / f"{name}.xml"
        p.write_text(_SCENE.replace("{EMITTER}", em.replace("{MAP}", str(d / "sky.exr"))).format(W=W, H=H))
        out[name] = p
    return out


@pytest.mark.parametrize("name", sorted(EMITTERS))
def test_the_reflection_includes_the_environment_as_path_does(scene_files, name):
    """Within 3 % on the floor's sky-reflecting and on its wall-reflecting pixels (512 spp): before,
    the sky pixels were 0 where path has them bright."""
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.integrators import make_integrator, render_pixel_centres
    from harness.frames.scene_file import load_scene_file

    sf = load_scene_file(scene_files[name])
    assert not any("count as 0" in w for w in sf.warnings)
    sc = sf.load(W, H)
    g = trace_gbuffer(sc)
    ours = render_pixel_centres(sc, make_integrator("reflection"), 512, seed=3).astype(np.float64)
    ref = path_minus_emission(sc, 512, seed=9)
    floor = (g.shape == "floor").reshape(H, W)
    sky, wall = _mirror_classes(g, floor)
    assert sky.sum() >= 40 and wall.sum() >= 20, (sky.sum(), wall.sum())
    assert np.isfinite(ours).all() and np.isfinite(ref).all()
    for part in (sky, wall):
        r = ref[part].mean(0)
        assert (r > 0.02).all()
        np.testing.assert_allclose(ours[part].mean(0), r, rtol=0.03)


#: The wall (scene units): the plane z = 2, x in [-2, 0.4], y in [0, 1.6].
WALL_Z, WALL_X, WALL_Y = 2.0, (-2.0, 0.4), (0.0, 1.6)
#: Margin (scene units) around the wall's outline in which a pixel's lobe may straddle it.
MARGIN = 0.35


def _mirror_classes(g, floor):
    """(sky, wall) floor pixels: the mirror ray from the camera through the pixel, reflected on the
    floor (y = 0), meets the wall's plane well outside its outline (or never), or well inside."""
    eye = np.array([0.0, 1.2, -3.0])
    p = g.position.reshape(H, W, 3)
    d = p - eye
    r = d * np.array([1.0, -1.0, 1.0])  # reflected about the floor's normal (0, 1, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(r[..., 2] > 1e-6, (WALL_Z - p[..., 2]) / r[..., 2], np.inf)
    q = p + r * np.where(np.isfinite(t), t, 0)[..., None]
    inside = lambda m: (
        np.isfinite(t)
        & (q[..., 0] > WALL_X[0] + m)
        & (q[..., 0] < WALL_X[1] - m)
        & (q[..., 1] > WALL_Y[0] + m)
        & (q[..., 1] < WALL_Y[1] - m)
    )
    return floor & ~inside(-MARGIN), floor & inside(MARGIN)


def test_an_entry_keeps_the_environment_and_its_share_of_each_lobe(scene_files, tmp_path):
    """The cache writes the Frame's map and the escape weight and reads them back bit for bit; an
    entry whose meta.json names no environment for a scene that has one is rendered again."""
    import json

    from harness.frames.cache import get_references
    from harness.frames.entry import meta_digest
    from harness.frames.scene_file import load_scene_file

    sf = load_scene_file(scene_files["envmap"])
    frame, refs = get_references(sf, W, H, 0.1, spp=16, cache_dir=tmp_path, progress=False)
    assert frame.environment is not None and frame.environment.source == "envmap"
    share = refs.environment_weight.mean(-1)[frame.reflective] / refs.specular_albedo.mean(-1)[frame.reflective]
    assert 0.2 < share.mean() < 0.95 and (share <= 1 + 1e-5).all()
    again, refs2 = get_references(sf, W, H, 0.1, spp=16, cache_dir=tmp_path, progress=False)
    assert refs2.meta["cache_hit"]
    assert np.array_equal(again.environment.radiance, frame.environment.radiance)
    assert np.array_equal(refs2.environment_weight, refs.environment_weight)
    entry = next(p for p in tmp_path.iterdir() if p.is_dir() and not p.name.startswith("."))
    meta = json.loads((entry / "meta.json").read_text())
    del meta["environment"]
    meta["meta_sha256"] = meta_digest(meta)
    (entry / "meta.json").write_text(json.dumps(meta))
    fresh, refs3 = get_references(sf, W, H, 0.1, spp=16, cache_dir=tmp_path, progress=False)
    assert not refs3.meta["cache_hit"] and fresh.environment is not None
