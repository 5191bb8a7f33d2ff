"""Temporal accumulation (harness/suites/accumulate.py): exact reprojection on sliding cameras,
disocclusion rejection at a depth step, the neighbourhood clamp's bounds, variance reduction of
SSSR with a new seed per frame, determinism, and the knobs' checks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from harness.scoring import metrics
from harness.suites import accumulate as A
from harness.suites import temporal
from ssct.frame import Camera, Frame

pytestmark = pytest.mark.usefixtures("llvm_kernels")


def _translate(x):
    m = np.eye(4)
    m[0, 3] = -x  # world -> view of a camera at (x, 0, 0) looking along +z
    return m


def _frame(W, H, cam_x, depth, color=None, fov=60.0):
    """A Frame of fronto-parallel surfaces (normals facing the camera) at the given view depths."""
    cam = Camera(W, H, fov, 0.1, 100.0, _translate(cam_x))
    depth = np.broadcast_to(np.asarray(depth, np.float64), (H, W))
    normal = np.zeros((H, W, 3))
    normal[..., 2] = -1.0
    color = np.full((H, W, 3), 0.5) if color is None else color
    return Frame(cam, color, depth, normal, np.zeros((H, W)), np.full((H, W, 3), 0.05), np.ones((H, W), bool))


def test_one_pixel_slide_reprojects_exactly():
    W, H, z = 40, 24, 4.0
    f = Camera(W, H, 60.0, 0.1, 100.0).focal_px
    s = z / f  # camera step that moves a wall at depth z by exactly 1 px
    prev, cur = _frame(W, H, 0.0, z), _frame(W, H, s, z)
    px, py, q = A.reproject(cur, prev)
    j = np.arange(W) + 0.5
    assert np.allclose(px, j[None, :] + 1.0, atol=1e-9) and np.allclose(py, (np.arange(H) + 0.5)[:, None], atol=1e-9)
    assert np.allclose(q[..., 2], z)
    hist = np.random.default_rng(1).uniform(0, 1, (H, W, 3))
    read, valid = A.reproject_history(hist, cur, prev)
    assert valid[:, :-1].all() and not valid[:, -1].any()  # the last column slid in from off screen
    assert np.allclose(read[:, :-1], hist[:, 1:], atol=1e-9)
    assert (read[:, -1] == 0).all()
    # the full step with blend -> 0 and no clamp returns the history read where it is valid
    out, v2 = A.accumulate_step(hist, np.zeros((H, W, 3)), cur, prev, A.AccumulateSettings(blend=1e-12, clamp="none"))
    assert np.array_equal(v2, valid) and np.allclose(out[:, :-1], hist[:, 1:], atol=1e-9)
    assert (out[:, -1] == 0).all()  # rejected: the current frame


def test_synthetic_sliding_camera_reprojects_world_points():
    """On the analytic floor-and-wall path, a colour that is a smooth function of the world point
    (here the point itself) read from frame t-1's pixels at the reprojected position matches its
    analytic value at frame t's pixels, wherever the history is accepted; most pixels are."""
    frames, _ = temporal.synthetic_path(96, 54, frames=2, step=0.1)
    prev, cur = frames[0].frame, frames[1].frame

    def world(fr):
        p = fr.view_positions()
        Mi = np.linalg.inv(fr.camera.world_to_view)
        return np.where(np.isfinite(fr.depth)[..., None], p @ Mi[:3, :3].T + Mi[:3, 3], 0.0)

    hist, truth = world(prev), world(cur)
    out, valid = A.accumulate_step(
        hist, np.zeros_like(truth), cur, prev, A.AccumulateSettings(blend=1e-12, clamp="none")
    )
    geo = np.isfinite(cur.depth)
    assert valid.sum() > 0.9 * geo.sum() and not (valid & ~geo).any()
    # inside a surface all four taps count: the bilinear read is the point, to rounding (a sideways truck
    # keeps every point on its row, and along a row each plane's point is affine in px); next to the
    # floor-wall crease only the taps on the point's own surface count (the wall's normal is 90
    # degrees off), and the renormalised read stays within a pixel's footprint of the point
    footprint = cur.depth / cur.camera.focal_px
    err = np.linalg.norm(out - truth, axis=-1) / np.where(geo, footprint, 1.0)
    n = cur.normal
    same = np.ones(geo.shape, bool)
    for dy in (-2, -1, 0, 1, 2):
        for dx in (-2, -1, 0, 1, 2):
            same &= (np.roll(n, (dy, dx), (0, 1)) * n).sum(-1) > 0.99
    # and inside the pixel centres of frame t-1 (within half a pixel of its border the taps are the edge's)
    px, py, _ = A.reproject(cur, prev)
    H, W = cur.shape
    with np.errstate(invalid="ignore"):
        inner = (px >= 0.5) & (px <= W - 0.5) & (py >= 0.5) & (py <= H - 0.5)
    interior = valid & same & inner
    assert interior.sum() > 0.8 * geo.sum()
    assert err[interior].max() < 1e-6, float(err[interior].max())
    assert err[valid].max() < 1.0, float(err[valid].max())
    # the colour buffer itself (view-independent emission here) reprojects onto the same colours
    col, vc = A.reproject_history(prev.color, cur, prev)
    assert np.median(np.abs(col[vc] - cur.color[vc])) < 1e-3


