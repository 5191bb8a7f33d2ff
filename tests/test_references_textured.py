"""References with a textured roughness against stock Mitsuba ``path``: a roughconductor floor whose
GGX alpha alternates between two values through a checkerboard texture (as on the materials scene),
checked per tile the way tests/test_references.py checks a uniform alpha."""

from __future__ import annotations

import numpy as np
import pytest
from test_references import floor_scene, interior, path_image

W, H = 64, 36
ALPHAS = (0.05, 0.3)

pytestmark = pytest.mark.usefixtures("cpu_backend")


def _textured_floor_scene():
    """A copper floor of 1 m checkerboard tiles of GGX alpha ALPHAS in the uniform test's scene
    (textured diffuse back wall, a ball and a crate, an area light above; no delta lights:
    path(3) - path(1) is the lobe's all)."""
    from scenes import base as b

    return floor_scene(b.textured_conductor(b.checker(ALPHAS[0], ALPHAS[1], 4, 4), "Cu"), width=W, height=H)


@pytest.mark.slow
def test_reflection_matches_path_tracer_per_tile_of_a_textured_alpha():
    """On each tile alpha, the reflection integrator's mean over the tile's interior pixels equals
    path(3) - path(2) (without emitters) and path(3) - path(1) (with them) within 1 %, as for a
    uniform alpha; the two tiles' lobes differ (the texture reached the references)."""
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.integrators import make_integrator, render_pixel_centres

    sc = _textured_floor_scene()
    g = trace_gbuffer(sc)
    floor = g.shape == "floor"
    tiles = [interior(floor & np.isclose(g.roughness, a, atol=1e-6)) for a in ALPHAS]
    assert all(t.sum() > 100 for t in tiles), [int(t.sum()) for t in tiles]
    p1, p2, p3 = path_image(sc, 1, 256), path_image(sc, 2, 256), path_image(sc, 3, 256)
    no_em = render_pixel_centres(sc, make_integrator("reflection", include_emitters=False), 256, seed=3)
    with_em = render_pixel_centres(sc, make_integrator("reflection"), 256, seed=3)
    for t in tiles:
        ref_direct, ref_all = (p3 - p2)[t].mean(), (p3 - p1)[t].mean()
        assert ref_direct > 0.005 and ref_all > ref_direct
        assert abs(no_em[t].mean() / ref_direct - 1) < 0.01
        assert abs(with_em[t].mean() / ref_all - 1) < 0.01
    # the smooth tiles see the wall sharply, the rough ones blurred: the pixel-to-pixel contrast differs
    sharp = [np.abs(np.diff(no_em, axis=1))[t[:, 1:]].mean() for t in tiles]
    assert sharp[0] > 1.2 * sharp[1]
