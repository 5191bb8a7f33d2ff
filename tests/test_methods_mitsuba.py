"""The methods on Mitsuba-rendered Frames of every default scene."""

import numpy as np
import pytest

from ssct import METHODS
from ssct.pipeline import PATH_FACING_DROPPED, PATH_FALLBACK

scenes = pytest.importorskip("scenes")
gbuffer = pytest.importorskip("harness.frames.gbuffer")

W, H = 160, 90


@pytest.fixture(scope="module", params=list(scenes.SCENES))
def frame(request, cpu_backend):
    sc = scenes.get_scene(request.param)  # materials: its own materials (a textured alpha)
    mi_scene = sc.load(W, H, 0.1 if sc.default_roughness is not None else None)
    g = gbuffer.trace_gbuffer(mi_scene)
    color = gbuffer.render_color(mi_scene, 8, 0)
    return request.param, gbuffer.frame_from(g, color, np.ones((H, W, 3), np.float32))


@pytest.mark.parametrize("name", list(METHODS))
def test_every_output_is_finite_and_bounded(frame, name):
    scene, f = frame
    r = METHODS[name](f)
    assert np.isfinite(r.radiance).all() and np.isfinite(r.coverage).all(), scene
    assert r.coverage.min() >= 0 and r.coverage.max() <= 1
    assert r.radiance.max() <= f.max_radiance() * (1 + 1e-5)
    assert (r.radiance[~f.reflective] == 0).all()


@pytest.fixture(scope="module")
def mirror_truth(frame):
    """The frame at roughness 0 and where Mitsuba itself sees each mirror ray's hit on screen:
    the oracle integrator at alpha 0 (one lobe sample is the mirror ray) is non-zero exactly where
    the hit is visible on screen and lit, an independent ray cast against the real scene."""
    from harness.frames import integrators

    scene, f = frame
    mi_scene = scenes.get_scene(scene).load(W, H, 0.0)
    mirror = f.replace(roughness=np.zeros_like(f.roughness))
    oracle = integrators.render_pixel_centres(mi_scene, integrators.make_integrator("oracle", frame=mirror), 1, 0)
    return scene, mirror, (oracle.sum(-1) > 0) & mirror.reflective


@pytest.mark.parametrize("name", ["sslr", "hzct", "ssct"])
def test_methods_find_the_mirror_hits_mitsuba_sees(mirror_truth, name):
    """Of the reflective pixels whose mirror hit Mitsuba finds visible (and lit) on screen, each
    method finds at least 95 % (HZCT: of the rays it traces, those moving away from the camera).
    Measured: 96.4-100 % over the four scenes at 160x90."""
    scene, mirror, visible = mirror_truth
    r = METHODS[name](mirror)
    traced = mirror.reflective if name != "hzct" else (r.diagnostics["path"] != PATH_FACING_DROPPED)
    want = visible & traced
    found = np.isfinite(r.diagnostics["hit_px"][..., 0]) & want
    assert want.sum() > 200, scene
    assert found.sum() >= 0.95 * want.sum(), f"{scene}: {name} finds {found.sum()} of {want.sum()} visible mirror hits"


def test_ssct_covers_camera_facing_reflections_that_hzct_drops_on_window():
    from harness.frames.backend import init_backend

    init_backend("cpu")
    mi_scene = scenes.get_scene("window").load(W, H, 0.1)
    g = gbuffer.trace_gbuffer(mi_scene)
    f = gbuffer.frame_from(g, gbuffer.render_color(mi_scene, 8, 0), np.ones((H, W, 3), np.float32))
    hz, ss = METHODS["hzct"](f), METHODS["ssct"](f)
    facing = hz.diagnostics["path"] == PATH_FACING_DROPPED
    assert facing.sum() > 0.2 * f.reflective.sum(), "window must have many camera-facing rays"
    assert (ss.diagnostics["path"][facing] == PATH_FALLBACK).all()
    assert hz.coverage[facing].max() == 0.0
    assert (ss.coverage[facing] > 0).sum() > 0.05 * facing.sum()


@pytest.mark.parametrize("name", list(METHODS))
def test_roughness_zero_reads_the_hit_pixel(frame, name):
    scene, f = frame
    mirror = f.replace(roughness=np.zeros_like(f.roughness))
    r = METHODS[name](mirror)
    full = (r.coverage == 1.0) & mirror.reflective
    ys, xs = np.nonzero(full)
    hp = np.floor(r.diagnostics["hit_px"][ys, xs]).astype(int)
    np.testing.assert_array_equal(r.radiance[ys, xs], mirror.color[hp[:, 1], hp[:, 0]])