def _two_depth_frame(W, H, cam_x, near=2.0, far=6.0):
    """A near wall at z = near covering world x <= 0, a far wall at z = far behind it."""
    f = Camera(W, H, 60.0, 0.1, 100.0).focal_px
    dx = (np.arange(W) + 0.5 - W / 2) / f
    hit_near = cam_x + dx * near <= 0
    depth = np.where(hit_near, near, far)[None, :].repeat(H, 0)
    return _frame(W, H, cam_x, depth), depth


def test_disocclusion_rejected_at_a_depth_step():
    W, H = 64, 16
    prev, _ = _two_depth_frame(W, H, 0.0)
    cur, depth = _two_depth_frame(W, H, 0.3)
    f = cur.camera.focal_px
    X = 0.3 + (np.arange(W) + 0.5 - W / 2) / f * depth[0]  # world x each pixel sees
    # far-wall pixels whose point was behind the near wall from the previous camera
    hidden = (depth[0] == 6.0) & (X * 2.0 / 6.0 <= 0)
    assert hidden.sum() >= 3
    _, valid = A.reproject_history(np.ones((H, W)), cur, prev, depth_tolerance=0.02)
    px_prev, _, _ = A.reproject(cur, prev)
    px_prev = px_prev[0]
    # the step lies at px = W/2 in frame t-1; pixels whose taps all sit on one side of it keep their history
    clear = ~hidden & (np.abs(px_prev - W / 2) > 1.5) & (px_prev >= 0) & (px_prev <= W)
    assert not valid[:, hidden].any()
    assert clear.sum() > W // 2 and valid[:, clear].all()
    # the output there is the current frame, untouched
    cur_img = np.random.default_rng(2).uniform(0, 1, (H, W, 3))
    out, _ = A.accumulate_step(np.full((H, W, 3), 9.0), cur_img, cur, prev, A.AccumulateSettings(clamp="none"))
    assert np.array_equal(out[:, hidden], cur_img[:, hidden].astype(out.dtype))
    # a tolerance wider than the step accepts the wrong surface
    _, loose = A.reproject_history(np.ones((H, W)), cur, prev, depth_tolerance=10.0)
    assert loose[:, hidden].all()


def test_static_camera_depth_change_is_rejected():
    W, H = 32, 20
    d_prev = np.full((H, W), 6.0)
    d_prev[5:12, 8:20] = 2.0  # an object that has gone in frame t
    prev, cur = _frame(W, H, 0.0, d_prev), _frame(W, H, 0.0, 6.0)
    _, valid = A.reproject_history(np.ones((H, W, 3)), cur, prev)
    assert not valid[5:12, 8:20].any()
    assert valid.sum() == H * W - 7 * 12


def _brute_box(cur, mask, mode, k):
    H, W, C = cur.shape
    lo, hi = np.full(cur.shape, np.nan), np.full(cur.shape, np.nan)
    for i in range(H):
        for j in range(W):
            vals = [
                cur[a, b]
                for a in range(max(i - 1, 0), min(i + 2, H))
                for b in range(max(j - 1, 0), min(j + 2, W))
                if mask[a, b]
            ]
            if not vals:
                continue
            v = np.asarray(vals)
            if mode == "minmax":
                lo[i, j], hi[i, j] = v.min(0), v.max(0)
            else:
                lo[i, j], hi[i, j] = v.mean(0) - k * v.std(0), v.mean(0) + k * v.std(0)
    return lo, hi


