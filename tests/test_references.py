"""References: the reflection integrator against Mitsuba's path tracer, the oracle, the
cache (keys, atomicity), the reference noise in meta, the built-in scenes and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.errors import HarnessError

W, H = 64, 36


pytestmark = pytest.mark.usefixtures("cpu_backend")


def floor_scene(
    floor_bsdf,
    *,
    wall_size=(8.0, 4.0),
    sun=False,
    point_light=False,
    area_light=True,
    objects=True,
    width=W,
    height=H,
    origin=(0.0, 2.2, -3.6),
    fov=60.0,
):
    """Glossy floor, a textured diffuse back wall, (optionally) a diffuse ball and box; area light
    above (optionally a sun or a point light instead)."""
    import mitsuba as mi

    from scenes import base as b

    objs = {
        "floor": b.rectangle([0, 0, 0], "+y", [8, 8], floor_bsdf),
        "wall": b.rectangle(
            [0, wall_size[1] / 2, 3.0],
            "-z",
            list(wall_size),
            b.diffuse(b.checker([0.8, 0.5, 0.3], [0.3, 0.5, 0.8], 6, 3)),
        ),
    }
    if objects:
        objs["ball"] = b.sphere([-0.9, 0.45, 0.8], 0.45, b.diffuse([0.8, 0.2, 0.2]))
        objs["crate"] = b.box([1.0, 0.35, 1.2], [0.7, 0.7, 0.7], b.diffuse([0.2, 0.7, 0.3]), rotate_y=20)
    if area_light:
        objs["lamp"] = b.area_light([0.0, 3.0, 0.5], "-y", [1.5, 1.0], [6.0, 6.0, 6.0])
    if sun:
        objs["sun"] = b.directional_light([0.3, -1.0, 0.6], [3.0, 3.0, 3.0])
    if point_light:
        objs["bulb"] = {"type": "point", "position": [0.0, 2.5, -1.0], "intensity": b.rgb(12.0)}
    sensor = b.perspective(width, height, origin=list(origin), target=[0.0, 0.6, 1.0], fov=fov)
    return mi.load_dict(b.scene_dict(width, height, sensor, objs))


def interior(mask: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood is all in mask (the film's box filter stays inside)."""
    m = mask.copy()
    m[0, :] = m[-1, :] = m[:, 0] = m[:, -1] = False
    out = m.copy()
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            out &= np.roll(np.roll(m, di, 0), dj, 1)
    return out


def path_image(scene, depth, spp, seed=7):
    import mitsuba as mi

    img = mi.render(scene, integrator=mi.load_dict({"type": "path", "max_depth": depth}), spp=spp, seed=seed)
    return np.array(img, dtype=np.float64)[..., :3]


@pytest.mark.slow
def test_reflection_matches_path_tracer_on_conductor_floor():
    """Conductor floor: all of its BSDF is the glossy lobe, so (same seed, exact differencing)
    path(3) - path(2) = lobe integral of the direct light at the secondary hit, and path(3) - path(1)
    adds the emitters seen through the lobe (no delta lights here)."""
    from harness.frames.gbuffer import trace_gbuffer
    from harness.frames.integrators import make_integrator, render_pixel_centres
    from scenes.base import glossy_conductor

    sc = floor_scene(glossy_conductor(0.08))
    g = trace_gbuffer(sc)
    floor = interior(g.shape == "floor")
    assert floor.sum() > 400
    p1, p2, p3 = path_image(sc, 1, 256), path_image(sc, 2, 256), path_image(sc, 3, 256)
    assert (p3 - p2).min() >= -1e-6  # same-seed differencing is exact
    no_em = render_pixel_centres(sc, make_integrator("reflection", include_emitters=False), 256, seed=3)
    with_em = render_pixel_centres(sc, make_integrator("reflection"), 256, seed=3)
    ref_direct = (p3 - p2)[floor].mean()
    ref_all = (p3 - p1)[floor].mean()
    assert ref_direct > 0.01 and ref_all > ref_direct
    assert abs(no_em[floor].mean() / ref_direct - 1) < 0.01
    assert abs(with_em[floor].mean() / ref_all - 1) < 0.01
    # the same holds per channel
    np.testing.assert_allclose(no_em[floor].mean(0), (p3 - p2)[floor].mean(0), rtol=0.015)


def _oracle_setup(scene, spp):
    from harness.frames.gbuffer import render_frame
    from harness.frames.integrators import make_integrator, render_pixel_centres

    frame = render_frame(scene, color_spp=64, albedo_spp=4)
    refl = render_pixel_centres(scene, make_integrator("reflection"), spp, seed=0)
    refl2 = render_pixel_centres(scene, make_integrator("reflection"), spp, seed=1)
    oracle = render_pixel_centres(scene, make_integrator("oracle", frame=frame), spp, seed=0)
    return frame, refl, refl2, oracle


