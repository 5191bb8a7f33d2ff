"""The closest-depth traversal (ssct.trace_closest) that SSCT's fallback and SSSR use, and
SSLR's bounded march: hits of camera-facing rays, cost logarithmic in the distance crossed,
budgets that finish, and step counts that do not grow with the resolution."""

import dataclasses
import math

import numpy as np
import pytest

from harness.frames import synthetic
from ssct import Camera, Frame, SSCTSettings, SSLRSettings, backend, get_method, pyramid, raysetup, trace_closest
from ssct.buffers import GBuffer
from ssct.cone import footprint_sigma
from ssct.trace import PATH_FALLBACK


@pytest.mark.parametrize("size", [(160, 120), (321, 199)])
def test_camera_facing_mirror_rays_hit_within_a_pixel(size):
    """looking_down: the rays towards the camera (SSCT's fallback) find their analytic hits."""
    W, H = size
    scene = synthetic.looking_down(W, H, roughness=0.0)
    frame = scene.frame()
    r = get_method("ssct")(frame)
    hit_px, visible, _ = scene.mirror_hits(frame)
    fb = (r.diagnostics["path"] == PATH_FALLBACK) & visible & frame.reflective
    assert fb.sum() > 100
    got = r.diagnostics["hit_px"][fb]
    found = np.isfinite(got[:, 0])
    assert found.mean() >= 0.99
    err = np.linalg.norm(got[found] - hit_px[fb][found], axis=1)
    assert (err <= 1.0).mean() >= 0.99


def _wall_frame(W, H, z=100.0):
    """A wall facing the camera at depth z over the whole screen."""
    cam = Camera(W, H, 60.0, 0.1, 1000.0, np.eye(4))
    depth = np.full((H, W), z, np.float32)
    normal = np.zeros((H, W, 3), np.float32)
    normal[..., 2] = -1.0
    return Frame(
        cam,
        np.full((H, W, 3), 0.5, np.float32),
        depth,
        normal,
        np.zeros((H, W), np.float32),
        np.full((H, W, 3), 0.5, np.float32),
        np.ones((H, W), bool),
    )