@pytest.mark.parametrize("mode,k", [("minmax", 1.0), ("variance", 1.0), ("variance", 2.5)])
def test_clamp_bounds_the_output_by_the_neighbourhood(mode, k):
    rng = np.random.default_rng(3)
    H, W = 12, 17
    cur = rng.uniform(0, 1, (H, W, 3))
    hist = rng.uniform(-1, 2, (H, W, 3))
    mask = rng.uniform(size=(H, W)) < 0.8
    lo, hi = _brute_box(cur, mask, mode, k)
    c = A.neighbourhood_clamp(hist, cur, mask, mode, k)
    m = mask
    assert np.allclose(np.clip(hist, lo, hi)[m], c[m], atol=1e-12)
    assert np.array_equal(c[~m], hist[~m])  # outside the mask: untouched
    assert (np.abs(c - hist)[m] > 0).any()  # it did clamp something
    # a blended output stays inside [min, max] of the neighbourhood (minmax) / the box (variance)
    fr = _frame(W, H, 0.0, 3.0)
    out, valid = A.accumulate_step(
        hist,
        cur,
        fr,
        fr,
        A.AccumulateSettings(blend=0.3, clamp=mode, clamp_k=k),
        mask=mask,
        prev_mask=np.ones((H, W), bool),
    )
    assert valid[m].all()
    lo_mm, hi_mm = _brute_box(cur, mask, "minmax", 1.0)
    lo_b, hi_b = np.minimum(lo, cur), np.maximum(hi, cur)
    bound_lo, bound_hi = (lo_mm, hi_mm) if mode == "minmax" else (lo_b, hi_b)
    assert (out[m] >= bound_lo[m] - 1e-12).all() and (out[m] <= bound_hi[m] + 1e-12).all()
    assert np.array_equal(out[~m], cur[~m])
    # a one-channel image is clamped the same way as each channel of a three-channel one
    c1 = A.neighbourhood_clamp(hist[..., 1], cur[..., 1], mask, mode, k)
    assert c1.shape == (H, W) and np.array_equal(c1, c[..., 1])


def test_static_camera_accumulation_reduces_sssr_variance():
    """With a static camera and a new seed every frame, accumulated SSSR is closer to its own mean
    (over other seeds) than any single frame: at least 2x lower relMSE. The same seeds give the
    same output, bit for bit."""
    from ssct import METHODS

    frames, _ = temporal.synthetic_path(48, 27, frames=1, step=0.0, roughness=0.1)
    fr = frames[0].frame
    m = METHODS["sssr"]
    base = dataclasses.replace(m.default_settings(), mirror_hits=False)
    run = lambda seed: np.asarray(m(fr, dataclasses.replace(base, seed=seed)).radiance)
    n = 8
    seq = [run(k) for k in range(n)]
    mean = np.mean([run(1000 + k) for k in range(16)], axis=0)
    mask = fr.reflective & (fr.roughness > 0)
    assert mask.sum() > 100
    st = A.AccumulateSettings(blend=0.2)
    acc, used = A.accumulate(seq, [fr] * n, st, masks=[fr.reflective] * n)
    assert used[0] == 0.0 and all(u == 1.0 for u in used[1:])
    single = np.mean([metrics.relmse(s, mean, mask) for s in seq])
    accumulated = metrics.relmse(acc[-1], mean, mask)
    assert accumulated < 0.5 * single, (accumulated, single)
    # deterministic per seed
    again, _ = A.accumulate([run(k) for k in range(n)], [fr] * n, st, masks=[fr.reflective] * n)
    assert all(np.array_equal(a, b) for a, b in zip(acc, again))
    # a deterministic method accumulates to itself (the same seed every frame)
    same, _ = A.accumulate([seq[0]] * n, [fr] * n, st, masks=[fr.reflective] * n)
    assert np.allclose(same[-1], seq[0], rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    "knob,value",
    [
        ("blend", 0.0),
        ("blend", 1.5),
        ("blend", math.nan),
        ("blend", "0.1"),
        ("depth_tolerance", 0.0),
        ("depth_tolerance", -1.0),
        ("depth_tolerance", math.inf),
        ("clamp", "max"),
        ("clamp_k", 0.0),
        ("clamp_k", True),
        ("normal_cos", 1.5),
        ("normal_cos", math.nan),
    ],
)
def test_bad_knobs_raise_naming_the_knob(knob, value):
    with pytest.raises(ValueError, match=rf"AccumulateSettings\.{knob}"):
        A.AccumulateSettings(**{knob: value})


