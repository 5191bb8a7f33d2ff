"""Property-based tests (Hypothesis): random valid Frames through every method, random
invalid Frames into the Frame contract.

Valid Frames come from two kinds of generator:

* ``noise_frames``: per-pixel arrays (depth from a small palette of values between
  1e-4 and 1e6 and +inf, per-pixel noise or constant; normals at any angle facing
  the camera; roughness with exact 0 and 1; HDR colour up to 1e6; any valid camera);
* ``scene_frames``: analytic scenes (``harness.frames.synthetic``) of random rectangles,
  and the floor/wall and looking-down set-ups with random parameters, whose depth
  fields are planes, so rays really hit something.

Every method in ``ssct.METHODS`` must return, on every valid Frame, what
``harness.suites.stability_checks.check_reflection`` checks (finite, coverage in [0, 1],
non-negative, no brighter than ``Frame.max_radiance()`` (relative 1e-5), radiance 0
where coverage is 0, bit-identical on a second run), and 0 on non-reflective pixels.

Dr.Jit compiles a kernel per image size and configuration, so sizes come from a
short list (``SIZES``, with the 1xN / Nx1 extremes): after the first example of a
size, the kernels are cached. The counterexamples Hypothesis found (all in the Frame
contract; none in a kernel) are kept as ``@example``s below and as explicit cases in
tests/test_bad_input.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, example, given, settings
from hypothesis import strategies as st

from harness.frames import synthetic
from harness.suites.stability_checks import check_reflection
from ssct import METHODS, Camera, Frame, FrameError

#: Deterministic and bounded (CI runs the same examples every time, in well under a minute):
#: the method properties run VALID_EXAMPLES frames each (every method twice on each),
#: the contract properties (numpy only) INVALID_EXAMPLES.
settings.register_profile(
    "ssct",
    max_examples=40,
    deadline=None,
    derandomize=True,
    print_blob=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("ssct")
VALID_EXAMPLES, INVALID_EXAMPLES = 25, 40

ALL = list(METHODS)
#: (width, height): a few sizes (each compiles its own kernels), 1 and 64 at the extremes;
#: repeated entries weight the draw towards small frames (Hypothesis shrinks towards the first).
SIZES = [(7, 5), (1, 1), (7, 5), (1, 64), (24, 18), (64, 1), (7, 5)]

# ---- valid Frames -------------------------------------------------------------------------------

log_uniform = lambda lo, hi: st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


@st.composite
def cameras(draw, sizes=st.sampled_from(SIZES)):
    w, h = draw(sizes)
    fov = draw(st.one_of(st.floats(1.0, 170.0), st.sampled_from([1e-3, 60.0, 179.99])))
    near = draw(st.one_of(log_uniform(1e-6, 1e3), st.sampled_from([1e-4, 0.1])))
    far = near * draw(st.one_of(log_uniform(1.0 + 1e-6, 1e12), st.sampled_from([1e3, 1e10])))
    return Camera(w, h, fov, near, far)


DEPTHS = st.one_of(log_uniform(1e-4, 1e6), st.sampled_from([1e-4, 1.0, 1e6, math.inf]))
ROUGHNESS = st.one_of(st.sampled_from([0.0, 1.0, 0.0, 0.5]), st.floats(0.0, 1.0))


def facing(normal: np.ndarray, view_dirs: np.ndarray) -> np.ndarray:
    """Unit normals (float64) turned to face the camera: n . v < 0 for the view direction v."""
    n = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
    s = np.sign((n * view_dirs).sum(-1, keepdims=True))
    return np.where(s > 0, -n, n)


@st.composite
def noise_frames(draw, sizes=st.sampled_from(SIZES)):
    """Per-pixel random arrays: the parameters are drawn (and shrunk) by Hypothesis,
    the per-pixel noise comes from a drawn seed."""
    cam = draw(cameras(sizes))
    H, W = cam.height, cam.width
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pick = lambda palette, shape: np.asarray(palette, np.float64)[rng.integers(0, len(palette), shape)]
    # depth: a palette of values (sky included) per pixel, optionally with relative noise
    depths = draw(st.lists(DEPTHS, min_size=1, max_size=4))
    depth = pick(depths, (H, W))
    geo = np.isfinite(depth)
    if draw(st.booleans()):
        noise = np.exp(rng.normal(0.0, draw(st.floats(1e-6, 1.0)), (H, W)))
        depth = np.where(geo, np.clip(depth * noise, 1e-4, 1e6), np.inf)
    # normals, facing the camera: one direction for all pixels (a plane's), random per
    # pixel, or grazing (almost perpendicular to the view ray: reflected rays skim it)
    v = cam.pixel_view_dirs()
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    mode = draw(st.sampled_from(["plane", "random", "grazing", "towards"]))
    if mode == "plane":
        n = np.broadcast_to(rng.normal(size=3), (H, W, 3))
    elif mode == "random":
        n = rng.normal(size=(H, W, 3))
    elif mode == "grazing":
        side = np.cross(v, rng.normal(size=(H, W, 3)))
        side /= np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-300)
        n = side - draw(st.sampled_from([0.0, 1e-6, 1e-3, 0.1])) * v
    else:  # towards the camera: the mirror ray goes straight back along the view ray
        n = -v
    n = np.where(np.linalg.norm(n, axis=-1, keepdims=True) > 1e-12, n, -v)
    normal = np.where(geo[..., None], facing(n, v), 0.0)
    rough = pick(draw(st.lists(ROUGHNESS, min_size=1, max_size=3)), (H, W))
    scale = draw(st.one_of(st.sampled_from([1.0, 1e6]), log_uniform(1e-3, 1e6)))
    color = scale * rng.random((H, W, 3)) ** draw(st.sampled_from([1.0, 8.0]))
    albedo = rng.random((H, W, 3))
    p_refl = draw(st.sampled_from([1.0, 0.5, 0.1]))
    reflective = geo & (rng.random((H, W)) < p_refl)
    return Frame(cam, color, depth, normal, rough, albedo, reflective)


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


@st.composite
def rect_scenes(draw):
    """1 to 4 random rectangles in view space in front of the camera, some reflective."""
    cam = draw(cameras())
    rects = []
    for _ in range(draw(st.integers(1, 4))):
        dist = draw(st.one_of(log_uniform(1e-3, 1e5), st.just(2.0)))
        off = draw(st.tuples(*[st.floats(-1.0, 1.0)] * 2))
        centre = (off[0] * dist, off[1] * dist, dist)
        axes = draw(st.tuples(*[st.floats(-1.0, 1.0)] * 6))
        u = np.asarray(axes[:3]) + [1e-3, 0.0, 0.0]
        w2 = np.asarray(axes[3:]) + [0.0, 1e-3, 1e-3]
        u = _unit(u)
        v = np.cross(u, w2)
        v = _unit(v if np.linalg.norm(v) > 1e-9 else np.cross(u, [0.0, 0.0, 1.0]) + [0, 1e-3, 0])
        half = draw(st.sampled_from([(np.inf, np.inf), (0.5 * dist, 0.5 * dist), (0.1 * dist, 2.0 * dist)]))
        color = tuple(
            draw(st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.0, 1e6]), log_uniform(1e-3, 1e6))) for _ in range(3)
        )
        rects.append(
            synthetic.Rect(
                centre,
                tuple(u),
                tuple(v),
                half,
                color=color,
                reflective=draw(st.booleans()),
                roughness=draw(ROUGHNESS),
                albedo=draw(st.floats(0.0, 1.0)),
            )
        )
    return synthetic.AnalyticScene(cam, tuple(rects)).frame()


@st.composite
def setup_scenes(draw):
    """The floor/wall and looking-down set-ups with random parameters."""
    w, h = draw(st.sampled_from(SIZES))
    kw = dict(
        width=w,
        height=h,
        roughness=draw(ROUGHNESS),
        fov_x=draw(st.floats(20.0, 120.0)),
        near=draw(log_uniform(1e-4, 0.5)),
        far=draw(log_uniform(10.0, 1e6)),
    )
    if draw(st.booleans()):
        return synthetic.floor_and_wall(wall_z=draw(st.floats(1.0, 1e3)), **kw).frame()
    return synthetic.looking_down(tilt_deg=draw(st.floats(5.0, 85.0)), box_z=draw(st.floats(0.5, 2.5)), **kw).frame()


scene_frames = st.one_of(rect_scenes(), setup_scenes())


def check_all_methods(frame: Frame, names=ALL):
    """Every safety property of every method on one frame."""
    event(
        f"{frame.shape[1]}x{frame.shape[0]}, {'glossy' if (frame.roughness[frame.reflective] > 0).any() else 'mirror'}"
    )
    for name in names:
        a, b = METHODS[name](frame), METHODS[name](frame)
        event(f"{name}: {'hits' if (a.coverage > 0).any() else 'no hit'}")
        checks = check_reflection(frame, a, b)
        failed = {k: v for k, v in checks.items() if not v["passed"]}
        assert not failed, f"{name} on a {frame.shape[1]}x{frame.shape[0]} frame: {failed}"
        off = ~frame.reflective
        assert not a.radiance[off].any() and not a.coverage[off].any(), (
            f"{name}: output on {int((off & ((a.coverage != 0) | a.radiance.any(-1))).sum())} non-reflective pixels"
        )


@settings(max_examples=VALID_EXAMPLES)
@given(noise_frames())
def test_every_method_is_safe_on_random_per_pixel_frames(frame):
    check_all_methods(frame)


@settings(max_examples=VALID_EXAMPLES)
@given(scene_frames)
def test_every_method_is_safe_on_random_analytic_scenes(frame):
    check_all_methods(frame)


# ---- invalid Frames -----------------------------------------------------------------------------
# Any size: the Frame is rejected before a kernel runs, so nothing compiles.
ANY_SIZE = st.tuples(st.integers(1, 64), st.integers(1, 64))
FIELDS = ("color", "depth", "normal", "roughness", "specular_albedo", "reflective")


def _fields(frame: Frame) -> dict:
    return {name: np.array(getattr(frame, name)) for name in FIELDS}


def _pixels(draw, frame: Frame, where=None):
    """A non-empty set of pixels (flat indices), within `where` (a mask) when given."""
    cand = np.flatnonzero(where.ravel() if where is not None else np.ones(frame.shape, bool).ravel())
    k = draw(st.integers(1, min(len(cand), 5)))
    return np.asarray(draw(st.lists(st.sampled_from(list(cand)), min_size=1, max_size=k, unique=True)))


def _set(a: np.ndarray, flat, value):
    a = a.reshape(-1, *a.shape[2:]).copy()
    a[flat] = value
    return a


@st.composite
def broken_arrays(draw):
    """(field name, Frame kwargs): one field of a valid Frame broken at a few pixels."""
    frame = draw(noise_frames(ANY_SIZE))
    H, W = frame.shape
    kw = _fields(frame)
    geo = np.isfinite(frame.depth)
    bad_float = st.sampled_from([np.nan, np.inf, -np.inf])
    choices = ["color", "depth", "roughness", "specular_albedo", "shape", "dtype", "ragged", "overflow"]
    if geo.any():
        choices += ["normal_zero", "normal_length", "normal_nonfinite"]
    if frame.reflective.any():
        choices += ["reflective_sky"]
    kind = draw(st.sampled_from(choices))
    if kind in ("color", "specular_albedo"):
        value = draw(st.one_of(bad_float, st.floats(-1e30, -1e-30)))
        kw[kind] = _set(kw[kind], _pixels(draw, frame), value).reshape(H, W, 3)
        field = kind
    elif kind == "depth":
        value = draw(st.one_of(st.sampled_from([np.nan, -np.inf, 0.0, -0.0]), st.floats(-1e30, -1e-30)))
        kw["depth"] = _set(kw["depth"], _pixels(draw, frame), value).reshape(H, W)
        field = "depth"
    elif kind == "roughness":
        value = draw(st.one_of(bad_float, st.floats(-1e30, -1e-6), st.floats(1.0 + 1e-6, 1e30)))
        kw["roughness"] = _set(kw["roughness"], _pixels(draw, frame), value).reshape(H, W)
        field = "roughness"
    elif kind == "normal_zero":
        kw["normal"] = _set(kw["normal"], _pixels(draw, frame, geo), 0.0).reshape(H, W, 3)
        field = "normal"
    elif kind == "normal_length":
        scale = draw(st.one_of(st.floats(1e-30, 0.99), st.floats(1.01, 1e30)))
        flat = _pixels(draw, frame, geo)
        n = kw["normal"].reshape(-1, 3).astype(np.float64)
        n[flat] *= scale
        kw["normal"] = n.reshape(H, W, 3)
        field = "normal"
    elif kind == "normal_nonfinite":
        # on any pixel, sky included: a normal must be finite everywhere
        kw["normal"] = _set(kw["normal"], _pixels(draw, frame), draw(bad_float)).reshape(H, W, 3)
        field = "normal"
    elif kind == "reflective_sky":
        flat = _pixels(draw, frame, frame.reflective)
        kw["depth"] = _set(kw["depth"], flat, np.inf).reshape(H, W)
        field = "reflective"
    elif kind == "shape":
        field = draw(st.sampled_from(FIELDS))
        a = kw[field]
        how = draw(st.sampled_from(["row", "col", "transpose", "channel", "flat"]))
        if how == "row":
            a = np.concatenate([a, a[:1]], axis=0)
        elif how == "col":
            a = np.concatenate([a, a[:, :1]], axis=1)
        elif how == "transpose":
            a = np.swapaxes(a, 0, 1)
            assume(a.shape != kw[field].shape)
        elif how == "channel":
            a = a[..., 0] if a.ndim == 3 else np.stack([a] * 3, axis=-1)
        else:
            a = a.ravel()
            assume(a.shape != kw[field].shape)
        kw[field] = a
    elif kind == "ragged":
        # nested lists with one element of another length
        field = draw(st.sampled_from(FIELDS))
        a = kw[field].tolist()
        i, j = draw(st.integers(0, H - 1)), draw(st.integers(0, W - 1))
        a[i][j] = [a[i][j], a[i][j]] if kw[field].ndim == 2 else a[i][j][:2]
        kw[field] = a
    elif kind == "overflow":
        # finite in float64, inf in float32 (depth would silently become sky)
        field = draw(st.sampled_from(FIELDS[:-1]))
        value = draw(st.sampled_from([1e39, -1e39, 1e300]))
        kw[field] = _set(kw[field].astype(np.float64), _pixels(draw, frame), value).reshape(kw[field].shape)
    else:  # dtype
        field = draw(st.sampled_from(FIELDS))
        a = kw[field]
        how = draw(st.sampled_from(["str", "complex", "object"] + (["int", "float"] if field == "reflective" else [])))
        kw[field] = {
            "str": a.astype(str),
            "complex": a.astype(np.complex64),
            "object": a.astype(object),
            "int": a.astype(np.int64),
            "float": a.astype(np.float32),
        }[how]
    return field, dict(kw, camera=frame.camera)


def _one_pixel(**changes):
    """A valid 1x1 Frame's arguments with some replaced."""
    kw = dict(
        camera=Camera(1, 1, 60.0, 0.1, 10.0),
        color=np.ones((1, 1, 3)),
        depth=np.ones((1, 1)),
        normal=np.array([[[0.0, 0.0, -1.0]]]),
        roughness=np.zeros((1, 1)),
        specular_albedo=np.ones((1, 1, 3)),
        reflective=np.ones((1, 1), bool),
    )
    return dict(kw, **changes)