def _on_screen_scene(width, height):
    """A conductor floor and, behind it, a wall wholly on screen whose texture fades to black at
    its border (so silhouettes cost nothing), lit by a point light that reflections cannot hit."""
    import mitsuba as mi

    from scenes import base as b

    ci, cj = np.meshgrid(np.arange(8), np.arange(14), indexing="ij")
    tex = np.where(((ci + cj) % 2)[..., None] == 1, [0.8, 0.5, 0.3], [0.3, 0.5, 0.8]).astype(np.float32)
    tex[0, :] = tex[-1, :] = tex[:, 0] = tex[:, -1] = 0.0  # bilinear ramps to 0 at the edges
    objs = {
        "floor": b.rectangle([0, 0, 0], "+y", [8, 8], b.glossy_conductor(0.05)),
        "wall": b.rectangle(
            [0, 0.8, 3.0], "-z", [4.0, 1.6], b.diffuse({"type": "bitmap", "bitmap": mi.Bitmap(tex), "raw": True})
        ),
        "bulb": {"type": "point", "position": [0.0, 2.5, -1.0], "intensity": b.rgb(12.0)},
    }
    sensor = b.perspective(width, height, origin=[0.0, 2.6, -4.5], target=[0.0, 0.6, 1.0], fov=60.0)
    return mi.load_dict(b.scene_dict(width, height, sensor, objs))


@pytest.mark.slow
def test_oracle_equals_reference_when_everything_is_on_screen():
    """Every reflected ray that hits anything hits a visible diffuse surface: the oracle must
    match the reference up to noise and pixel discretisation (nearest-pixel lookups of a
    box-filtered colour buffer: +0.5 % at this resolution, shrinking with resolution)."""
    sc = _on_screen_scene(96, 54)
    frame, refl, refl2, oracle = _oracle_setup(sc, 64)
    m = frame.reflective
    assert np.isinf(frame.depth).mean() > 0.2 and refl[m].mean() > 1e-3
    noise = np.abs(refl - refl2)[m].mean()
    diff = np.abs(oracle - refl)[m].mean()
    # same seed as the reference, so the difference is well below the seed-to-seed noise
    assert diff < 0.5 * noise, (diff, noise)
    assert abs(oracle[m].mean() / refl[m].mean() - 1) < 0.02


@pytest.mark.slow
def test_oracle_never_exceeds_reference_beyond_noise():
    """Diffuse secondary surfaces, some off screen, some hidden: the oracle only loses energy."""
    from scenes.base import glossy_plastic

    sc = floor_scene(glossy_plastic(0.1, [0.2, 0.2, 0.2]), sun=True)
    frame, refl, refl2, oracle = _oracle_setup(sc, 64)
    m = frame.reflective
    lost = refl[m].mean() - oracle[m].mean()
    assert lost > 0.05 * refl[m].mean()  # the scene has off-screen content, so some is lost
    # per pixel: oracle - reference within a few times the local seed-to-seed noise
    sigma = np.abs(refl - refl2)
    k = np.ones(3) / 3
    for axis in (0, 1):
        sigma = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), axis, sigma)
    excess = (oracle - refl) - 4 * sigma - 1e-3 * refl[m].max()
    bad = (excess > 0).any(-1) & m
    assert bad.sum() <= 0.01 * m.sum(), f"{bad.sum()} of {m.sum()} pixels exceed the reference"


# ---------------------------------------------------------------------------------------------
# cache, meta, atomicity


@pytest.fixture(scope="module")
def tiny_refs(tmp_path_factory):
    from harness.frames.cache import get_references
    from scenes import get_scene

    cache = tmp_path_factory.mktemp("cache")
    scene = get_scene("cornell")
    frame, refs = get_references(scene, 48, 27, 0.1, spp=8, seed=0, cache_dir=cache, progress=False)
    return cache, scene, frame, refs


