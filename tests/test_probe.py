"""The fallback (ssct/probe.py): the Environment contract, the lat-long reads, the GGX
pre-filtering against a brute-force numpy integral, and the pass on frames where the screen holds
nothing of the lobe (the map is then the whole answer)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness.frames import synthetic
from scenes.courtyard import sky
from ssct import probe
from ssct.frame import Environment, FrameError
from ssct.methods import METHODS

pytestmark = pytest.mark.usefixtures("llvm_kernels")

DEFAULTS = ("sslr", "hzct", "ssct", "sssr")


def _unit(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _sky_env():
    return Environment(sky(33, 64))


# ---------------------------------------------------------------------------------------------
# the contract


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"radiance": np.ones((1, 8, 3))}, r"shape \(1, 8, 3\)"),
        ({"radiance": np.ones((4, 8))}, r"shape \(4, 8\)"),
        ({"radiance": np.full((4, 8, 3), np.nan)}, "32 of 32 texels are NaN or Inf"),
        ({"radiance": -np.ones((4, 8, 3))}, "32 of 32 texels are negative"),
        ({"radiance": np.ones((4, 8, 3)), "source": "sun"}, "source must be one of"),
        ({"radiance": np.ones((4, 8, 3)), "source": "probe"}, "position is given exactly for a 'probe'"),
        ({"radiance": np.ones((4, 8, 3)), "position": (0, 1, 0)}, "position is given exactly for a 'probe'"),
        ({"radiance": np.ones((4, 8, 3)), "source": "probe", "position": (0, np.inf, 0)}, "finite 3-vector"),
    ],
)
def test_a_bad_environment_names_what_is_wrong(kwargs, match):
    with pytest.raises(FrameError, match=match):
        Environment(**kwargs)


def test_a_frame_takes_a_distant_map_as_environment_and_a_probe_as_probe():
    f = synthetic.looking_down(16, 12).frame()
    env, pr = _sky_env(), Environment(np.ones((3, 4, 3)), "probe", (0.0, 1.0, 0.0))
    assert f.replace(environment=env, probe=pr).environment is env
    with pytest.raises(FrameError, match="environment must be None or an Environment of source envmap or constant"):
        f.replace(environment=pr)
    with pytest.raises(FrameError, match="probe must be None or an Environment of source probe"):
        f.replace(probe=env)


# ---------------------------------------------------------------------------------------------
# reads and pre-filtering


def test_the_nodes_read_back_exactly_and_the_kernel_reads_as_numpy_does():
    import drjit as dr

    from ssct import backend

    env = _sky_env()
    h, w = env.shape
    nodes = Environment.node_directions(h, w)
    np.testing.assert_allclose(probe.lookup_numpy(env.radiance, nodes), env.radiance, rtol=0, atol=2e-6)
    d = _unit(4000)
    T = backend.types()
    pre = probe.prefilter(env)
    got = probe._fetch(
        pre.tex, pre.info, dr.zeros(T.UInt32, len(d)), [T.Float(d[:, k].astype(np.float32)) for k in range(3)]
    )
    got = np.stack([got[c].numpy() for c in range(3)], axis=-1)
    np.testing.assert_allclose(got, probe.lookup_numpy(env.radiance, d), rtol=2e-4, atol=2e-5)


def test_a_constant_map_stays_constant_at_every_roughness():
    pre = probe.prefilter(Environment(np.full((9, 16, 3), [0.5, 1.0, 2.0], np.float32)))
    for alpha, level in zip(probe.ALPHAS, pre.levels):
        np.testing.assert_allclose(level, np.broadcast_to([0.5, 1.0, 2.0], level.shape), rtol=1e-4, err_msg=alpha)


def _brute_ggx(env, r, alpha):
    """The split-sum lobe average at mirror direction r (n = v = r), over the map's nodes:
    sum L(l) D(h) dw / sum D(h) dw over l with r . l > 0, h = (r + l) / |r + l|."""
    h, w = env.shape
    d = Environment.node_directions(h, w).reshape(-1, 3)
    theta = np.pi * np.arange(h) / (h - 1)
    dw = np.repeat(np.maximum(np.sin(theta), 1e-3), w)
    hv = d + r
    hv /= np.linalg.norm(hv, axis=1, keepdims=True)
    c = hv @ r
    a2 = alpha * alpha
    D = a2 / (np.pi * (c * c * (a2 - 1) + 1) ** 2)
    wgt = np.where(d @ r > 0, D * dw, 0.0)
    return (env.radiance.reshape(-1, 3) * wgt[:, None]).sum(0) / wgt.sum()


@pytest.mark.parametrize("alpha", [0.05, 0.2, 0.5, 1.0])
def test_a_prefiltered_level_is_the_ggx_lobe_average(alpha):
    """Within 2.5 % of the brute-force integral over a map twice as fine, at directions across
    the sky, the horizon's haze and the ground."""
    pre = probe.prefilter(Environment(sky(129, 256)))
    fine = Environment(sky(257, 512))
    level = pre.levels[probe.ALPHAS.index(alpha)]
    for r in _unit(12, seed=4):
        want = _brute_ggx(fine, r, alpha)
        got = probe.lookup_numpy(level, r[None])[0]
        np.testing.assert_allclose(got, want, rtol=0.025, err_msg=f"r = {r}")


