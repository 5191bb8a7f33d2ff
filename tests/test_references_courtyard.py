"""``courtyard`` (the built-in scene lit by a sky): its references against stock Mitsuba, and the
environment fallback against its reference.

* The reference reflection at GGX alpha 0.1 is stock ``path`` max_depth 3 minus 1 on a paving of
  roughconductor (all of a conductor's BSDF is its glossy lobe, so ``path`` is then restricted to
  it; the scene's walls and sky are as built, its sun left out), on both parts of the paving: pixels whose lobe
  mostly leaves the scene (the sky) and pixels whose lobe mostly hits the walls and pillars.
* ``escape`` (the environment's share of the lobe) and ``visible`` draw the same directions as
  ``white``: their sum never passes it.
* On a perfectly reflective paving under the sky with nothing above it on screen, each method's
  answer is the environment's: within 1 % relMSE of the reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from mitsuba_path import path_minus_emission

pytestmark = pytest.mark.usefixtures("cpu_backend")

W, H = 48, 27


def _courtyard(paving_alpha=0.1, keep=None):
    """The courtyard dict at W x H with a roughconductor paving (alpha 0: a smooth conductor) and
    without its sun; `keep`: the ids of the objects to keep (None: all but the sun). A delta light
    is never hit by a reflected ray, so the references leave its glint on the paving to the colour
    buffer, where ``path`` would add it."""
    import mitsuba as mi

    import scenes
    from scenes.base import glossy_conductor

    d = scenes.get_scene("courtyard").mitsuba_dict(W, H, 0.1)
    d["paving"]["bsdf"] = glossy_conductor(paving_alpha)
    keep = set(d) - {"sun"} if keep is None else {"type", "integrator", "sensor", *keep}
    d = {k: v for k, v in d.items() if k in keep}
    return mi.load_dict(d)


@pytest.fixture(scope="module")
def glossy():
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.integrators import make_integrator, render_pixel_centres

    sc = _courtyard()
    g = trace_gbuffer(sc)
    out = {k: render_pixel_centres(sc, make_integrator(k), 256, seed=3).astype(np.float64) for k in ("white", "escape")}
    out["reflection"] = render_pixel_centres(sc, make_integrator("reflection"), 512, seed=3).astype(np.float64)
    return sc, g, out


def test_the_reflection_is_path_on_the_sky_and_on_the_walls(glossy):
    sc, g, img = glossy
    paving = (g.shape == "paving").reshape(H, W)
    share = img["escape"].mean(-1) / np.maximum(img["white"].mean(-1), 1e-9)
    sky, walls = paving & (share > 0.9), paving & (share < 0.1)
    assert sky.sum() >= 40 and walls.sum() >= 40, (sky.sum(), walls.sum())
    ref = path_minus_emission(sc, 512, seed=9)
    for part in (sky, walls):
        r = ref[part].mean(0)
        assert (r > 0.01).all()
        np.testing.assert_allclose(img["reflection"][part].mean(0), r, rtol=0.03)


def test_the_environment_share_and_the_visible_weight_fit_in_the_lobe(glossy):
    from harness.frames.gbuffer import frame_from
    from harness.frames.integrators import make_integrator, render_pixel_centres

    sc, g, img = glossy
    frame = frame_from(g, np.zeros((H, W, 3), np.float32), img["white"].astype(np.float32))
    vis = render_pixel_centres(sc, make_integrator("visible", frame=frame), 256, seed=3).astype(np.float64)
    assert (vis + img["escape"] <= img["white"] * (1 + 1e-5) + 1e-7).all()
    assert frame.environment is not None and frame.environment.source == "envmap"


@pytest.mark.parametrize("name", ["sslr", "hzct", "ssct", "sssr"])
def test_a_mirror_under_the_sky_with_nothing_on_screen_is_the_environment(name):
    from harness.frames.gbuffer import render_frame
    from harness.frames.integrators import make_integrator, render_pixel_centres
    from ssct.methods import METHODS

    sc = _courtyard(paving_alpha=0.0, keep=("paving", "sky"))
    frame = render_frame(sc, color_spp=4, albedo_spp=1)
    ref = render_pixel_centres(sc, make_integrator("reflection"), 1, seed=0).astype(np.float64)
    out = METHODS[name](frame)
    m = frame.reflective
    assert m.sum() > 300 and out.coverage[m].max() < 1e-6
    test = frame.specular_albedo * out.radiance
    relmse = ((test[m] - ref[m]) ** 2).mean() / (ref[m] ** 2).mean()
    assert relmse < 0.01, relmse