@pytest.mark.slow
def test_references_meta_and_cache_hit(tiny_refs):
    from harness.frames.cache import get_references, load_entry

    cache, scene, frame, refs = tiny_refs
    m = refs.meta
    assert m["cache_hit"] is False
    n = m["noise"]
    assert n["reflective_pixels"] == int(frame.reflective.sum()) > 0
    assert n["relmse"] > 0 and np.isfinite(n["relmse"]) and n["mean_abs_diff"] > 0 and n["eps"] == 0.01
    assert m["spp"] == 8 and m["seed2"] == 1 and m["roughness"] == 0.1
    assert m["scene"]["content_hash"] == scene.content_hash(48, 27, 0.1)
    assert set(m["render_seconds"]) >= {
        "gbuffer",
        "color",
        "specular_albedo",
        "reflection",
        "reflection_seed2",
        "oracle",
        "full",
    }
    assert {"mitsuba", "drjit", "numpy", "llvm", "variant", "python"} <= set(m["versions"])
    on_disk = json.loads((cache / m["cache_path"].split("/")[-1] / "meta.json").read_text())
    assert on_disk["noise"] == n
    for a in (refs.reflection, refs.reflection_seed2, refs.specular_albedo, refs.oracle, refs.full):
        assert a.shape == (27, 48, 3) and a.dtype == np.float32 and np.isfinite(a).all()
    assert not np.array_equal(refs.reflection, refs.reflection_seed2)
    # a second call reads the entry back, bit for bit
    frame2, refs2 = get_references(scene, 48, 27, 0.1, spp=8, seed=0, cache_dir=cache, progress=False)
    assert refs2.meta["cache_hit"] is True
    for k in ("reflection", "reflection_seed2", "oracle", "full", "specular_albedo"):
        np.testing.assert_array_equal(getattr(refs2, k), getattr(refs, k))
    for k in ("color", "depth", "normal", "roughness", "reflective"):
        np.testing.assert_array_equal(getattr(frame2, k), getattr(frame, k))
    assert np.allclose(frame2.camera.world_to_view, frame.camera.world_to_view)
    load_entry(m["cache_path"])


def test_keys_change_with_roughness_scene_and_settings():
    from harness.frames.cache import cache_key, entry_path
    from scenes import base, get_scene

    s = get_scene("cornell")
    k = cache_key(s, 48, 27, 0.1, 8, 0)
    assert k == cache_key(s, 48, 27, 0.1, 8, 0)
    assert k == cache_key(s, 48, 27, None, 8, 0)  # None = the default 0.1
    others = {
        cache_key(s, 48, 27, 0.2, 8, 0),
        cache_key(s, 49, 27, 0.1, 8, 0),
        cache_key(s, 48, 27, 0.1, 16, 0),
        cache_key(s, 48, 27, 0.1, 8, 1),
    }
    assert k not in others and len(others) == 4

    # a changed scene (same name, one light value different) gets a new content hash and key
    def build(w, h, r):
        d = s.mitsuba_dict(w, h, r)
        d["light"]["emitter"]["radiance"]["value"] = [1.0, 1.0, 1.0]
        return d

    changed = base.Scene("cornell", s.description, build)
    assert changed.content_hash(48, 27, 0.1) != s.content_hash(48, 27, 0.1)
    assert cache_key(changed, 48, 27, 0.1, 8, 0) != k
    assert entry_path(changed, 48, 27, 0.1, 8, 0) != entry_path(s, 48, 27, 0.1, 8, 0)


@pytest.mark.slow
def test_failed_render_leaves_nothing_and_keeps_existing_entry(tiny_refs, monkeypatch):
    import harness.frames.cache as R
    from harness.frames import render

    cache, scene, frame, refs = tiny_refs

    def boom(*a, **k):
        raise RuntimeError("simulated failure in the last render")

    monkeypatch.setattr(render, "render_full", boom)
    before = sorted(p.name for p in cache.iterdir())
    # a new entry (other seed): nothing may appear
    with pytest.raises(RuntimeError, match="simulated"):
        R.get_references(scene, 48, 27, 0.1, spp=8, seed=5, cache_dir=cache, progress=False)
    assert sorted(p.name for p in cache.iterdir()) == before
    # forcing over an existing entry: the old entry survives untouched
    old = (cache / before[0] / "reflection.exr").read_bytes()
    with pytest.raises(RuntimeError, match="simulated"):
        R.get_references(scene, 48, 27, 0.1, spp=8, seed=0, cache_dir=cache, force=True, progress=False)
    assert sorted(p.name for p in cache.iterdir()) == before
    assert (cache / before[0] / "reflection.exr").read_bytes() == old
    # a failure while writing (after rendering) leaves no temporary directory either
    monkeypatch.undo()
    from harness.frames import entry

    monkeypatch.setattr(entry, "png_bytes", boom)
    with pytest.raises(RuntimeError, match="simulated"):
        R.get_references(scene, 48, 27, 0.1, spp=8, seed=0, cache_dir=cache, force=True, progress=False)
    assert sorted(p.name for p in cache.iterdir()) == before
    assert (cache / before[0] / "reflection.exr").read_bytes() == old


def test_stale_temporary_directories_are_swept_by_age_only(tmp_path):
    import os
    import time

    import harness.frames.cache as R

    old, fresh = tmp_path / ".tmp-1-aaaa-x", tmp_path / ".tmp-999999-bbbb-y"
    old.mkdir()
    fresh.mkdir()
    (tmp_path / "entry").mkdir()
    t = time.time() - R.STALE_TMP_SECONDS - 60
    os.utime(old, (t, t))
    R._clean_stale_tmp(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".tmp-999999-bbbb-y", "entry"]


