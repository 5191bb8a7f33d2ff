"""Hi-Z pyramid and pre-integrated visibility against numpy references."""

import numpy as np
import pyramid_numpy
import pytest

from harness.frames import synthetic
from ssct import Camera, Frame, pyramid


def reduce_np(a: np.ndarray, op) -> np.ndarray:
    """One pyramid level in numpy: 2x2 blocks, plus the 3rd column/row of the
    last cell of an odd-sized axis (vectorised)."""
    h, w = a.shape
    nh, nw = max(h // 2, 1), max(w // 2, 1)

    def axis_blocks(n, nn):
        if n == 1:
            return [np.zeros(nn, int)]
        idx = [2 * np.arange(nn), 2 * np.arange(nn) + 1]
        if n % 2:
            extra = 2 * np.arange(nn) + 1
            extra[-1] = n - 1
            idx.append(extra)  # duplicates a covered texel except for the last cell
        return idx

    out = None
    for ys in axis_blocks(h, nh):
        for xs in axis_blocks(w, nw):
            v = a[np.ix_(ys, xs)]
            out = v if out is None else op(out, v)
    return out


def levels_np(a, op):
    out = [a]
    while out[-1].shape != (1, 1):
        out.append(reduce_np(out[-1], op))
    return out


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (7, 1), (3, 5), (13, 7), (1081, 1921)])
def test_hiz_matches_numpy_and_is_conservative(shape):
    rng = np.random.default_rng(shape[0] * 31 + shape[1])
    depth = rng.uniform(0.5, 50.0, shape).astype(np.float32)
    depth[rng.random(shape) < 0.1] = np.inf
    pyr = pyramid_numpy.build(depth)
    q = np.where(np.isfinite(depth), 1.0 / depth, 0.0).astype(np.float32)
    ref_near = levels_np(q, np.maximum)
    ref_far = levels_np(np.where(np.isfinite(depth), q, np.inf), np.minimum)
    assert pyr.n_levels == len(ref_near)
    for lvl in range(pyr.n_levels):
        np.testing.assert_array_equal(pyramid_numpy.level_numpy(pyr, "q_near", lvl), ref_near[lvl])
        np.testing.assert_array_equal(pyramid_numpy.level_numpy(pyr, "q_far", lvl), ref_far[lvl])
    # conservative: the cell of every pixel at every level bounds that pixel
    H, W = shape
    ys, xs = np.mgrid[0:H, 0:W]
    for lvl in range(pyr.n_levels):
        _, w, h = pyr.levels[lvl]
        cell = pyramid_numpy.level_numpy(pyr, "q_near", lvl)[np.minimum(ys >> lvl, h - 1), np.minimum(xs >> lvl, w - 1)]
        assert (cell >= q).all()


def _plane_scene(eye, target, width=64, height=48, normal_tilt=None):
    """One unbounded plane (a floor y = 0, or a tilted one) seen from `eye`."""
    cam = Camera(width, height, 60.0, 0.05, 1000.0, synthetic.look_at(eye, target))
    u, v = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    if normal_tilt is not None:
        t = np.radians(normal_tilt)
        v = (0.0, np.sin(t), np.cos(t))
    return synthetic.AnalyticScene(cam, (synthetic.Rect((0.0, 0.0, 0.0), u, v, reflective=True),))


def _geometry_cells(frame, lvl, pyr):
    """Cells of `lvl` that hold no sky pixel (numpy, from the frame itself)."""
    _, w, h = pyr.levels[lvl]
    sky = ~np.isfinite(frame.depth)
    H, W = sky.shape
    ys, xs = np.mgrid[0:H, 0:W]
    cell = np.minimum(ys >> lvl, h - 1) * w + np.minimum(xs >> lvl, w - 1)
    has_sky = np.bincount(cell.ravel(), weights=sky.ravel(), minlength=w * h) > 0
    return ~has_sky.reshape(h, w)


