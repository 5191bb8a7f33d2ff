"""The reflection probe Mitsuba renders for ``fallback='probe'`` (harness/frames/probe_cache.py):
what it holds against the scene it sees, its cache entry, and the command line that asks for it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.errors import HarnessError

pytestmark = pytest.mark.usefixtures("cpu_backend")


def _constant_room():
    """A constant sky (0.5, 0.6, 0.7) and nothing else: every direction of a probe sees it."""
    from scenes.base import Scene, perspective, scene_dict

    def build(w, h, r):
        objs = {"sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.5, 0.6, 0.7]}}}
        return scene_dict(w, h, perspective(w, h, [0, 1, -2], [0, 1, 0]), objs)

    return Scene("constant_sky", "a constant sky", build)


def test_a_probe_of_a_constant_sky_is_that_constant_and_is_read_back_from_its_entry(tmp_path):
    from harness.frames.probe_cache import get_probe

    sc = _constant_room()
    env = get_probe(sc, 16, 9, 0.1, (0.0, 1.0, 0.0), cache_dir=tmp_path)
    assert env.source == "probe" and tuple(env.position) == (0.0, 1.0, 0.0)
    np.testing.assert_allclose(env.radiance, np.broadcast_to([0.5, 0.6, 0.7], env.radiance.shape), rtol=1e-5)
    (entry,) = (tmp_path / "probes").iterdir()
    again = get_probe(sc, 16, 9, 0.1, (0.0, 1.0, 0.0), cache_dir=tmp_path)
    assert np.array_equal(again.radiance, env.radiance)
    # a damaged entry is rendered again and replaced
    meta = json.loads((entry / "meta.json").read_text())
    (entry / "probe.exr").write_bytes(b"not an exr")
    fresh = get_probe(sc, 16, 9, 0.1, (0.0, 1.0, 0.0), cache_dir=tmp_path)
    assert np.array_equal(fresh.radiance, env.radiance)
    assert json.loads((entry / "meta.json").read_text())["files"] == meta["files"]


def test_the_camera_probe_sits_at_the_camera(tmp_path):
    from harness.frames.probe_cache import camera_position, get_probe

    sc = _constant_room()
    np.testing.assert_allclose(camera_position(sc, 16, 9, 0.1), (0.0, 1.0, -2.0), atol=1e-6)
    env = get_probe(sc, 16, 9, 0.1, "camera", cache_dir=tmp_path)
    np.testing.assert_allclose(env.position, (0.0, 1.0, -2.0), atol=1e-6)


def test_a_probe_sees_the_geometry_around_it():
    """From the centre of a closed diffuse box lit by nothing but a constant sky outside, every
    direction sees the box's dark walls, far below the sky's radiance."""
    import mitsuba as mi

    from harness.frames.environment import render_probe

    sc = mi.load_dict(
        {
            "type": "scene",
            "box": {"type": "cube", "bsdf": {"type": "diffuse"}},
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}},
        }
    )
    env = render_probe(sc, (0.0, 0.0, 0.0), spp=4, shape=(9, 16))
    assert env.radiance.max() < 1e-6


@pytest.mark.parametrize(
    "text,want",
    [("camera", "camera"), ("1, 2.5,-3", (1.0, 2.5, -3.0)), (None, None)],
)
def test_probe_positions_parse(text, want):
    from harness.cli.parse import parse_probe

    assert parse_probe(text) == want


@pytest.mark.parametrize("text", ["1,2", "1,2,3,4", "a,b,c", "1,inf,2", ""])
def test_a_bad_probe_position_is_one_clear_error(text):
    from harness.cli.parse import parse_probe

    with pytest.raises(HarnessError, match="expected a world position x,y,z"):
        parse_probe(text)


def test_compare_rejects_a_bad_probe_before_anything_renders(cli, tmp_path):
    cache = tmp_path / "cache"
    r = cli(["compare", "--scenes", "cylinder", "--probe", "1,2", "--out", tmp_path / "out", "--cache-dir", cache])
    assert r.rc == 2 and "--probe '1,2'" in r.err and not (tmp_path / "out").exists() and not cache.exists()


@pytest.mark.parametrize(
    "method,why",
    [
        ("ssct[fallback=environment]", "has no envmap or constant emitter"),
        ("hzct[fallback=probe]", "has no probe"),
    ],
)
def test_a_fallback_a_case_cannot_give_is_refused_before_anything_renders(cli, tmp_path, method, why):
    cache = tmp_path / "cache"
    r = cli(["compare", "--scenes", "cylinder", "--methods", method, "--out", tmp_path / "out", "--cache-dir", cache])
    assert r.rc == 2 and why in r.err and "nothing was rendered" in r.err
    assert not cache.exists() and not (tmp_path / "out").exists()
