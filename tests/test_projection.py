"""The Frame's camera maps the world hit points back to the pixel centres Mitsuba cast them through."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.usefixtures("cpu_backend")


def _scene(width, height, fov_axis, fov=55.0):
    import mitsuba as mi

    from scenes.base import box, diffuse, glossy_conductor, glossy_plastic, perspective, rectangle, scene_dict, sphere

    sensor = perspective(
        width,
        height,
        origin=[0.4, 1.6, -3.0],
        target=[-0.2, 0.3, 1.0],
        up=[0.15, 1.0, 0.0],
        fov=fov,
        fov_axis=fov_axis,
        near=0.1,
        far=50.0,
    )
    return mi.load_dict(
        scene_dict(
            width,
            height,
            sensor,
            {
                "floor": rectangle([0, 0, 0], "+y", [6, 6], glossy_conductor(0.1)),
                "wall": rectangle([0, 1.5, 3], "-z", [6, 3], glossy_plastic(0.2, [0.5, 0.5, 0.5])),
                "ball": sphere([-1.2, 0.5, 0.5], 0.5, diffuse([0.8, 0.2, 0.2])),
                "crate": box([1.0, 0.4, 0.8], [0.8, 0.8, 0.8], diffuse([0.2, 0.3, 0.8]), rotate_y=30),
            },
        )
    )


CASES = [("x", 64, 36), ("y", 48, 27), ("diagonal", 37, 23), ("x", 27, 48), ("y", 31, 31), ("diagonal", 1, 9)]


@pytest.mark.parametrize("fov_axis,width,height", CASES)
def test_hits_project_to_pixel_centres(fov_axis, width, height):
    from harness.frames.gbuffer import trace_gbuffer

    g = trace_gbuffer(_scene(width, height, fov_axis))
    cam = g.camera
    hit = np.isfinite(g.depth)
    assert hit.sum() > 0.3 * width * height
    V = cam.world_to_view
    p_view = g.position[hit] @ V[:3, :3].T + V[:3, 3]
    px = cam.project(p_view)
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    err = np.abs(px - np.stack([j[hit], i[hit]], axis=1)).max()
    assert err < 1e-3, f"max reprojection error {err:.2e} px"
    # depth is the view z of the hit; the Frame's unprojection gives the hit back
    np.testing.assert_allclose(g.depth[hit], p_view[:, 2], rtol=1e-5)
    back = cam.unproject(j[hit], i[hit], g.depth[hit])
    np.testing.assert_allclose(back, p_view, rtol=0, atol=2e-4 * float(p_view[:, 2].max()))


def test_fov_axis_is_converted_to_fov_x():
    from harness.frames.gbuffer import trace_gbuffer

    W, H = 48, 27
    cam = trace_gbuffer(_scene(W, H, "y", fov=40.0)).camera
    expect = math.degrees(2 * math.atan(math.tan(math.radians(20.0)) * W / H))
    assert abs(cam.fov_x - expect) < 1e-3
    cam_d = trace_gbuffer(_scene(W, H, "diagonal", fov=60.0)).camera
    expect_d = math.degrees(2 * math.atan(math.tan(math.radians(30.0)) * W / math.hypot(W, H)))
    assert abs(cam_d.fov_x - expect_d) < 1e-3


def test_gbuffer_conventions():
    """Normals face the camera and are unit; sky is +inf / 0 / not reflective; x points right."""
    from harness.frames.gbuffer import trace_gbuffer

    W, H = 64, 36
    g = trace_gbuffer(_scene(W, H, "x"))
    cam = g.camera
    hit = np.isfinite(g.depth)
    assert (~hit).any(), "the test camera should see some sky"
    assert np.all(g.normal[~hit] == 0) and not g.reflective[~hit].any()
    p = cam.pixel_view_dirs()[hit]
    n = g.normal[hit].astype(np.float64)
    assert np.all(np.sum(n * p, axis=1) < 1e-6), "normals must face the camera"
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    # floor (conductor) and wall (plastic) are reflective with their alphas; ball and crate are not
    names = g.shape
    assert np.all(g.reflective[names == "floor"]) and np.all(g.reflective[names == "wall"])
    assert not g.reflective[(names == "ball") | (names == "crate")].any()
    np.testing.assert_allclose(g.roughness[names == "floor"], 0.1, atol=1e-6)
    np.testing.assert_allclose(g.roughness[names == "wall"], 0.2, atol=1e-6)
    assert np.all(g.f0[names == "wall"] == pytest.approx(0.04, abs=1e-3))
    # Mitsuba's camera +x is the image left: the ball (world -x) must land on the image right
    cols = np.nonzero(names == "ball")[1]
    assert cols.mean() > W / 2


def test_reference_renderer_casts_every_sample_through_the_pixel_centre():
    """render_pixel_centres (which renders every reference image) averages spp samples per
    pixel, in batches; an integrator that returns the primary hit point must give back the
    G-buffer's pixel-centre hit exactly, however the samples are batched."""
    import drjit as dr
    import mitsuba as mi

    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.integrators import render_pixel_centres

    class HitPoint(mi.SamplingIntegrator):
        def sample(self, scene, sampler, ray, medium=None, active=True):
            si = scene.ray_intersect(mi.Ray3f(ray), active)
            sampler.next_1d()
            ok = active & si.is_valid()
            return dr.select(ok, mi.Color3f(si.p.x, si.p.y, si.p.z), 0.0), ok, []

        def aov_names(self):
            return []

    W, H = 37, 23
    sc = _scene(W, H, "diagonal")
    g = trace_gbuffer(sc)
    hit = np.isfinite(g.depth)
    integ = HitPoint(mi.Properties())
    for spp, lanes in ((1, 1 << 21), (5, 2 * W * H), (7, W * H)):  # one batch; 2+2+1; 1 per batch
        img = render_pixel_centres(sc, integ, spp, seed=spp, batch_lanes=lanes)
        np.testing.assert_allclose(img[hit], g.position[hit], rtol=0, atol=2e-6 * np.abs(g.position[hit]).max())
        assert np.all(img[~hit] == 0)