@pytest.mark.parametrize(
    "eye, target",
    [
        ((0.0, 0.05, 0.0), (0.0, 0.0, 10.0)),  # 0.3 degrees down: the floor at extreme grazing
        ((0.0, 0.3, 0.0), (0.0, 0.0, 10.0)),  # 1.7 degrees
        ((0.0, 1.0, 0.0), (0.0, 0.0, 6.0)),  # 9.5 degrees
        ((0.0, 3.0, 0.0), (2.0, 0.0, 4.0)),  # 34 degrees, rotated
    ],
)
def test_planar_visibility_is_one_on_unoccluded_planes_at_grazing_angles(eye, target):
    frame = _plane_scene(eye, target).frame()
    pyr = pyramid_numpy.build_for_frame(frame, "planar")
    for lvl in range(1, pyr.n_levels):
        v = pyramid_numpy.level_numpy(pyr, "visibility", lvl)
        geo = _geometry_cells(frame, lvl, pyr)
        if not geo.any():  # the coarsest cells straddle the horizon
            assert lvl >= 4
            break
        assert v[geo].min() >= 0.99, (lvl, v[geo].min())


def test_planar_visibility_on_a_tilted_wall_and_odd_sizes():
    frame = _plane_scene((0.3, 0.5, -4.0), (0.0, 0.0, 0.0), width=53, height=37, normal_tilt=70.0).frame()
    pyr = pyramid_numpy.build_for_frame(frame, "planar")
    for lvl in range(1, pyr.n_levels):
        geo = _geometry_cells(frame, lvl, pyr)
        assert pyramid_numpy.level_numpy(pyr, "visibility", lvl)[geo].min() >= 0.99


@pytest.mark.parametrize("model", ["hermanns", "book"])
def test_published_visibility_models_lose_visibility_on_a_grazing_floor(model):
    """What the planar model corrects (the same frame passes the test above): the
    published models read a slanted plane as partly occluded."""
    frame = _plane_scene((0.0, 1.0, 0.0), (0.0, 0.0, 6.0)).frame()
    pyr = pyramid_numpy.build_for_frame(frame, model)
    lows = [
        pyramid_numpy.level_numpy(pyr, "visibility", lvl)[_geometry_cells(frame, lvl, pyr)].min() for lvl in range(1, 4)
    ]
    assert min(lows) < 0.8, lows


def test_planar_visibility_behind_a_step_occluder_is_the_unoccluded_fraction():
    """A camera-facing wall at z = 10 with a camera-facing occluder at z = 5 over
    view x < x_edge. The occluder covers the pixel columns whose centres project
    left of the edge, px < W/2 + f x_edge / 5: each cell's visibility is the fraction
    of its pixels not covered (they see the back wall through the cell); a cell
    wholly on the occluder has nothing in front of it (visibility 1)."""
    W = H = 64
    cam = Camera(W, H, 60.0, 0.1, 100.0, np.eye(4))
    x_edge = 0.37
    wall = synthetic.Rect((0.0, 0.0, 10.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), reflective=True)
    occ = synthetic.Rect((x_edge - 50.0, 0.0, 5.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), half=(50.0, np.inf))
    frame = synthetic.AnalyticScene(cam, (wall, occ)).frame()
    edge_px = W / 2 + cam.focal_px * x_edge / 5.0
    covered = (np.arange(W) + 0.5) < edge_px  # occluded columns, analytically
    assert np.array_equal(np.isclose(frame.depth[0], 5.0), covered)
    pyr = pyramid_numpy.build_for_frame(frame, "planar")
    for lvl in range(1, pyr.n_levels):
        s = 1 << lvl
        frac = covered.reshape(-1, s).mean(axis=1)  # per cell column
        expect = np.where(frac == 1.0, 1.0, 1.0 - frac)
        v = pyramid_numpy.level_numpy(pyr, "visibility", lvl)
        np.testing.assert_allclose(v, np.broadcast_to(expect, v.shape), atol=1e-6, err_msg=f"level {lvl}")
    assert 0.0 < pyramid_numpy.level_numpy(pyr, "visibility", pyr.n_levels - 1)[0, 0] < 1.0


