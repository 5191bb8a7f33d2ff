"""The methods on Mitsuba-rendered Frames of every default scene."""
import numpy as np
import pytest

from ssct import METHODS, SSLRSettings
from ssct.pipeline import PATH_FACING_DROPPED, PATH_FALLBACK

scenes = pytest.importorskip("scenes")
gbuffer = pytest.importorskip("harness.gbuffer")

W, H = 160, 90


@pytest.fixture(scope="module", params=list(scenes.SCENES))
def frame(request):
    from harness.backend import init_backend
    init_backend("cpu")
    mi_scene = scenes.get_scene(request.param).load(W, H, 0.1)
    g = gbuffer.trace_gbuffer(mi_scene)
    color = gbuffer.render_color(mi_scene, 8, 0)
    return request.param, gbuffer.frame_from(g, color, np.ones((H, W, 3), np.float32))


def _fine_march(frame):
    """A fine linear march (0.1 px stride, no step cap in practice): the ground truth of screen-space hits."""
    return METHODS["sslr"](frame.replace(roughness=np.zeros_like(frame.roughness)),
                           SSLRSettings(max_steps=20000, stride_px=0.1, refine_steps=12))


@pytest.mark.parametrize("name", list(METHODS))
def test_every_output_is_finite_and_bounded(frame, name):
    scene, f = frame
    r = METHODS[name](f)
    assert np.isfinite(r.radiance).all() and np.isfinite(r.coverage).all(), scene
    assert r.coverage.min() >= 0 and r.coverage.max() <= 1
    assert r.radiance.max() <= f.max_radiance() * (1 + 1e-5)
    assert (r.radiance[~f.reflective] == 0).all()


@pytest.mark.parametrize("name", ["hzct", "ssct"])
def test_hiz_hits_the_same_pixels_as_a_fine_linear_march(frame, name):
    """On rays away from the camera, a pixel agrees when both miss, or both
    hit within 1 px of each other. The fine march itself under-samples texels
    it crosses in under its stride (0.1 px), so perfect agreement is not expected."""
    scene, f = frame
    mirror = f.replace(roughness=np.zeros_like(f.roughness))
    fine = _fine_march(f)
    r = METHODS[name](mirror)
    away = r.diagnostics["path"] == 1
    a = np.isfinite(r.diagnostics["hit_px"][..., 0])
    b = np.isfinite(fine.diagnostics["hit_px"][..., 0])
    close = np.linalg.norm(r.diagnostics["hit_px"] - fine.diagnostics["hit_px"], axis=-1) <= 1.0
    agree = ((a & b & close) | (~a & ~b))[away].mean()
    assert away.sum() > 500, scene
    assert agree >= 0.95, (f"{scene}: {name} agrees with the fine march on {agree:.1%} of away rays "
                           f"({(a & ~b & away).sum()} Hi-Z-only hits, {(b & ~a & away).sum()} march-only, "
                           f"{(a & b & ~close & away).sum()} apart)")


def test_ssct_covers_camera_facing_reflections_that_hzct_drops_on_window():
    from harness.backend import init_backend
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