def _towards_camera_ray(gb, W, H):
    """One ray from the left border towards the camera, far in front of the wall: it crosses
    the whole screen without hitting anything."""
    T = backend.types()
    x0, y0 = 0.5, H // 2 + 0.5
    q0, dq = 0.1, 1e-6  # z = 10 in front of the wall at 100, and coming closer
    t_end = W - x0
    f = lambda v: T.Float(np.array([v], np.float32))  # noqa: E731
    return raysetup.Rays(
        T.UInt32(np.array([(H // 2) * W], np.uint32)),
        f(x0),
        f(y0),
        f(q0),
        f(1.0),
        f(0.0),
        f(dq),
        f(t_end),
        f(-0.5),
        f(0.8),
        f(0.0),
        T.Bool(np.array([False])),
    )


def test_iterations_grow_with_the_log_of_the_distance():
    """A ray crossing empty screen climbs a level per step: O(log W) iterations, not W."""
    counts = {}
    for W in (256, 1024, 4096):
        H = 16
        frame = _wall_frame(W, H)
        gb = GBuffer.from_frame(frame)
        pyr = pyramid.build_hiz(gb.depth, W, H, gb.q_lo, gb)
        found, t, it, unfinished = trace_closest.trace(pyr, gb, _towards_camera_ray(gb, W, H), 10_000, 0.02)
        assert not found.numpy()[0] and not unfinished.numpy()[0]
        counts[W] = int(it.numpy()[0])
        assert counts[W] <= 4 * math.log2(W) + 8, counts
    # 16x the distance: a handful more iterations, not 16x
    assert counts[4096] <= counts[256] + 16, counts


def _away_ray(W, H, q_hit):
    """One ray from the left border moving away from the camera (z from 10 to the wall's 100)
    along the middle row, reaching the wall's depth at t = W / 2."""
    T = backend.types()
    x0, y0, q0 = 0.5, H // 2 + 0.5, 0.1
    f = lambda v: T.Float(np.array([v], np.float32))  # noqa: E731
    dq = (q_hit - q0) / (W / 2)
    return raysetup.Rays(
        T.UInt32(np.array([(H // 2) * W], np.uint32)),
        *(f(v) for v in (x0, y0, q0, 1.0, 0.0, dq, W - x0, 0.5, 0.8, 0.0)),
        T.Bool(np.array([False])),
    )


def test_a_resumed_ray_finds_the_same_hit_in_fewer_iterations():
    """t_start (SSCT's retried rays resume where the Hi-Z traversal left them): the same hit,
    bit for bit, from fewer iterations."""
    W, H = 1024, 16
    frame = _wall_frame(W, H)
    gb = GBuffer.from_frame(frame)
    pyr = pyramid.build_hiz(gb.depth, W, H, gb.q_lo, gb)
    T = backend.types()
    rays = _away_ray(W, H, 0.01)
    full = trace_closest.trace(pyr, gb, rays, 10_000, 0.02)
    resumed = trace_closest.trace(pyr, gb, rays, 10_000, 0.02, T.Float(np.array([W / 2 - 40.0], np.float32)))
    assert full[0].numpy()[0] and resumed[0].numpy()[0]
    assert abs(full[1].numpy()[0] - W / 2) <= 1.0
    assert resumed[1].numpy()[0] == full[1].numpy()[0]
    assert 0 < resumed[2].numpy()[0] < full[2].numpy()[0]


def test_fallback_budget_finishes():
    """At most 0.5 % of SSCT's fallback rays run out of their budget on looking_down."""
    frame = synthetic.looking_down(320, 240, roughness=0.0).frame()
    r = get_method("ssct")(frame)
    left = r.diagnostics["unfinished"]["fallback_march"]
    assert left <= 0.005 * r.diagnostics["fallback_rays"], r.diagnostics["unfinished"]


def test_linear_fallback_stays_a_knob():
    frame = synthetic.looking_down(96, 72, roughness=0.0).frame()
    lin = get_method("ssct")(frame, SSCTSettings(fallback_mode="linear"))
    hiz = get_method("ssct")(frame)
    assert lin.diagnostics["hits"] > 0
    assert abs(hiz.diagnostics["hits"] - lin.diagnostics["hits"]) <= 0.02 * lin.diagnostics["hits"]
    assert "fallback_march" not in lin.diagnostics["unfinished"]


def test_sslr_step_count_does_not_grow_with_the_resolution():
    """SSLR's default ('extent'): at most extent_steps + 1 samples per ray at any size; the
    1 px march ('px') grows with the screen."""
    n = SSLRSettings().extent_steps
    most = {}
    for W, H in ((160, 120), (640, 480)):
        frame = synthetic.looking_down(W, H, roughness=0.0).frame()
        it = get_method("sslr")(frame).diagnostics["iterations"][frame.reflective]
        assert it.max() <= n + 1
        most[W] = it.max()
    px = get_method("sslr")(frame, SSLRSettings(stride_mode="px")).diagnostics["iterations"][frame.reflective]
    assert px.max() > n + 1


def test_sslr_glossy_march_is_logarithmic_and_finds_the_planes_hits():
    """Glossy pixels (glossy_stride, the default): steps that grow with the blur's footprint
    take far fewer samples than the extent stride, never more than a geometric series from
    the first stride (glossy_first_stride extent strides) needs to reach t_end at any
    resolution, and
    on the analytic box (planes only: nothing thin to step over) find nearly all the same
    hits, within a pixel."""
    st = SSLRSettings()
    g = 1.0 + st.glossy_stride * float(footprint_sigma(1.0, 0.1))
    bound = math.ceil(math.log1p((g - 1.0) * st.extent_steps / st.glossy_first_stride) / math.log(g)) + 1
    for W, H in ((160, 120), (640, 480)):
        scene = synthetic.looking_down(W, H, roughness=0.1)
        frame = scene.frame()
        coarse = get_method("sslr")(frame)
        fine = get_method("sslr")(frame, SSLRSettings(glossy_stride=0.0))
        m = frame.reflective
        it_c, it_f = coarse.diagnostics["iterations"][m], fine.diagnostics["iterations"][m]
        assert it_c.max() <= bound, (it_c.max(), bound)
        # 0.66 at 160x120 (short rays: the first step is 1 px either way), 0.45 at 640x480
        assert it_c.mean() <= (0.8 if W < 640 else 0.5) * it_f.mean(), (it_c.mean(), it_f.mean())
        got_c, got_f = coarse.diagnostics["hit_px"][m], fine.diagnostics["hit_px"][m]
        both = np.isfinite(got_f[:, 0])
        # 98.9 % (160x120) and 99.1 % (640x480): the rest lie on the box's edges, where a long
        # step lands behind the next wall, beyond its thickness, and the ray marches on
        assert np.isfinite(got_c[both, 0]).mean() >= 0.985
        ok = both & np.isfinite(got_c[:, 0])
        assert (np.linalg.norm(got_c[ok] - got_f[ok], axis=1) <= 1.0).mean() >= 0.99


def test_sslr_glossy_first_stride_moves_glossy_pixels_only():
    """``glossy_first_stride`` sets the first stride of glossy pixels alone: on a frame with
    mirror and glossy pixels the mirror pixels' samples and hits are the same, bit for bit,
    at any value, and a coarser first stride takes fewer samples on the glossy ones."""
    frame = synthetic.looking_down(160, 120, roughness=0.1).frame()
    rough = frame.roughness.copy()
    rough[:, : rough.shape[1] // 2] = 0.0  # the left half mirrors
    frame = dataclasses.replace(frame, roughness=rough)
    fine = get_method("sslr")(frame, SSLRSettings(glossy_first_stride=1.0))
    coarse = get_method("sslr")(frame, SSLRSettings(glossy_first_stride=4.0))
    mirror = frame.reflective & (rough == 0.0)
    glossy = frame.reflective & (rough > 0.0)
    assert mirror.any() and glossy.any()
    for key in ("iterations", "hit_px"):
        np.testing.assert_array_equal(fine.diagnostics[key][mirror], coarse.diagnostics[key][mirror])
    assert coarse.diagnostics["iterations"][glossy].mean() < 0.9 * fine.diagnostics["iterations"][glossy].mean()
