"""Stochastic SSR (ssct.sssr): the estimator against an independent numpy
integration of the lobe, the 1/N rate over seeds, determinism, safety."""

import numpy as np
import pytest

from harness.frames import synthetic
from harness.suites.stability_cases import cases
from harness.suites.stability_checks import check_reflection
from ssct import METHODS, SSSRSettings
from ssct.sampling import strata

SSSR = METHODS["sssr"]


def _lobe_reference(scene, frame, pixels, alpha, n_samples=20000, seed=1):
    """Independent of ssct.sampling: GGX *normal* sampling (D(h) cos h, not VNDF),
    weight f cos / pdf = G1(v) G1(l) (v.h) / (v.n h.n), ratio estimator; the radiance
    of a sample is the colour buffer at the pixel of its exact hit, where that hit is
    on screen and visible. Returns (radiance (P, 3), fraction of weight visible (P,))."""
    rng = np.random.default_rng(seed)
    cam = frame.camera
    M = scene.view_to_world
    P = frame.view_positions()
    out, vis_frac = [], []
    H, W = frame.shape
    for i, j in pixels:
        p = P[i, j].astype(np.float64)
        n = frame.normal[i, j].astype(np.float64)
        wo = -p / np.linalg.norm(p)
        u1, u2 = rng.random(n_samples), rng.random(n_samples)
        # GGX NDF sampling: tan^2 theta_h = alpha^2 u1 / (1 - u1)
        tan2 = alpha * alpha * u1 / (1.0 - u1)
        cos_h = 1.0 / np.sqrt(1.0 + tan2)
        sin_h = np.sqrt(np.maximum(0.0, 1.0 - cos_h**2))
        phi = 2 * np.pi * u2
        a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
        t = np.cross(n, a)
        t /= np.linalg.norm(t)
        b = np.cross(n, t)
        h = (sin_h * np.cos(phi))[:, None] * t + (sin_h * np.sin(phi))[:, None] * b + cos_h[:, None] * n
        vh = h @ wo
        l = 2 * vh[:, None] * h - wo
        cl, cv = l @ n, wo @ n
        g1 = lambda c: 2 * c / (c + np.sqrt(alpha**2 * (1 - c**2) + c**2))
        ok = (cl > 0) & (vh > 0)
        w = np.where(ok, g1(cv) * g1(np.clip(cl, 1e-9, 1)) * vh / (cv * cos_h), 0.0)
        # exact hits, on screen and visible
        tt, idx = scene.cast(np.broadcast_to(p @ M[:3, :3].T + M[:3, 3], l.shape), l @ M[:3, :3].T)
        hit = ok & (idx >= 0)
        q = p + l * np.where(hit, tt, 0.0)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            px = cam.project(q)
        inside = hit & (q[:, 2] > cam.near) & (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
        L = np.zeros((n_samples, 3))
        xi = np.clip(np.floor(px[inside, 0]).astype(int), 0, W - 1)
        yi = np.clip(np.floor(px[inside, 1]).astype(int), 0, H - 1)
        L[inside] = frame.color[yi, xi]
        out.append((w[:, None] * L).sum(0) / w.sum())
        vis_frac.append(w[inside].sum() / w.sum())
    return np.array(out), np.array(vis_frac)


def test_strata_cover_the_rays_of_a_pixel():
    for n in (1, 2, 3, 4, 8, 12, 16, 256):
        nx, ny = strata(n)
        assert nx * ny == n and nx <= ny


def test_converges_to_the_lobe_weighted_colour():
    """Many rays, no resolve, on a glossy floor whose lobes land on the smooth
    (sin/cos) wall pattern: the result matches the numpy integration of the lobe.

    GGX's long tail puts a few % of every lobe off screen (above the frame), so no
    pixel's lobe lands on screen whole: both sides count what leaves the screen as 0
    (the oracle's convention), and the test takes the pixels that see most of their lobe.
    Not exact: the ratio estimator's O(1/N) bias (~1e-4 at 256 rays), the tracer
    finding the hit texel within ~1 px (where the pattern varies ~1 % per px), rays
    grazing the floor-wall crease, and the numpy reference's own noise (20000 samples):
    measured relMSE 5e-4 over the 48 pixels."""
    alpha = 0.08
    scene = synthetic.floor_and_wall(width=64, height=48, roughness=alpha)
    frame = scene.frame()
    refl = SSSR(frame, SSSRSettings(rays_per_pixel=256, resolve_radius=0.0, resolve_samples=0))
    rng = np.random.default_rng(0)
    ii, jj = np.nonzero(frame.reflective)
    pick = rng.choice(ii.size, 48, replace=False)
    pixels = list(zip(ii[pick], jj[pick]))
    ref, vis = _lobe_reference(scene, frame, pixels, alpha)
    most = vis > 0.5
    assert most.sum() >= 40
    got = np.array([refl.radiance[i, j] for i, j in pixels])[most]
    rel = ((got - ref[most]) ** 2 / (ref[most] ** 2 + 1e-4)).mean()
    assert rel < 1e-3, rel
    cov = np.array([refl.coverage[i, j] for i, j in pixels])[most]
    assert np.abs(cov - vis[most]).max() < 0.03


def test_mean_over_seeds_converges_at_one_over_n():
    """Seeds are independent: the variance of the mean of k seeds' outputs is the
    single-seed variance / k, and its error against a many-ray result falls with it."""
    frame = synthetic.floor_and_wall(width=40, height=30, roughness=0.15).frame()
    s = lambda seed, n=2: SSSRSettings(rays_per_pixel=n, seed=seed, resolve_radius=0.0, resolve_samples=0)
    runs = np.stack([SSSR(frame, s(seed)).radiance[frame.reflective] for seed in range(32)])
    conv = SSSR(frame, s(1000, 256)).radiance[frame.reflective]
    v1 = runs.var(axis=0, ddof=1).mean()
    means8 = runs.reshape(4, 8, *runs.shape[1:]).mean(axis=1)
    v8 = means8.var(axis=0, ddof=1).mean()
    assert 4.0 < v1 / v8 < 16.0, v1 / v8  # 8 in expectation (4 groups: wide spread)
    e1 = ((runs - conv) ** 2).mean()
    e8 = ((means8 - conv) ** 2).mean()
    assert e1 / e8 > 5.0, e1 / e8  # bias (ratio estimator, 2 rays) << noise


def test_same_seed_is_bit_identical_and_seeds_differ():
    frame = synthetic.looking_down(width=48, height=32, roughness=0.2).frame()
    a = SSSR(frame, SSSRSettings(seed=7))
    b = SSSR(frame, SSSRSettings(seed=7))
    c = SSSR(frame, SSSRSettings(seed=8))
    assert a.radiance.tobytes() == b.radiance.tobytes() and a.coverage.tobytes() == b.coverage.tobytes()
    assert a.radiance.tobytes() != c.radiance.tobytes()


def test_mirror_pixels_trace_one_exact_ray():
    scene = synthetic.floor_and_wall(width=64, height=48)
    frame = scene.frame()
    r = SSSR(frame, SSSRSettings(rays_per_pixel=16))
    assert r.diagnostics["rays"] == int(frame.reflective.sum())
    assert r.radiance.tobytes() == METHODS["sssr"](frame, SSSRSettings(rays_per_pixel=1)).radiance.tobytes()


def test_resolve_lowers_the_noise():
    frame = synthetic.floor_and_wall(width=40, height=30, roughness=0.15).frame()
    conv = SSSR(frame, SSSRSettings(rays_per_pixel=256, resolve_radius=0.0, resolve_samples=0)).radiance
    m = frame.reflective
    err = lambda st: ((SSSR(frame, st).radiance - conv)[m] ** 2).mean()
    assert err(SSSRSettings(rays_per_pixel=1, resolve_radius=3.0, resolve_samples=8)) < 0.5 * err(
        SSSRSettings(rays_per_pixel=1, resolve_radius=0.0, resolve_samples=0)
    )


@pytest.mark.parametrize("name", ["sssr", "sssr@paper"])
def test_stability_cases_are_finite_and_bounded(name):
    failed = []
    for case in cases(big=False):
        frame = case.build().frame
        first = METHODS[name](frame)
        checks = check_reflection(frame, first, METHODS[name](frame))
        failed += [(case.name, k, v) for k, v in checks.items() if not v["passed"]]
    assert not failed, failed


def test_settings_are_checked():
    for bad in (
        dict(rays_per_pixel=0),
        dict(resolve_radius=-1.0),
        dict(resolve_samples=-1),
        dict(roughness_threshold=0.0),
        dict(rays_per_pixel=2.5),
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SSSRSettings(**bad)