@settings(max_examples=INVALID_EXAMPLES)
@given(broken_arrays())
# shrunk counterexamples (fixed in the Frame contract): a ragged nested list raised numpy's
# ValueError; a float64 depth of 1e39 became +inf (sky), so the error named 'reflective'
@example(("depth", _one_pixel(depth=[[1.0, [1.0, 1.0]]])))
@example(("depth", _one_pixel(depth=np.array([[1e39]]))))
@example(("color", _one_pixel(color=np.array([[[1e39, 0.0, 0.0]]]))))
def test_invalid_frames_raise_a_frame_error_naming_the_field(case):
    field, kw = case
    with pytest.raises(FrameError, match=rf"^{field}\b"):
        Frame(**kw)


@st.composite
def broken_cameras(draw):
    """(field, Camera kwargs) with one bad value."""
    kw = dict(
        width=draw(st.integers(1, 64)),
        height=draw(st.integers(1, 64)),
        fov_x=draw(st.floats(1.0, 170.0)),
        near=draw(log_uniform(1e-6, 1e3)),
    )
    kw["far"] = kw["near"] * 10.0
    field = draw(st.sampled_from(["width", "height", "fov_x", "near", "far", "world_to_view"]))
    junk = st.sampled_from([None, "60", "x", 1 + 2j, [1.0], b"1"])
    if field in ("width", "height"):
        value = draw(st.one_of(st.integers(-100, 0), st.sampled_from([True, 2.0, 2.5, np.float64(3.0)]), junk))
    elif field == "fov_x":
        value = draw(
            st.one_of(
                st.sampled_from([0.0, -0.0, 180.0, np.nan, np.inf, -np.inf]),
                st.floats(-1e30, 0.0),
                st.floats(180.0, 1e30),
                junk,
            )
        )
    elif field == "near":
        value = draw(
            st.one_of(st.sampled_from([0.0, np.nan, np.inf, kw["far"], 2 * kw["far"]]), st.floats(-1e30, 0.0), junk)
        )
    elif field == "far":
        value = draw(
            st.one_of(st.sampled_from([kw["near"], 0.5 * kw["near"], np.nan, np.inf, 0.0]), st.floats(-1e30, 0.0), junk)
        )
    else:
        m = np.eye(4)
        m[draw(st.integers(0, 3)), draw(st.integers(0, 3))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        value = draw(
            st.sampled_from([m, np.eye(3), np.eye(4)[:3], np.eye(4).ravel(), "abc", [[1.0, 0.0], [0.0]], None])
        )
    kw[field] = value
    return field, kw


_CAM = dict(width=1, height=1, fov_x=1.0, near=1.0, far=10.0)


@settings(max_examples=INVALID_EXAMPLES)
@given(broken_cameras())
# shrunk counterexamples (fixed in the Frame contract): math.isfinite / np.asarray raised
# TypeError / ValueError instead of a FrameError
@example(("near", dict(_CAM, near=None)))
@example(("fov_x", dict(_CAM, fov_x="60")))
@example(("world_to_view", dict(_CAM, world_to_view=[[1.0, 0.0], [0.0]])))
def test_invalid_cameras_raise_a_frame_error_naming_the_field(case):
    field, kw = case
    with pytest.raises(FrameError, match=rf"camera\.{field}\b|{field}="):
        Camera(**kw)