def test_mismatched_inputs_raise():
    fr = _frame(8, 6, 0.0, 3.0)
    with pytest.raises(ValueError, match="3 images for 2 frames"):
        A.accumulate([np.zeros((6, 8, 3))] * 3, [fr, fr])
    with pytest.raises(ValueError, match="history is"):
        A.reproject_history(np.zeros((5, 8, 3)), fr, fr)
    with pytest.raises(ValueError, match="clamp must be"):
        A.neighbourhood_clamp(np.zeros((6, 8, 3)), np.zeros((6, 8, 3)), None, "median")


def test_reflection_points_are_the_mirror_images_of_the_hits():
    """On the analytic mirror floor, the point along the view ray at camera -> floor -> hit is the
    hit mirrored about the floor (y -> -y in world space), to a fraction of the hit's pixel size."""
    from harness.frames import synthetic

    sc = synthetic.floor_and_wall(96, 54)
    fr = sc.frame()
    hit_px, visible, _ = sc.mirror_hits(fr)
    hit_px = np.where((visible & fr.reflective)[..., None], hit_px, np.nan)
    ok = np.isfinite(hit_px).all(-1)
    assert ok.sum() > 500
    V = A.reflection_points(fr, hit_px)
    assert np.isfinite(V[ok]).all() and np.isnan(V[~ok]).all()
    Mi = np.linalg.inv(fr.camera.world_to_view)
    Vw = V[ok] @ Mi[:3, :3].T + Mi[:3, 3]
    # the exact hit: the mirror ray from the floor point onto the wall (z = 6 in world)
    X = fr.view_positions()[ok] @ Mi[:3, :3].T + Mi[:3, 3]
    Yw = Vw * np.array([1.0, -1.0, 1.0])  # un-mirror the image: it must be on the wall
    assert np.allclose(Vw[:, 1], -np.abs(Vw[:, 1])) and (X[:, 1] == pytest.approx(0.0, abs=1e-6))
    footprint = 6.0 / fr.camera.focal_px
    assert np.abs(Yw[:, 2] - 6.0).max() < 2 * footprint
    # and on the floor point's mirror ray (the view direction with y flipped)
    v = X - Mi[:3, 3]
    r = v * np.array([1.0, -1.0, 1.0])
    d = Yw - X
    cos = (d * r).sum(1) / np.linalg.norm(d, axis=1) / np.linalg.norm(r, axis=1)
    assert cos.min() > 1 - 1e-4


def test_reflection_motion_follows_the_reflection():
    """A deterministic method's output on the truck path: read at the reflection's motion, the
    previous frame's reflection lands on the current one (the mirror's image moves less than the
    floor); read at the surface's, it is off by the parallax."""
    from ssct import METHODS

    frames, _ = temporal.synthetic_path(96, 54, frames=2, step=0.1)
    prev, cur = frames[0].frame, frames[1].frame
    r0, r1 = METHODS["ssct"](prev), METHODS["ssct"](cur)
    good = cur.reflective & (r1.coverage > 0.99)
    errs = {}
    for motion in A.MOTIONS:
        st = A.AccumulateSettings(blend=1e-9, clamp="none", motion=motion)
        out, valid = A.accumulate_step(
            r0.radiance,
            r1.radiance,
            cur,
            prev,
            st,
            mask=cur.reflective,
            prev_mask=prev.reflective,
            hit_px=r1.diagnostics["hit_px"],
        )
        m = valid & good
        assert m.sum() > 0.9 * good.sum()
        errs[motion] = float(np.median(np.abs(out - r1.radiance).mean(-1)[m]))
    assert errs["reflection"] < 0.2 * errs["surface"], errs
    with pytest.raises(ValueError, match="needs the frame's hit_px"):
        A.accumulate_step(r0.radiance, r1.radiance, cur, prev, A.AccumulateSettings(motion="reflection"))
    with pytest.raises(ValueError, match=r"AccumulateSettings\.motion"):
        A.AccumulateSettings(motion="optical-flow")