# ---------------------------------------------------------------------------------------------
# scenes


def test_scene_registry():
    from scenes import SCENES, get_scene

    assert list(SCENES) == ["cylinder", "window", "atrium", "cornell", "materials", "courtyard"]
    with pytest.raises(HarnessError, match="known scenes: cylinder, window, atrium, cornell, materials, courtyard"):
        get_scene("sponza")
    for s in SCENES.values():
        if s.name == "materials":  # its own materials (tests/test_materials.py)
            assert s.default_roughness is None and s.description
            continue
        assert s.default_roughness == 0.1 and s.description
        h = s.content_hash(32, 18, 0.1)
        assert h == s.content_hash(32, 18, None) and h != s.content_hash(32, 18, 0.2)
        assert h != s.content_hash(33, 18, 0.1)


@pytest.mark.parametrize("name", ["cylinder", "window", "atrium", "cornell"])
def test_builtin_scene_gbuffer(name):
    from harness.frames.gbuffer import trace_gbuffer
    from scenes import get_scene

    for r, rough_kind in ((0.1, 0.1), (0.0, 0.0)):
        sc = get_scene(name).load(48, 27, r)
        g = trace_gbuffer(sc)
        assert g.reflective.mean() > 0.15
        np.testing.assert_allclose(g.roughness[g.reflective], rough_kind, atol=1e-6)
        assert sc.environment() is None
    if name == "window":
        # the steep view: most floor mirror directions point towards the camera (view z < 0)

        v = g.camera.pixel_view_dirs()
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
        n = g.normal.astype(np.float64)
        r = v - 2 * (v * n).sum(-1, keepdims=True) * n
        floor = g.shape == "floor"
        assert (r[..., 2][floor] < 0).mean() > 0.6
        assert (g.shape == "street").any() or any(str(s).startswith("house") for s in np.unique(g.shape))


# ---------------------------------------------------------------------------------------------
# CLI


@pytest.mark.slow
def test_cli_references_end_to_end(tmp_path, capsys):
    from harness.cli.main import main

    cache = tmp_path / "c"
    argv = [
        "references",
        "--scenes",
        "cylinder",
        "--resolution",
        "40x24",
        "--spp",
        "4",
        "--roughness",
        "0.1,0.3",
        "--cache-dir",
        str(cache),
        "--no-progress",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("rendered in") == 2 and "noise" in out and "relMSE" in out
    entries = sorted(p for p in cache.iterdir())
    assert len(entries) == 2 and all((p / "meta.json").exists() for p in entries)
    assert main(argv) == 0
    assert capsys.readouterr().out.count("cached") == 2
    # bad input: HarnessError -> exit status 2, nothing rendered
    assert main(["references", "--scenes", "nope", "--cache-dir", str(tmp_path / "d")]) == 2
    assert "unknown scene" in capsys.readouterr().err
    assert main(["references", "--scenes", "cornell", "--resolution", "0x5", "--cache-dir", str(tmp_path / "d")]) == 2
    assert not (tmp_path / "d").exists()


def test_backend_versions():
    from harness.frames.backend import init_backend, versions

    assert init_backend("cpu") == "llvm_ad_rgb"
    assert init_backend("cpu") == "llvm_ad_rgb"  # idempotent
    v = versions()
    assert v["variant"] == "llvm_ad_rgb" and v["backend"] == "llvm" and v["llvm"].split(".")[0] >= "16"
    with pytest.raises(HarnessError):
        init_backend("metal")
    import drjit as dr

    if not dr.has_backend(dr.JitBackend.CUDA):
        with pytest.raises(HarnessError, match="CUDA"):
            init_backend("cuda")
        assert init_backend("auto") == "llvm_ad_rgb"


def test_reference_noise_is_the_metrics_relmse():
    """frames.noise.reference_noise (in meta.json) is metrics.relmse of the second seed against
    the first, with the same eps."""
    from harness.frames.noise import reference_noise
    from harness.scoring import metrics

    rng = np.random.default_rng(3)
    a = (rng.random((9, 11, 3)) * 4).astype(np.float32)
    b = (a + rng.normal(0, 0.1, a.shape)).clip(0).astype(np.float32)
    mask = rng.random((9, 11)) > 0.3
    n = reference_noise(a, b, mask)
    assert n["relmse"] == metrics.relmse(b, a, mask) and n["eps"] == metrics.RELMSE_EPS
    assert reference_noise(a, b, np.zeros((9, 11), bool))["relmse"] == 0.0
