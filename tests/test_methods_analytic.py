"""The three methods on analytic Frames (harness.frames.synthetic): the exact hit
pixel of every mirror ray is known."""

import numpy as np
import pytest

from harness.frames import synthetic
from ssct import METHODS, HZCTSettings, SSCTSettings, SSLRSettings
from ssct.pipeline import PATH_FACING_DROPPED, PATH_FALLBACK

#: the corrected defaults: the accuracy tests hold them to exact hits
NAMES = [n for n in METHODS if "@" not in n]
#: every method, the published presets included: the safety tests hold for all
ALL = list(METHODS)


def _hit_error(scene, frame, refl):
    true_px, visible, _ = scene.mirror_hits(frame)
    got = refl.diagnostics["hit_px"]
    covered = (refl.coverage > 0) & frame.reflective
    # contact hits (true hit within 2 px of the origin) are below what a screen-space tracer resolves
    ys, xs = np.mgrid[0 : frame.shape[0], 0 : frame.shape[1]] + 0.5
    contact = np.hypot(true_px[..., 0] - xs, true_px[..., 1] - ys) < 2.0
    err = np.linalg.norm(got - true_px, axis=-1)
    return covered, visible, contact, err


@pytest.mark.parametrize("name", NAMES)
def test_mirror_floor_in_front_of_wall_hits_the_exact_pixel(name):
    scene = synthetic.floor_and_wall(width=96, height=64)
    frame = scene.frame()
    refl = METHODS[name](frame)
    covered, visible, contact, err = _hit_error(scene, frame, refl)
    claims = covered & ~contact
    assert claims.sum() > 0.9 * (visible & frame.reflective & ~contact).sum()
    assert (err[claims] <= 1.0).all(), f"{name}: {np.sum(err[claims] > 1)} covered pixels off by > 1 px"
    # the reflected colour is the colour of the hit pixel (mirror, full albedo)
    ys, xs = np.nonzero(claims & (refl.coverage == 1))
    hp = refl.diagnostics["hit_px"][ys, xs].astype(int)
    np.testing.assert_allclose(refl.radiance[ys, xs], frame.color[hp[:, 1], hp[:, 0]], rtol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_camera_facing_hits_are_exact_where_claimed(name):
    scene = synthetic.looking_down(width=96, height=64)
    frame = scene.frame()
    refl = METHODS[name](frame)
    covered, visible, contact, err = _hit_error(scene, frame, refl)
    claims = covered & ~contact & visible
    assert (err[claims] <= 1.0).mean() >= 0.99


def test_ssct_covers_camera_facing_reflections_that_hzct_drops():
    scene = synthetic.looking_down(width=96, height=64)
    frame = scene.frame()
    hz, ss = METHODS["hzct"](frame), METHODS["ssct"](frame)
    _, visible, _ = scene.mirror_hits(frame)
    facing = hz.diagnostics["path"] == PATH_FACING_DROPPED
    assert facing.sum() > 100
    assert (ss.diagnostics["path"][facing] == PATH_FALLBACK).all()
    assert hz.coverage[facing].max() == 0.0
    found = (ss.coverage > 0) & facing & visible
    # Hermanns' geometric steps (x1.5) overshoot the small box for the longer
    # rays: that is the method, measured here, not a defect of the test
    assert found.sum() > 0.4 * (facing & visible).sum()
    assert "fallback_march" in ss.diagnostics["passes"]
    assert "fallback_march" not in hz.diagnostics["passes"]


def test_no_camera_facing_rays_no_fallback_launch_and_mirror_needs_no_blur():
    frame = synthetic.floor_and_wall(width=48, height=32).frame()
    r = METHODS["ssct"](frame)
    assert r.diagnostics["camera_facing_rays"] == 0
    assert "fallback_march" not in r.diagnostics["passes"]
    for name in NAMES:
        passes = METHODS[name](frame).diagnostics["passes"]
        assert not {"pre_convolution", "pre_integration", "trace_buffer_blur"} & set(passes), (name, passes)
    glossy = synthetic.floor_and_wall(width=48, height=32, roughness=0.2).frame()
    assert {"pre_convolution", "pre_integration"} <= set(METHODS["hzct"](glossy).diagnostics["passes"])
    assert "trace_buffer_blur" in METHODS["sslr"](glossy).diagnostics["passes"]


def test_no_reflective_pixel_runs_nothing():
    frame = synthetic.floor_and_wall(width=16, height=12).frame()
    frame = frame.replace(reflective=np.zeros(frame.shape, bool))
    for name in ALL:
        r = METHODS[name](frame)
        assert r.diagnostics["passes"] == [] and r.timings_ms == {}
        assert not r.radiance.any() and not r.coverage.any()


@pytest.mark.parametrize("name", ALL)
def test_roughness_zero_equals_mirror_trace_and_is_continuous(name):
    """At alpha = 0 the glossy machinery reduces exactly to the mirror trace;
    alpha = 1e-6 is within a tiny tolerance of it."""
    mirror = synthetic.floor_and_wall(width=64, height=48, roughness=0.0).frame()
    r0 = METHODS[name](mirror)
    # the same frame with a second, glossy material elsewhere forces the glossy passes to run
    rough = mirror.roughness.copy()
    rough[:2] = 0.3
    r0g = METHODS[name](mirror.replace(roughness=rough))
    m = mirror.reflective.copy()
    m[:2] = False
    np.testing.assert_allclose(r0g.radiance[m], r0.radiance[m], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(r0g.coverage[m], r0.coverage[m], rtol=1e-5, atol=1e-6)
    tiny = METHODS[name](synthetic.floor_and_wall(width=64, height=48, roughness=1e-6).frame())
    assert np.abs(tiny.radiance - r0.radiance).max() < 2e-3
    assert np.abs(tiny.coverage - r0.coverage).max() < 2e-3


@pytest.mark.parametrize("name", ALL)
def test_glossy_output_is_bounded_and_blurred(name):
    frame = synthetic.floor_and_wall(width=64, height=48, roughness=0.3).frame()
    r = METHODS[name](frame)
    assert np.isfinite(r.radiance).all() and np.isfinite(r.coverage).all()
    assert r.coverage.min() >= 0 and r.coverage.max() <= 1
    assert r.radiance.max() <= frame.max_radiance() * (1 + 1e-5)
    if name not in NAMES:
        return  # the published SSLR blurs its misses in: few pixels reach full coverage
    mirror = METHODS[name](synthetic.floor_and_wall(width=64, height=48).frame())
    # rough reflections vary less from pixel to pixel than mirror ones
    # sssr's coverage is the found share of the whole GGX lobe, whose tail leaves this
    # small frame: at alpha 0.3 no pixel reaches 0.9 (0.81 at most)
    full = 0.5 if name == "sssr" else 0.9
    m = frame.reflective & (r.coverage > full) & (mirror.coverage > 0.9)
    gx = lambda a: np.abs(np.diff(a[..., 0], axis=1))[m[:, 1:] & m[:, :-1]].mean()
    assert gx(r.radiance) < gx(mirror.radiance)


@pytest.mark.parametrize("name", ALL)
def test_repeated_runs_are_bit_identical(name):
    frame = synthetic.looking_down(width=48, height=32, roughness=0.1).frame()
    a, b = METHODS[name](frame), METHODS[name](frame)
    assert a.radiance.tobytes() == b.radiance.tobytes()
    assert a.coverage.tobytes() == b.coverage.tobytes()


def test_settings_type_is_checked():
    frame = synthetic.floor_and_wall(width=8, height=8).frame()
    with pytest.raises(TypeError, match="HZCTSettings"):
        METHODS["hzct"](frame, SSCTSettings())


@pytest.mark.parametrize("name", NAMES)
def test_half_resolution_trace_is_close_and_counts_its_passes(name):
    scene = synthetic.floor_and_wall(width=96, height=64)
    frame = scene.frame()
    settings = METHODS[name].settings_cls(resolution_scale=0.5)
    half, full = METHODS[name](frame, settings), METHODS[name](frame)
    assert half.radiance.shape == full.radiance.shape
    assert half.diagnostics["passes"][0] == "downsample" and half.diagnostics["passes"][-1] == "upsample"
    both = (half.coverage > 0) & (full.coverage > 0)
    assert both.sum() > 0.9 * (full.coverage > 0).sum()
    # hits agree to within the reduced pixel size (2 full-resolution pixels) plus the half-pixel offset
    err = np.linalg.norm(half.diagnostics["hit_px"] - full.diagnostics["hit_px"], axis=-1)[both]
    assert np.median(err) < 2.5
    with pytest.raises(ValueError, match="resolution_scale"):
        METHODS[name](frame, METHODS[name].settings_cls(resolution_scale=0.3))


@pytest.mark.parametrize("name", ["hzct", "ssct"])
def test_visibility_knob_skips_pre_integration(name):
    frame = synthetic.floor_and_wall(width=48, height=32, roughness=0.2).frame()
    settings = METHODS[name].settings_cls(visibility=False)
    r = METHODS[name](frame, settings)
    assert "pre_integration" not in r.diagnostics["passes"] and "pre_convolution" in r.diagnostics["passes"]
    # a flat wall is fully visible: the weighting changes nothing there
    d = METHODS[name](frame)
    np.testing.assert_allclose(r.coverage, d.coverage, atol=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_roughest_surface_is_continuous_and_not_a_mirror(name):
    """alpha = 1 once came out as a mirror (float32 tan(pi/2) < 0 made the blur
    radius negative): its output must be continuous with alpha = 0.95 and far
    from the mirror's."""
    run = lambda a: METHODS[name](synthetic.floor_and_wall(width=64, height=48, roughness=a).frame())
    r0, r95, r1 = run(0.0), run(0.95), run(1.0)
    m = (r0.coverage > 0) & (r1.coverage > 0)
    if not m.any():
        # a method that traces nothing this rough (sssr@paper: FidelityFX's roughness
        # threshold 0.2) is black there, continuously
        assert not r1.coverage.any() and not r95.coverage.any() and not r1.radiance.any()
        return
    d = lambda a, b: np.abs(a.radiance - b.radiance)[m].mean()
    assert d(r1, r95) < 0.1 * d(r1, r0)


@pytest.mark.parametrize(
    "cls, field, value",
    [
        (SSLRSettings, "max_steps", -1),
        (SSLRSettings, "stride_px", 0.0),
        (SSLRSettings, "thickness", -1.0),
        (HZCTSettings, "max_iterations", 0),
        (HZCTSettings, "cone_steps", 0),
        (HZCTSettings, "border_fade", 0.9),
        (SSCTSettings, "fallback_growth", 0.5),
        (SSCTSettings, "fallback_steps", -1),
        (SSCTSettings, "thickness", float("nan")),
    ],
)
def test_out_of_range_settings_name_the_field(cls, field, value):
    with pytest.raises(ValueError, match=f"{cls.__name__}.{field}"):
        cls(**{field: value})


def test_papers_sslr_reaches_only_its_published_stride_budget():
    """Hermanns' SSLR marches 200 steps of lerp(0.001, 0.1, alpha) uv: at alpha = 0
    no hit lies more than 0.2 uv from its pixel, while the default crosses the screen."""
    scene = synthetic.floor_and_wall(width=96, height=64)
    frame = scene.frame()
    ys, xs = np.mgrid[0:64, 0:96] + 0.5
    for name, inside in (("sslr@paper", True), ("sslr", False)):
        hp = METHODS[name](frame).diagnostics["hit_px"]
        hit = np.isfinite(hp[..., 0]) & frame.reflective
        d_uv = np.hypot((hp[..., 0] - xs) / 96, (hp[..., 1] - ys) / 64)[hit]
        assert hit.any()
        assert (d_uv.max() <= 0.2 + 1e-3) == inside, (name, d_uv.max())


def test_ssct_marches_the_rays_its_traversal_leaves_unfinished():
    """fallback_retry: a ray that runs out of Hi-Z iterations is marched, so a
    small traversal budget costs time, not hits (window at alpha 0 lost 36 hits
    to the 64-iteration budget before)."""
    scene = synthetic.floor_and_wall(width=96, height=64)
    frame = scene.frame()
    true_px, visible, _ = scene.mirror_hits(frame)
    want = visible & frame.reflective
    short = dict(max_iterations=3)
    none = METHODS["ssct"](frame, SSCTSettings(fallback_retry="none", **short))
    unfinished = METHODS["ssct"](frame, SSCTSettings(fallback_retry="unfinished", **short))
    full = METHODS["ssct"](frame, SSCTSettings(fallback_retry="none"))
    n_full = ((full.coverage > 0) & want).sum()
    assert ((none.coverage > 0) & want).sum() < 0.5 * n_full  # the budget cuts most rays short
    assert unfinished.diagnostics["retried_rays"] > 0
    assert ((unfinished.coverage > 0) & want).sum() >= n_full
    _, _, contact, err = _hit_error(scene, frame, unfinished)
    claims = (unfinished.coverage > 0) & ~contact
    assert (err[claims] <= 1.0).all()
    # 'none' is Hermanns: only rays at or below fallback_epsilon are marched
    assert none.diagnostics["retried_rays"] == 0