# ---------------------------------------------------------------------------------------------
# the pass


def _open_mirror(width=48, height=32):
    """A mirror floor under an open sky, the camera looking a little down: every floor pixel's
    mirror ray leaves the scene, and nothing on screen is above the floor."""
    cam = synthetic.Camera(width, height, 70.0, 0.1, 100.0, synthetic.look_at((0, 1.5, 0), (0, 0.9, 4)))
    floor = synthetic.Rect((0, 0, 0), synthetic.X, synthetic.Z, color=(0.2, 0.2, 0.2), reflective=True)
    scene = synthetic.AnalyticScene(cam, (floor,))
    return scene, scene.frame().replace(environment=_sky_env())


def _mirror_directions(scene, frame):
    """(H*W, 3) world mirror directions of the pixels (the view ray's on sky pixels)."""
    v = frame.camera.pixel_view_dirs().reshape(-1, 3)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    n = frame.normal.reshape(-1, 3).astype(np.float64)
    r = (v - 2 * (v * n).sum(1, keepdims=True) * n) @ scene.view_to_world[:3, :3].T
    return r / np.linalg.norm(r, axis=1, keepdims=True)


@pytest.mark.parametrize("name", DEFAULTS)
def test_with_nothing_on_screen_the_environment_is_the_whole_answer(name):
    scene, frame = _open_mirror()
    out = METHODS[name](frame)
    m = frame.reflective
    assert m.sum() > 500 and out.coverage[m].max() < 1e-6
    want = probe.lookup_numpy(frame.environment.radiance, _mirror_directions(scene, frame)).reshape(frame.shape + (3,))
    err = ((out.radiance[m] - want[m]) ** 2).mean() / (want[m] ** 2).mean()
    assert err < 1e-4, err
    assert out.diagnostics["fallback"] == "envmap"
    assert out.timings_ms[probe.PROBE_PASS] >= 0 and probe.PROBE_PASS in out.diagnostics["passes"]
    lanes = int(m.sum())
    assert out.diagnostics["work_passes"][probe.PROBE_PASS] == {
        "fetches_other": 9 * lanes,
        "fetches_normal": lanes,
        "fetches": 10 * lanes,
    }


def test_none_and_auto_without_a_map_change_nothing_and_environment_without_one_is_an_error():
    frame = synthetic.looking_down(32, 24, roughness=0.1).frame()
    m = METHODS["ssct"]
    a = m(frame)
    b = m(frame, dataclasses.replace(m.default_settings(), fallback="none"))
    assert np.array_equal(a.radiance, b.radiance) and probe.PROBE_PASS not in a.timings_ms
    for fallback, what in (("environment", "an envmap or constant emitter"), ("probe", "a rendered probe")):
        with pytest.raises(FrameError, match=f"fallback='{fallback}' needs a frame with {what}"):
            m(frame, dataclasses.replace(m.default_settings(), fallback=fallback))


def test_the_fallback_fills_exactly_what_the_screen_left():
    """On a frame with on-screen hits: L = L_ssr + (1 - c) P, P read only where c < 1."""
    frame = synthetic.looking_down(48, 36, roughness=0.1).frame()
    env_frame = frame.replace(environment=_sky_env())
    m = METHODS["hzct"]
    bare = m(frame)
    full = m(env_frame)
    share, p = full.diagnostics["probe_share"], full.diagnostics["probe"]
    refl = frame.reflective
    np.testing.assert_array_equal(full.coverage, bare.coverage)
    np.testing.assert_allclose(full.radiance, bare.radiance + share[..., None] * p, rtol=1e-6, atol=1e-7)
    assert (p[refl & (bare.coverage >= 1)] == 0).all() and (p[refl & (bare.coverage < 0.5)] > 0).all()


def test_a_sweep_point_that_changes_nothing_here_is_left_out():
    from harness.scoring.rounds import plan_points

    spec = type("Spec", (), {"scene": "s", "roughness": 0.1})()
    frame = synthetic.looking_down(16, 12, roughness=0.1).frame()
    for name in ("ssct", "hzct@paper"):
        method = METHODS[name]
        fallbacks = lambda plan: [s.fallback for s in plan.swept]
        bare = plan_points(name, method, spec, "here", True, True, frame)
        lit = plan_points(name, method, spec, "here", True, True, frame.replace(environment=_sky_env()))
        assert "none" not in fallbacks(bare) and "none" in fallbacks(lit)


def test_a_probe_is_read_where_a_method_asks_for_it():
    scene, frame = _open_mirror(24, 16)
    pr = Environment(frame.environment.radiance * 0.5, "probe", (0.0, 1.5, 0.0))
    both = frame.replace(probe=pr)
    m = METHODS["hzct"]
    env = m(both)
    probed = m(both, dataclasses.replace(m.default_settings(), fallback="probe"))
    refl = frame.reflective
    np.testing.assert_allclose(probed.radiance[refl], 0.5 * env.radiance[refl], rtol=1e-5, atol=1e-7)
    assert probed.diagnostics["fallback"] == "probe"
