"""The ratio-estimator oracle: the visible lobe weight beside the oracle, the ratio against the
whole lobe weight, the cache entry that holds it, and the oracles as diagnostics in results.json."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from report_fakes import fake_method

from harness.frames import render
from harness.frames.cases import CaseSpec
from harness.io.exr import decode_exr, exr_bytes, rgb
from harness.scoring import compare as C

W, H, R, SPP = 48, 27, 0.1, 8


@pytest.fixture(scope="module")
def entry(tmp_path_factory):
    """A real cornell entry at 48x27, roughness 0.1, 8 spp in a private cache."""
    from harness.frames.cache import get_references
    from scenes import get_scene

    cache = tmp_path_factory.mktemp("cache")
    scene = get_scene("cornell")
    frame, refs = get_references(scene, W, H, R, spp=SPP, seed=0, cache_dir=cache, progress=False)
    return cache, scene, frame, refs


def _channels(path):
    ch = decode_exr(path.read_bytes())
    return np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)


@pytest.mark.slow
def test_ratio_oracle_on_a_constant_screen_is_colour_times_albedo():
    """A colour buffer of one colour c: whatever part of the lobe reaches the screen reads c, so the
    ratio oracle is c x the lobe weight wherever any lobe sample reaches the screen, 0 elsewhere,
    while the masked oracle is c x the visible weight only."""
    from harness.frames.backend import ensure_backend
    from harness.frames.gbuffer import render_frame
    from harness.frames.integrators import make_integrator, render_pixel_centres
    from scenes import get_scene
    from ssct.frame import Frame

    ensure_backend()
    sc = get_scene("cornell").load(W, H, R)
    f0 = render_frame(sc, color_spp=4, albedo_spp=4)
    c = np.array([0.3, 0.6, 0.9], np.float32)
    frame = Frame(
        f0.camera,
        np.broadcast_to(c, f0.color.shape).copy(),
        f0.depth,
        f0.normal,
        f0.roughness,
        f0.specular_albedo,
        f0.reflective,
    )
    spp = 32
    white = render_pixel_centres(sc, make_integrator("white"), spp, seed=3)
    oracle = render_pixel_centres(sc, make_integrator("oracle", frame=frame), spp, seed=3)
    visible = render_pixel_centres(sc, make_integrator("visible", frame=frame), spp, seed=3)
    ratio = render.ratio_oracle(oracle, visible, white)
    m = frame.reflective
    seen = m[..., None] & (visible > 0)
    unseen = m[..., None] & (visible == 0)
    assert seen.any()
    # the renormalisation matters here: part of some lobes leaves the screen or hides
    assert (visible[seen] < 0.99 * white[seen]).any()
    np.testing.assert_allclose(ratio[seen], (c * white)[seen], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(oracle[seen], (c * visible)[seen], rtol=1e-5, atol=1e-7)
    assert (ratio[unseen] == 0).all() and (oracle[unseen] == 0).all()
    # the same samples: a visible sample is one of white's, with the same weight
    assert (visible <= white).all()


@pytest.mark.slow
def test_cached_ratio_oracle_is_the_numpy_ratio_of_the_entrys_images(entry):
    _, _, frame, refs = entry
    path = Path(refs.meta["cache_path"])
    o, v, a = (_channels(path / f"{k}.exr").astype(np.float64) for k in ("oracle", "visible_weight", "specular_albedo"))
    want = np.zeros_like(o)
    np.divide(o * a, v, out=want, where=v > 0)
    got = refs.ratio_oracle
    assert got.shape == (H, W, 3) and got.dtype == np.float32 and np.isfinite(got).all()
    np.testing.assert_allclose(got, want.astype(np.float32), rtol=1e-6, atol=0)
    m = frame.reflective
    # the visible weight is part of the lobe weight, pixel by pixel (the same seeded samples)
    assert (v <= a).all() and (v[~m] == 0).all()
    # the oracle loses what leaves the screen, the ratio oracle renormalises it back
    assert (o <= v * frame.color.max() * (1 + 1e-5)).all()
    assert got[m].mean() > refs.oracle[m].mean()
    # read back from the cache, bit for bit
    from harness.frames.cache import load_entry

    _, again = load_entry(path)
    np.testing.assert_array_equal(again.visible_weight, refs.visible_weight)
    np.testing.assert_array_equal(again.ratio_oracle, got)


def _rewrite(path, meta, **files):
    """Write ``files`` (name -> bytes) into the entry and its meta.json with valid checksums."""
    for name, data in files.items():
        (path / name).write_bytes(data)
        meta["files"][name] = hashlib.sha256(data).hexdigest()
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    meta["meta_sha256"] = hashlib.sha256(
        json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    ).hexdigest()
    (path / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True))


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["old_format", "nan", "shape", "missing"])
def test_stale_or_broken_entries_are_never_misread_and_render_again(entry, tmp_path, damage):
    import shutil

    from harness.frames.cache import CorruptEntry, get_references, load_entry

    cache0, scene, _, refs = entry
    cache = tmp_path / "cache"
    shutil.copytree(cache0, cache)
    path = cache / refs.meta["cache_path"].split("/")[-1]
    meta = json.loads((path / "meta.json").read_text())
    if damage == "old_format":  # an entry of before the visible weight: references-2, no file
        (path / "visible_weight.exr").unlink()
        del meta["files"]["visible_weight.exr"]
        meta["references_version"] = "references-2"
        _rewrite(path, meta)
    elif damage == "nan":
        bad = refs.visible_weight.copy()
        bad[3, 4, 1] = np.nan
        _rewrite(path, meta, **{"visible_weight.exr": exr_bytes(rgb(bad))})
    elif damage == "shape":
        _rewrite(path, meta, **{"visible_weight.exr": exr_bytes(rgb(refs.visible_weight[:-1]))})
    else:
        (path / "visible_weight.exr").unlink()
    with pytest.raises(CorruptEntry, match="references-2|visible_weight|corrupt"):
        load_entry(path)
    frame2, refs2 = get_references(scene, W, H, R, spp=SPP, seed=0, cache_dir=cache, progress=False)
    assert refs2.meta["cache_hit"] is False
    np.testing.assert_array_equal(refs2.visible_weight, refs.visible_weight)
    load_entry(path)  # the new entry replaced the broken one and verifies


def test_the_visible_weight_changed_the_cache_key(monkeypatch):
    """Entries rendered before the visible weight live under another key (never read as new)."""
    from harness.frames import cache, integrators
    from scenes import get_scene

    sc = get_scene("cornell")
    new = cache.cache_key(sc, W, H, R, SPP, 0)
    monkeypatch.setattr(integrators, "INTEGRATOR_VERSION", "ssr_reflection-2")
    monkeypatch.setattr(cache, "REFERENCES_VERSION", "references-2")
    assert cache.cache_key(sc, W, H, R, SPP, 0) != new
    assert "visible_weight.exr" in cache.ENTRY_FILES and "visible" in integrators.MODES


@pytest.mark.slow
def test_the_oracles_are_diagnostics_not_targets(entry):
    """results.json scores the oracles against the reference, per case, and no result carries a
    limit, an own error or a rank against anything but the reference."""
    from ssct import METHODS

    _, _, frame, refs = entry
    spec = CaseSpec("cornell", R, (W, H), lambda: (frame, refs))
    methods = {"ssct@paper": METHODS["ssct@paper"], "sssr@paper": METHODS["sssr@paper"], "fake": fake_method("fake")}
    doc = C.compare([spec], methods, sweep=True, runs=1, progress=False).data
    (ro,) = doc["ratio_oracle"]
    (o,) = doc["oracle"]
    assert ro["scene"] == "cornell" and ro["resolution"] == [W, H] and ro["roughness"] == R
    assert set(o["classes"]) == {"on_screen", "partial", "off_screen"} and o["interval"]["flip_hdr"]
    for key in ("results", "sweep"):
        assert {e["method"] for e in doc[key]} == set(methods)
        for e in doc[key]:
            assert not {
                "limit",
                "own",
                "below_limit",
                "metrics_vs_oracle",
                "metrics_vs_ratio_oracle",
                "rank_own",
            } & set(e)
    assert {e["rank"] for e in doc["results"]} <= {1, 2, 3}
    json.loads(C.Comparison(doc, []).json_text())  # strict JSON