def test_visibility_models_bounded_on_random_depth_with_sky():
    rng = np.random.default_rng(3)
    H, W = 37, 53
    depth = rng.uniform(1, 100, (H, W))
    depth[rng.random(depth.shape) < 0.2] = np.inf
    n = rng.normal(size=(H, W, 3))
    n[..., 2] = -np.abs(n[..., 2]) - 0.1
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    geo = np.isfinite(depth)
    z = np.zeros((H, W, 3))
    frame = Frame(
        Camera(W, H, 60.0, 0.5, 200.0, np.eye(4)),
        np.where(geo[..., None], 0.5, 0.0) + z,
        depth,
        np.where(geo[..., None], n, (0.0, 0.0, -1.0)),
        np.where(geo, 0.2, 0.0),
        np.where(geo[..., None], 0.5, 0.0) + z,
        geo,
    )
    for model in ("planar", "hermanns", "book"):
        v = pyramid_numpy.build_for_frame(frame, model).data["visibility"].numpy()
        assert np.isfinite(v).all() and v.min() >= 0.0 and v.max() <= 1.0, model


def test_hermanns_visibility_matches_the_published_formula():
    """ForkENGINE SSCTVisibilityMapPixelShader.glsl: V = mean(z_i / max z_i * V_i) over 2x2."""
    rng = np.random.default_rng(5)
    depth = rng.uniform(2.0, 9.0, (16, 16))
    frame = Frame(
        Camera(16, 16, 60.0, 0.5, 50.0, np.eye(4)),
        np.full((16, 16, 3), 0.5),
        depth,
        np.tile([0.0, 0.0, -1.0], (16, 16, 1)),
        np.full((16, 16), 0.2),
        np.full((16, 16, 3), 0.5),
        np.ones((16, 16), bool),
    )
    pyr = pyramid_numpy.build_for_frame(frame, "hermanns")
    z, v = depth.astype(np.float32), np.ones((16, 16))
    for lvl in range(1, pyr.n_levels):
        kids_z = z.reshape(z.shape[0] // 2, 2, z.shape[1] // 2, 2)
        kids_v = v.reshape(kids_z.shape)
        zmax = kids_z.max(axis=(1, 3), keepdims=True)
        v = (kids_z / zmax * kids_v).mean(axis=(1, 3))
        z = kids_z.min(axis=(1, 3))
        np.testing.assert_allclose(pyramid_numpy.level_numpy(pyr, "visibility", lvl), v, rtol=1e-5)


@pytest.mark.parametrize("size", [(48, 32), (41, 27)])
def test_traversal_quad_holds_each_cells_nearest_plane_point_and_its_own_back(size):
    """build_hiz(..., quad_of=gb): per atlas texel (max over the cell of each pixel's nearest
    tangent-plane point, the level's q_back, dq/dx and dq/dy at level 0 and 0 above)."""
    from ssct.buffers import GBuffer

    W, H = size
    gb = GBuffer.from_frame(synthetic.looking_down(W, H, roughness=0.0).frame())
    pyr = pyramid.build_hiz(gb.depth, W, H, gb.q_lo, gb)
    quad = pyr.data[pyramid.TRAVERSAL_QUAD].numpy().reshape(-1, 4)
    q, dx, dy = (np.asarray(a.numpy()).reshape(H, W) for a in (gb.inv_depth, gb.dqdx, gb.dqdy))
    edge = np.where(q > 0, q + 0.5 * (np.abs(dx) + np.abs(dy)), 0.0).astype(np.float32)
    ref = levels_np(edge, np.maximum)
    for lvl, (off, w, h) in enumerate(pyr.levels):
        rows = [quad[off + y * W : off + y * W + w] for y in range(h)]
        got = np.stack(rows)  # (h, w, 4)
        np.testing.assert_array_equal(got[..., 0], ref[lvl])
        np.testing.assert_array_equal(got[..., 1], pyramid_numpy.level_numpy(pyr, "q_back", lvl))
        np.testing.assert_array_equal(got[..., 2], dx if lvl == 0 else 0.0)
        np.testing.assert_array_equal(got[..., 3], dy if lvl == 0 else 0.0)


def test_a_pyramid_without_the_quad_says_so():
    from ssct.buffers import GBuffer

    gb = GBuffer.from_frame(synthetic.looking_down(16, 12, roughness=0.0).frame())
    with pytest.raises(ValueError, match="quad_of"):
        pyramid.traversal_quad(pyramid.build_hiz(gb.depth, 16, 12, gb.q_lo))
