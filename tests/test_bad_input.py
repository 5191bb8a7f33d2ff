"""Bad input gets one clear error, and a failing run leaves reports and caches as they were.

Public API: a Frame (or Camera) that breaks the contract raises one FrameError naming
the field and how many pixels are bad; bad CLI values raise HarnessError naming the
value. CLI (``harness.cli.main.main``): every subcommand that exists answers bad input with
a non-zero exit code and a message on stderr that names the problem, and writes
nothing: a sentinel file and an earlier report in ``--out`` and in the cache folder
are byte-for-byte unchanged afterwards.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from harness.cli.main import build_parser, main
from harness.cli.parse import parse_names, parse_resolution, parse_resolutions, parse_roughness_list
from harness.errors import HarnessError
from harness.frames.synthetic import floor_and_wall
from harness.suites.stability_cases import get_case
from ssct import METHODS, Camera, Frame, FrameError, HZCTSettings, SSCTSettings, get_method

# -- helpers -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def frame() -> Frame:
    """8x6: floor (reflective, rows 3..5) under a wall; 48 pixels."""
    return floor_and_wall(8, 6).frame()


@pytest.fixture(scope="module")
def sky_frame() -> Frame:
    """48x32 = 1536 pixels: a mirror floor under an open sky."""
    f = get_case("hits_on_sky").build().frame
    assert f.sky.any() and f.shape == (32, 48)
    return f


def _set(a, idx, value):
    a = np.array(a, copy=True)
    for ij in idx:
        a[ij] = value
    return a


def commands() -> set[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return set(sub.choices)


def needs_command(name: str):
    if name not in commands():
        pytest.skip(f"the '{name}' subcommand does not exist yet (harness/commands/{name}.py is not there)")


@pytest.fixture
def out_dirs(tmp_path):
    """An --out folder holding an earlier report and a sentinel, and a cache folder likewise."""
    out, cache = tmp_path / "out", tmp_path / "cache"
    out.mkdir()
    cache.mkdir()
    for name in ("SENTINEL", "stability.json", "stability.html", "results.json", "report.html", "index.html"):
        (out / name).write_text(f"earlier {name}\n")
    (cache / "SENTINEL").write_text("cache sentinel\n")
    (cache / "entry").mkdir()
    (cache / "entry" / "meta.json").write_text('{"earlier": true}\n')
    return out, cache


# -- Frame and Camera: the public API ----------------------------------------------------------------

N_PX = 48

FRAME_CASES = [
    # (id, field, corrupt(frame) -> value, message regex)
    (
        "color-nan",
        "color",
        lambda f: _set(f.color, [(0, 0, 0), (1, 2, 1), (5, 7, 2)], np.nan),
        r"^color: 3 of 48 pixels are NaN or Inf$",
    ),
    (
        "color-inf",
        "color",
        lambda f: _set(f.color, [(2, 2, 0), (4, 4, 2)], np.inf),
        r"^color: 2 of 48 pixels are NaN or Inf$",
    ),
    ("color-negative", "color", lambda f: _set(f.color, [(0, 1, 0)], -0.5), r"^color: 1 of 48 pixels are negative$"),
    ("depth-nan", "depth", lambda f: _set(f.depth, [(0, 0), (5, 5)], np.nan), r"^depth: 2 of 48 pixels are NaN$"),
    ("depth-neg-inf", "depth", lambda f: _set(f.depth, [(0, 0)], -np.inf), r"^depth: 1 of 48 pixels are -Inf$"),
    ("depth-zero", "depth", lambda f: _set(f.depth, [(0, 0), (0, 1)], 0.0), r"^depth: 2 of 48 pixels are <= 0"),
    ("depth-negative", "depth", lambda f: _set(f.depth, [(3, 3)], -2.0), r"^depth: 1 of 48 pixels are <= 0"),
    (
        "normal-zero",
        "normal",
        lambda f: _set(f.normal, [(4, 0), (4, 1), (4, 2), (5, 3)], 0.0),
        r"^normal: 4 of 48 pixels are zero on geometry",
    ),
    ("normal-nan", "normal", lambda f: _set(f.normal, [(4, 0, 1)], np.nan), r"^normal: 1 of 48 pixels are NaN or Inf$"),
    ("normal-not-unit", "normal", lambda f: np.array(f.normal) * 1.01, r"^normal: 48 of 48 pixels are not unit length"),
    (
        "roughness-negative",
        "roughness",
        lambda f: _set(f.roughness, [(4, 4), (5, 5)], -0.1),
        r"^roughness: 2 of 48 pixels are outside \[0, 1\]$",
    ),
    (
        "roughness-tiny-negative",
        "roughness",
        lambda f: _set(f.roughness, [(4, 4)], -1e-30),
        r"^roughness: 1 of 48 pixels are outside \[0, 1\]$",
    ),
    (
        "roughness-above-one",
        "roughness",
        lambda f: _set(f.roughness, [(4, 4)], 1.5),
        r"^roughness: 1 of 48 pixels are outside \[0, 1\]$",
    ),
    (
        "roughness-nan",
        "roughness",
        lambda f: _set(f.roughness, [(4, 4)], np.nan),
        r"^roughness: 1 of 48 pixels are NaN or Inf$",
    ),
    (
        "albedo-nan",
        "specular_albedo",
        lambda f: _set(f.specular_albedo, [(4, 4, 0)], np.nan),
        r"^specular_albedo: 1 of 48 pixels are NaN or Inf$",
    ),
    (
        "albedo-negative",
        "specular_albedo",
        lambda f: _set(f.specular_albedo, [(4, 4, 0)], -1.0),
        r"^specular_albedo: 1 of 48 pixels are negative$",
    ),
    (
        "color-overflows-float32",
        "color",
        lambda f: _set(np.asarray(f.color, np.float64), [(1, 1, 0)], 1e39),
        r"^color: 1 of 48 pixels overflow float32 \(\|value\| > 3.4e38\)$",
    ),
    # found by tests/test_properties.py: a float64 depth beyond float32's range became +inf,
    # i.e. silently sky (and the error, if any, named 'reflective')
    (
        "depth-overflows-float32",
        "depth",
        lambda f: _set(np.asarray(f.depth, np.float64), [(4, 4)], 1e39),
        r"^depth: 1 of 48 pixels overflow float32",
    ),
]

SHAPE_CASES = [
    (
        "color-4-channels",
        "color",
        lambda f: np.zeros((6, 8, 4), np.float32),
        r"^color has shape \(6, 8, 4\), expected \(6, 8, 3\)",
    ),
    (
        "color-transposed",
        "color",
        lambda f: np.zeros((8, 6, 3), np.float32),
        r"^color has shape \(8, 6, 3\), expected \(6, 8, 3\)",
    ),
    (
        "depth-transposed",
        "depth",
        lambda f: np.ones((8, 6), np.float32),
        r"^depth has shape \(8, 6\), expected \(6, 8\)",
    ),
    (
        "depth-with-channel",
        "depth",
        lambda f: np.ones((6, 8, 1), np.float32),
        r"^depth has shape \(6, 8, 1\), expected \(6, 8\)",
    ),
    ("normal-2d", "normal", lambda f: np.ones((6, 8), np.float32), r"^normal has shape \(6, 8\), expected \(6, 8, 3\)"),
    (
        "roughness-short",
        "roughness",
        lambda f: np.zeros((6, 7), np.float32),
        r"^roughness has shape \(6, 7\), expected \(6, 8\)",
    ),
    (
        "albedo-scalar",
        "specular_albedo",
        lambda f: np.float32(1.0),
        r"^specular_albedo has shape \(\), expected \(6, 8, 3\)",
    ),
    (
        "reflective-shape",
        "reflective",
        lambda f: np.zeros((6, 9), bool),
        r"^reflective has shape \(6, 9\), expected \(6, 8\)",
    ),
    (
        "reflective-float",
        "reflective",
        lambda f: np.asarray(f.reflective, np.float32),
        r"^reflective must be a bool array",
    ),
    ("color-strings", "color", lambda f: np.full((6, 8, 3), "x"), r"^color must be a float array"),
    # found by tests/test_properties.py: numpy's ValueError escaped from np.asarray
    (
        "depth-ragged-list",
        "depth",
        lambda f: [[1.0] * 8] * 5 + [[1.0] * 7 + [[1.0, 1.0]]],
        r"^depth is not an array of shape \(6, 8\)",
    ),
]


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
@pytest.mark.parametrize(
    "field,corrupt,message", [c[1:] for c in FRAME_CASES + SHAPE_CASES], ids=[c[0] for c in FRAME_CASES + SHAPE_CASES]
)
def test_bad_frame_raises_one_clear_error(frame, field, corrupt, message):
    with pytest.raises(FrameError, match=message) as e:
        frame.replace(**{field: corrupt(frame)})
    assert isinstance(e.value, ValueError)  # FrameError is a ValueError: `except ValueError` catches it
    assert str(e.value).count("\n") == 0  # one line


def test_inf_colour_on_sky_is_still_bad(sky_frame):
    i, j = np.argwhere(sky_frame.sky)[0]
    with pytest.raises(FrameError, match=r"^color: 1 of 1536 pixels are NaN or Inf$"):
        sky_frame.replace(color=_set(sky_frame.color, [(i, j, 0)], np.inf))


def test_reflective_sky_is_bad(sky_frame):
    i, j = np.argwhere(sky_frame.sky)[0]
    with pytest.raises(FrameError, match=r"^reflective: 1 of 1536 pixels are marked reflective on sky"):
        sky_frame.replace(reflective=_set(sky_frame.reflective, [(i, j)], True))


def test_zero_normal_on_sky_is_fine(sky_frame):
    f = sky_frame.replace(normal=np.where(sky_frame.sky[..., None], 0.0, sky_frame.normal))
    assert f.sky.any()


def test_a_good_frame_is_immutable(frame):
    with pytest.raises(ValueError):
        frame.color[0, 0, 0] = np.nan
    with pytest.raises(AttributeError):  # dataclasses.FrozenInstanceError
        frame.color = np.zeros_like(frame.color)


def test_frame_does_not_alias_the_callers_arrays(frame):
    """A validated Frame cannot be changed through the caller's arrays."""
    base = np.array(frame.depth, copy=True)
    f = frame.replace(depth=base[:, :])  # a view of the caller's array
    base[0, 0] = np.nan  # the caller goes on using its array
    assert np.isfinite(f.depth[0, 0]), "a validated Frame changed after construction (now holds NaN depth)"
    assert base.flags.writeable  # and the caller's array stays the caller's


CAMERA_CASES = [
    ("width-0", dict(width=0), r"camera.width must be an integer >= 1, got 0"),
    ("height-negative", dict(height=-3), r"camera.height must be an integer >= 1, got -3"),
    ("width-float", dict(width=2.5), r"camera.width must be an integer >= 1, got 2.5"),
    ("width-bool", dict(width=True), r"camera.width must be an integer >= 1, got True"),
    ("fov-0", dict(fov_x=0.0), r"camera.fov_x must be in \(0, 180\) degrees, got 0.0"),
    ("fov-180", dict(fov_x=180.0), r"camera.fov_x must be in \(0, 180\) degrees"),
    ("fov-nan", dict(fov_x=float("nan")), r"camera.fov_x must be in \(0, 180\) degrees"),
    ("near-0", dict(near=0.0), r"camera needs 0 < near < far < inf, got near=0.0"),
    ("near-after-far", dict(near=10.0, far=1.0), r"camera needs 0 < near < far < inf"),
    ("far-inf", dict(far=float("inf")), r"camera needs 0 < near < far < inf"),
    (
        "matrix-nan",
        dict(world_to_view=np.full((4, 4), np.nan)),
        r"camera.world_to_view must be a finite \(4, 4\) matrix",
    ),
    (
        "matrix-3x3",
        dict(world_to_view=np.eye(3)),
        r"camera.world_to_view must be a finite \(4, 4\) matrix, got shape \(3, 3\)",
    ),
    # found by tests/test_properties.py: TypeError / ValueError from math.isfinite and np.asarray
    ("near-none", dict(near=None), r"^camera.near must be a real number, got None$"),
    ("fov-string", dict(fov_x="60"), r"^camera.fov_x must be a real number, got '60'$"),
    ("far-complex", dict(far=1 + 2j), r"^camera.far must be a real number"),
    ("matrix-strings", dict(world_to_view="abc"), r"^camera.world_to_view must be a finite \(4, 4\) matrix"),
    (
        "matrix-ragged",
        dict(world_to_view=[[1.0, 0.0], [0.0]]),
        r"^camera.world_to_view must be a finite \(4, 4\) matrix",
    ),
]


@pytest.mark.parametrize("changes,message", [c[1:] for c in CAMERA_CASES], ids=[c[0] for c in CAMERA_CASES])
def test_bad_camera_raises_one_clear_error(changes, message):
    args = dict(width=8, height=6, fov_x=60.0, near=0.1, far=100.0, world_to_view=np.eye(4))
    args.update(changes)
    with pytest.raises(FrameError, match=message):
        Camera(**args)


def test_camera_of_another_size_than_the_arrays(frame):
    cam = Camera(9, 6, 60.0, 0.1, 100.0, frame.camera.world_to_view)
    with pytest.raises(FrameError, match=r"^color has shape \(6, 8, 3\), expected \(6, 9, 3\) \(camera is 9x6"):
        frame.replace(camera=cam)
    with pytest.raises(FrameError, match=r"^camera must be a Camera, got dict"):
        frame.replace(camera=frame.camera.to_dict())


# -- methods: unknown names, wrong settings ----------------------------------------------------------


def test_unknown_method_name():
    with pytest.raises(
        KeyError, match=r"unknown method 'nope'; known: sslr, sslr@paper, hzct, hzct@paper, ssct, ssct@paper"
    ):
        get_method("nope")
    with pytest.raises(HarnessError, match=r"unknown method 'nope', 'foo'; known: sslr, sslr@paper, hzct"):
        parse_names("sslr,nope,foo", list(METHODS), "method")


def test_wrong_settings_type(frame):
    with pytest.raises(TypeError, match=r"hzct takes HZCTSettings, got SSCTSettings"):
        METHODS["hzct"](frame, SSCTSettings())
    with pytest.raises(TypeError, match=r"ssct takes SSCTSettings, got HZCTSettings"):
        METHODS["ssct"](frame, HZCTSettings())


# -- shared CLI value parsers ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text,message",
    [
        ("0x10", r"resolution '0x10' has a zero side"),
        ("10x0", r"resolution '10x0' has a zero side"),
        ("0x0", r"has a zero side"),
        ("abc", r"malformed resolution 'abc': expected WIDTHxHEIGHT"),
        ("", r"malformed resolution ''"),
        ("10x", r"malformed resolution '10x'"),
        ("-1x5", r"malformed resolution '-1x5'"),
        ("1.5x2", r"malformed resolution '1.5x2'"),
        ("10*10", r"malformed resolution '10\*10'"),
        ("100000x100000", r"larger than 4096x4096"),
    ],
)
def test_bad_resolution(text, message):
    with pytest.raises(HarnessError, match=message):
        parse_resolution(text)


def test_good_and_bad_resolution_lists():
    assert parse_resolution(" 3 X 5 ") == (3, 5)
    assert parse_resolutions("1x1,1921x1081") == [(1, 1), (1921, 1081)]
    with pytest.raises(HarnessError, match="empty resolution list"):
        parse_resolutions(" , ")
    with pytest.raises(HarnessError, match=r"resolution '0x3' has a zero side"):
        parse_resolutions("2x2,0x3")


@pytest.mark.parametrize(
    "text,message",
    [
        ("-0.1", r"roughness -0.1 is outside \[0, 1\]"),
        ("1.5", r"roughness 1.5 is outside \[0, 1\]"),
        ("nan", r"roughness nan is outside \[0, 1\]"),
        ("rough", r"roughness 'rough' is not a number"),
    ],
)
def test_bad_roughness_list(text, message):
    with pytest.raises(HarnessError, match=message):
        parse_roughness_list(text)


# -- CLI: stability ----------------------------------------------------------------------------------

STABILITY_BAD = [
    ("unknown-method", ["--methods", "sslr,nope"], r"unknown method 'nope'"),
    ("empty-methods", ["--methods", " "], r"empty method list"),
    ("unknown-case", ["--cases", "res_1x1,no_such_case"], r"unknown stability case 'no_such_case'"),
    ("empty-cases", ["--cases", ","], r"empty stability case list"),
]


@pytest.mark.parametrize("extra,message", [c[1:] for c in STABILITY_BAD], ids=[c[0] for c in STABILITY_BAD])
def test_stability_bad_arguments_write_nothing(out_dirs, extra, message, cli, snapshot):
    needs_command("stability")
    out, cache = out_dirs
    before = snapshot(out, cache)
    rc, _, err = cli(["stability", "--out", out, *extra])
    assert rc == 2
    assert "ssct-harness stability: error: " in err
    assert re.search(message, err), err
    assert snapshot(out, cache) == before


def test_stability_out_is_a_file(tmp_path, cli):
    needs_command("stability")
    f = tmp_path / "report"
    f.write_text("not a folder\n")
    rc, _, err = cli(["stability", "--out", f, "--cases", "res_1x1"])
    assert rc == 2 and "exists and is not a folder" in err
    assert f.read_text() == "not a folder\n"


def test_stability_new_out_folder_is_not_created_on_bad_input(tmp_path, cli):
    needs_command("stability")
    rc, _, err = cli(["stability", "--out", tmp_path / "new", "--methods", "nope"])
    assert rc == 2 and not (tmp_path / "new").exists()


def test_stability_unknown_backend_is_an_argparse_error(out_dirs, cli, snapshot):
    needs_command("stability")
    out, cache = out_dirs
    before = snapshot(out, cache)
    rc, _, err = cli(["stability", "--out", out, "--backend", "tpu"])
    assert rc == 2 and "invalid choice: 'tpu'" in err
    assert snapshot(out, cache) == before


def test_stability_cuda_backend_without_cuda(out_dirs, cli, snapshot):
    needs_command("stability")
    import drjit as dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("CUDA is available here")
    out, cache = out_dirs
    before = snapshot(out, cache)
    rc, _, err = cli(["stability", "--out", out, "--backend", "cuda", "--cases", "res_1x1"])
    assert rc == 2 and "CUDA" in err
    assert snapshot(out, cache) == before


# -- CLI: compare and report (they share their arguments) --------------------------------------------


def _module_missing(name: str) -> str | None:
    """Why `name` cannot be tested yet (its file does not exist), without importing it."""
    import importlib.util

    try:
        found = importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        found = False
    return None if found else f"{name} is not there yet (no module file)"


def needs_module(name: str):
    why = _module_missing(name)
    if why:
        pytest.skip(why)


def needs_scene_registry():
    """Skip while the checkout has no scene registry (scenes/__init__.py defining SCENES). Where it
    has one, a CLI that still says 'not available' fails the test (the registry must import)."""
    import importlib.util

    spec = importlib.util.find_spec("scenes")
    src = Path(spec.origin).read_text() if spec is not None and spec.origin else ""
    if "SCENES" not in src:
        pytest.skip("the scene registry (scenes.SCENES) is not there yet")


@pytest.fixture
def any_file(tmp_path):
    """An existing file to pass as --scene-file where the check under test comes first."""
    p = tmp_path / "placeholder.xml"
    p.write_text("<scene version='3.0.0'/>\n")
    return p


def _compare_argv(command, out, cache, *extra):
    return [command, "--out", out, "--cache-dir", cache, "--methods", "sslr", "--no-sweep", "--runs", "1", *extra]


COMPARE_BAD = [
    # (id, extra arguments (placeholders: {file}), message regex, needs the scene registry)
    (
        "unknown-method",
        ["--methods", "sslr,bogus", "--scenes", "none", "--scene-file", "{file}"],
        r"unknown method 'bogus'; known: sslr, sslr@paper, hzct, hzct@paper, ssct, ssct@paper, sssr, sssr@paper, or module.path:NAME",
        False,
    ),
    ("unknown-scene", ["--scenes", "cylinder,nosuchscene"], r"unknown scene 'nosuchscene'", True),
    ("empty-scenes", ["--scenes", ","], r"empty scene list", True),
    (
        "resolution-zero",
        ["--scenes", "none", "--scene-file", "{file}", "--resolution", "0x10"],
        r"resolution '0x10' has a zero side",
        False,
    ),
    (
        "resolution-zero-height",
        ["--scenes", "none", "--scene-file", "{file}", "--resolution", "64x0"],
        r"resolution '64x0' has a zero side",
        False,
    ),
    (
        "resolution-malformed",
        ["--scenes", "none", "--scene-file", "{file}", "--resolution", "320by180"],
        r"malformed resolution '320by180'",
        False,
    ),
    (
        "resolution-float",
        ["--scenes", "none", "--scene-file", "{file}", "--resolution", "320.5x180"],
        r"malformed resolution '320.5x180'",
        False,
    ),
    (
        "roughness-negative",
        ["--scenes", "none", "--scene-file", "{file}", "--roughness", "0.1,-0.2"],
        r"roughness -0.2 is outside \[0, 1\]",
        False,
    ),
    ("scene-file-missing", ["--scenes", "none", "--scene-file", "{missing}"], r"does not exist", False),
    ("nothing-to-compare", ["--scenes", "none"], r"nothing to compare", False),
    ("runs-zero", ["--scenes", "none", "--scene-file", "{file}", "--runs", "0"], r"--runs must be >= 1, got 0", False),
    ("spp-zero", ["--scenes", "none", "--scene-file", "{file}", "--spp", "0"], r"--spp must be >= 1, got 0", False),
]


@pytest.mark.parametrize("command", ["compare", "report"])
@pytest.mark.parametrize("extra,message,registry", [c[1:] for c in COMPARE_BAD], ids=[c[0] for c in COMPARE_BAD])
def test_compare_bad_arguments_write_nothing(
    command, out_dirs, any_file, tmp_path, extra, message, registry, cli, snapshot
):
    needs_command(command)
    if registry:
        needs_scene_registry()
    out, cache = out_dirs
    extra = [a.replace("{file}", str(any_file)).replace("{missing}", str(tmp_path / "missing.xml")) for a in extra]
    before = snapshot(out, cache)
    rc, _, err = cli(_compare_argv(command, out, cache, *extra))
    assert rc == 2, err
    assert f"ssct-harness {command}: error: " in err
    assert re.search(message, err), err
    assert snapshot(out, cache) == before


@pytest.mark.parametrize("command", ["compare", "report"])
def test_compare_out_is_a_file(command, tmp_path, any_file, cli):
    needs_command(command)
    f = tmp_path / "report.html"
    f.write_text("keep me\n")
    rc, _, err = cli(_compare_argv(command, f, tmp_path / "cache", "--scenes", "none", "--scene-file", any_file))
    assert rc == 2 and "exists and is not a folder" in err
    assert f.read_text() == "keep me\n" and not (tmp_path / "cache").exists()


def test_compare_cuda_backend_without_cuda(out_dirs, any_file, cli, snapshot):
    needs_command("compare")
    needs_module("harness.frames.backend")
    import drjit as dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("CUDA is available here")
    out, cache = out_dirs
    before = snapshot(out, cache)
    rc, _, err = cli(
        _compare_argv("compare", out, cache, "--scenes", "none", "--scene-file", any_file, "--backend", "cuda")
    )
    assert rc == 2 and "CUDA" in err, err
    assert snapshot(out, cache) == before


GLOSSY_SCENE = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="60"/>
        <transform name="to_world"><lookat origin="0, 1, -3" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film>
    </sensor>
    <emitter type="point"><point name="position" x="0" y="3" z="0"/><rgb name="intensity" value="10"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="5"/></transform>
        <bsdf type="roughconductor"><float name="alpha" value="0.1"/></bsdf>
    </shape>
    {extra}
</scene>
"""

SCENE_FILES = {
    "garbage": "this is not a scene file \x00\x01 <<<\n",
    "truncated-xml": "<scene version='3.0.0'>\n  <shape type='rectangle'>\n",
    "empty": "",
    "not-utf8": "<scene version='3.0.0'>\xff\xfe</scene>".encode("latin-1"),
    "not-a-scene": "<html><body>hello</body></html>\n",
    "no-sensor": "<scene version='3.0.0'><shape type='sphere'><bsdf type='roughconductor'/></shape></scene>\n",
    "missing-mesh": GLOSSY_SCENE.replace(
        "{extra}",
        '<shape type="obj"><string name="filename" value="no_such_mesh.obj"/><bsdf type="roughconductor"/></shape>',
    ),
    "unknown-plugin": GLOSSY_SCENE.replace("{extra}", '<shape type="no_such_shape_plugin"/>'),
}


def _write(path: Path, content) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


@pytest.mark.parametrize("kind", list(SCENE_FILES))
def test_compare_unreadable_scene_file(kind, out_dirs, tmp_path, cli, snapshot):
    needs_command("compare")
    needs_module("harness.frames.scene_file")
    needs_module("harness.frames.cache")
    out, cache = out_dirs
    bad = _write(tmp_path / f"{kind}.xml", SCENE_FILES[kind])
    before = snapshot(out, cache)
    rc, _, err = cli(
        _compare_argv("compare", out, cache, "--scenes", "none", "--scene-file", bad, "--resolution", "8x6")
    )
    assert rc == 2, err
    assert "ssct-harness compare: error: " in err and bad.name in err, err
    assert "Traceback" not in err
    assert snapshot(out, cache) == before


def test_compare_unreadable_scene_file_permissions(out_dirs, tmp_path, cli, snapshot):
    needs_command("compare")
    needs_module("harness.frames.scene_file")
    if os.geteuid() == 0:
        pytest.skip("running as root: file permissions do not stop reading")
    out, cache = out_dirs
    bad = tmp_path / "locked.xml"
    bad.write_text("<scene version='3.0.0'/>\n")
    bad.chmod(0)
    before = snapshot(out, cache)
    rc, _, err = cli(_compare_argv("compare", out, cache, "--scenes", "none", "--scene-file", bad))
    assert rc == 2 and bad.name in err, err
    assert snapshot(out, cache) == before


#: the same scene with its only BSDF diffuse: no glossy surface
NO_GLOSSY_XML = GLOSSY_SCENE.replace(
    '<bsdf type="roughconductor"><float name="alpha" value="0.1"/></bsdf>',
    '<bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>',
).replace("{extra}", "")
assert "roughconductor" not in NO_GLOSSY_XML


def test_compare_scene_file_without_glossy_surface(out_dirs, tmp_path, cli, snapshot):
    needs_command("compare")
    needs_module("harness.frames.scene_file")
    needs_module("harness.frames.cache")
    out, cache = out_dirs
    f = tmp_path / "diffuse_only.xml"
    f.write_text(NO_GLOSSY_XML)
    before = snapshot(out, cache)
    rc, _, err = cli(_compare_argv("compare", out, cache, "--scenes", "none", "--scene-file", f, "--resolution", "8x6"))
    assert rc == 2, err
    assert "ssct-harness compare: error: " in err and re.search(r"glossy|specular|reflective", err, re.I), err
    assert snapshot(out, cache) == before


# -- CLI: references ---------------------------------------------------------------------------------


def _refs_argv(cache, *extra):
    return ["references", "--cache-dir", cache, "--no-progress", "--resolution", "8x6", "--spp", "4", *extra]


REFERENCES_BAD = [
    ("unknown-scene", ["--scenes", "cylinder,nosuchscene"], r"unknown scene 'nosuchscene'"),
    ("empty-scenes", ["--scenes", " , "], r"empty scene list"),
    ("resolution-zero", ["--scenes", "cylinder", "--resolution", "0x10"], r"resolution '0x10' has a zero side"),
    (
        "resolution-malformed",
        ["--scenes", "cylinder", "--resolution", "ten-by-six"],
        r"malformed resolution 'ten-by-six'",
    ),
    ("roughness-negative", ["--scenes", "cylinder", "--roughness", "-0.1"], r"roughness -0.1 is outside \[0, 1\]"),
    ("roughness-nan", ["--scenes", "cylinder", "--roughness", "nan"], r"roughness nan is outside \[0, 1\]"),
    ("spp-zero", ["--scenes", "cylinder", "--spp", "0"], r"--spp must be >= 1, got 0"),
    ("seed-negative", ["--scenes", "cylinder", "--seed", "-1"], r"--seed must be >= 0, got -1"),
    ("scene-file-missing", ["--scene-file", "{missing}"], r"does not exist"),
]


@pytest.mark.parametrize("extra,message", [c[1:] for c in REFERENCES_BAD], ids=[c[0] for c in REFERENCES_BAD])
def test_references_bad_arguments_write_nothing(out_dirs, tmp_path, extra, message, cli, snapshot):
    needs_command("references")
    _, cache = out_dirs
    extra = [a.replace("{missing}", str(tmp_path / "missing.xml")) for a in extra]
    before = snapshot(cache)
    rc, _, err = cli(_refs_argv(cache, *extra))
    assert rc == 2, err
    assert "ssct-harness references: error: " in err
    assert re.search(message, err), err
    assert snapshot(cache) == before


@pytest.mark.parametrize("kind", list(SCENE_FILES) + ["diffuse-only"])
def test_references_bad_scene_file_writes_no_cache_entry(kind, out_dirs, tmp_path, cli, snapshot):
    needs_command("references")
    _, cache = out_dirs
    bad = _write(tmp_path / f"{kind}.xml", NO_GLOSSY_XML if kind == "diffuse-only" else SCENE_FILES[kind])
    before = snapshot(cache)
    rc, _, err = cli(_refs_argv(cache, "--scene-file", bad))
    assert rc == 2, err
    assert "ssct-harness references: error: " in err and bad.name in err, err
    if kind == "diffuse-only":
        assert "no glossy surface" in err
    assert "Traceback" not in err
    assert snapshot(cache) == before


def test_references_bad_file_among_good_scenes_renders_nothing(out_dirs, tmp_path, cli, snapshot):
    """Every scene is checked before anything is rendered: one bad file, no cache entry at all."""
    needs_command("references")
    _, cache = out_dirs
    bad = _write(tmp_path / "bad.xml", SCENE_FILES["garbage"])
    before = snapshot(cache)
    rc, _, err = cli(_refs_argv(cache, "--scenes", "cylinder", "--scene-file", bad))
    assert rc == 2 and "bad.xml" in err, err
    assert snapshot(cache) == before


def test_references_cuda_backend_without_cuda(out_dirs, cli, snapshot):
    needs_command("references")
    import drjit as dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("CUDA is available here")
    _, cache = out_dirs
    before = snapshot(cache)
    rc, _, err = cli(_refs_argv(cache, "--scenes", "cylinder", "--backend", "cuda"))
    assert rc == 2 and "CUDA" in err, err
    assert snapshot(cache) == before


# -- broken cache entries ----------------------------------------------------------------------------


@pytest.fixture(autouse=True)
def _no_repo_cache(tmp_path, monkeypatch):
    """No test here may write into the repository's own cache, whatever a command defaults to."""
    monkeypatch.setenv("SSCT_CACHE_DIR", str(tmp_path / "default-cache"))


@pytest.fixture(scope="module")
def rendered_entry(tmp_path_factory):
    """One real cache entry (cylinder, 12x12, 4 spp), rendered once for the tests below to break copies of.
    (12x12: compare's SSIM window is 11 pixels.)"""
    needs_command("references")
    cache = tmp_path_factory.mktemp("rendered") / "cache"
    rc = main(
        [
            "references",
            "--scenes",
            "cylinder",
            "--resolution",
            "12x12",
            "--spp",
            "4",
            "--no-progress",
            "--cache-dir",
            str(cache),
        ]
    )
    assert rc == 0
    (entry,) = [p for p in cache.iterdir() if not p.name.startswith(".")]
    return entry


def _copy_cache(entry: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(entry.parent, dest)
    return dest / entry.name


def _break(entry: Path, how: str) -> None:
    from harness.io.exr import read_exr, write_exr

    if how == "truncated-exr":
        data = (entry / "gbuffer.exr").read_bytes()
        (entry / "gbuffer.exr").write_bytes(data[:100])
    elif how == "missing-file":
        (entry / "oracle.exr").unlink()
    elif how == "garbled-meta":
        (entry / "meta.json").write_text("{ not json")
    elif how == "nan-colour":
        ch = read_exr(entry / "color.exr")
        ch["G"][2, 3] = np.nan
        write_exr(entry / "color.exr", ch)
    elif how == "zero-normals":
        ch = read_exr(entry / "gbuffer.exr")
        geo = np.isfinite(ch["depth"])
        for c in ("normal.X", "normal.Y", "normal.Z"):
            ch[c][geo] = 0.0
        write_exr(entry / "gbuffer.exr", ch)
    else:
        raise ValueError(how)


BREAKS = {
    "truncated-exr": r"gbuffer\.exr",
    "missing-file": r"oracle\.exr",
    "garbled-meta": r"JSONDecodeError|meta",
    "nan-colour": r"color: 1 of 144 pixels are NaN or Inf",
    "zero-normals": r"normal: \d+ of 144 pixels are zero",
}


@pytest.mark.slow
@pytest.mark.parametrize("how", list(BREAKS))
def test_broken_cache_entry_is_one_clear_error_or_rendered_again(rendered_entry, tmp_path, how, cli, snapshot):
    """A damaged cache entry is never used: either one clear error naming it (and what is wrong),
    with the entry left as it was, or a fresh render that replaces it."""
    entry = _copy_cache(rendered_entry, tmp_path / "cache")
    _break(entry, how)
    before = snapshot(entry.parent)
    rc, _, err = cli(
        [
            "references",
            "--scenes",
            "cylinder",
            "--resolution",
            "12x12",
            "--spp",
            "4",
            "--no-progress",
            "--cache-dir",
            entry.parent,
        ]
    )
    if rc == 0:  # rendered again: the entry must now be whole
        from harness.frames.cache import load_entry

        frame, _ = load_entry(entry)
        assert np.isfinite(frame.color).all()
    else:
        assert rc == 2, err
        assert f"ssct-harness references: error: cache entry {entry}" in err, err
        assert re.search(BREAKS[how], err), err
        assert snapshot(entry.parent) == before


@pytest.mark.slow
def test_broken_cache_entry_heals(rendered_entry, tmp_path, cli):
    """A broken entry is rendered again and replaced: the fresh render is not thrown away by the
    'another process finished first' branch, nor the broken entry loaded again."""
    entry = _copy_cache(rendered_entry, tmp_path / "cache")
    _break(entry, "truncated-exr")
    rc, _, err = cli(
        [
            "references",
            "--scenes",
            "cylinder",
            "--resolution",
            "12x12",
            "--spp",
            "4",
            "--no-progress",
            "--cache-dir",
            entry.parent,
        ]
    )
    assert rc == 0, err
    from harness.frames.cache import load_entry

    frame, _ = load_entry(entry)
    assert frame.shape == (12, 12)
    assert not [p for p in entry.parent.iterdir() if p.name.startswith(".tmp")]


@pytest.mark.slow
def test_compare_with_a_nan_cache_entry_leaves_the_report(rendered_entry, out_dirs, tmp_path, cli, snapshot):
    out, _ = out_dirs
    entry = _copy_cache(rendered_entry, tmp_path / "rendered-cache")
    _break(entry, "nan-colour")
    before = snapshot(out, entry.parent)
    rc, _, err = cli(
        [
            "compare",
            "--scenes",
            "cylinder",
            "--resolution",
            "12x12",
            "--spp",
            "4",
            "--roughness",
            "0.1",
            "--methods",
            "sslr",
            "--no-sweep",
            "--runs",
            "1",
            "--cache-dir",
            entry.parent,
            "--out",
            out,
        ]
    )
    if rc == 0:  # rendered again and compared: the report is new and whole
        assert (out / "results.json").read_text() != "earlier results.json\n"
    else:
        assert rc == 2 and "color: 1 of 144 pixels are NaN or Inf" in err, err
        assert snapshot(out, entry.parent) == before


@pytest.mark.slow
def test_compare_at_8x8_is_one_clear_error_or_works(out_dirs, tmp_path, cli):
    needs_command("compare")
    out, _ = out_dirs
    rc, _, err = cli(
        [
            "compare",
            "--scenes",
            "cylinder",
            "--resolution",
            "8x8",
            "--spp",
            "4",
            "--roughness",
            "0.1",
            "--methods",
            "sslr",
            "--no-sweep",
            "--runs",
            "1",
            "--cache-dir",
            tmp_path / "c8",
            "--out",
            out,
        ]
    )
    assert rc in (0, 2), err
    if rc == 2:
        assert "ssct-harness compare: error: " in err and "8x8" in err


# -- the same through the public API of the Mitsuba side ---------------------------------------------


@pytest.mark.parametrize("kind", list(SCENE_FILES) + ["diffuse-only", "missing", "folder"])
def test_load_scene_file_raises_one_harness_error(kind, tmp_path):
    needs_module("harness.frames.scene_file")
    from harness.frames.scene_file import load_scene_file

    if kind == "missing":
        p, message = tmp_path / "missing.xml", "does not exist"
    elif kind == "folder":
        p, message = tmp_path, "is not a regular file"
    else:
        p = _write(tmp_path / f"{kind}.xml", NO_GLOSSY_XML if kind == "diffuse-only" else SCENE_FILES[kind])
        message = "no glossy surface" if kind == "diffuse-only" else ""
    with pytest.raises(HarnessError) as e:
        load_scene_file(p)
    assert str(p) in str(e.value) and message in str(e.value)


@pytest.mark.parametrize("roughness", [-0.1, 1.5, float("nan")])
def test_load_scene_file_bad_roughness(roughness, tmp_path):
    needs_module("harness.frames.scene_file")
    from harness.frames.scene_file import load_scene_file

    p = _write(tmp_path / "ok.xml", GLOSSY_SCENE.replace("{extra}", ""))
    assert load_scene_file(p) is not None
    with pytest.raises(HarnessError, match="roughness must be a GGX alpha in \\[0, 1\\]"):
        load_scene_file(p, roughness=roughness)


@pytest.mark.parametrize(
    "kw,message",
    [
        ({"spp": 0}, r"spp must be an integer in \[1, 65536\], got 0"),
        ({"spp": 2.5}, r"spp must be an integer in \[1, 65536\], got 2.5"),
        ({"spp": 2**32 + 1}, r"spp must be an integer in \[1, 65536\]"),
        ({"seed": -1}, "seed must be an integer in \\[0, 2\\^31\\)"),
    ],
)
def test_get_references_bad_values_touch_no_cache(kw, message, tmp_path):
    needs_module("harness.frames.cache")
    needs_scene_registry()
    import scenes
    from harness.frames.cache import get_references

    with pytest.raises(HarnessError, match=message):
        get_references(scenes.get_scene("cylinder"), 8, 8, 0.1, cache_dir=tmp_path / "c", **kw)
    assert not (tmp_path / "c").exists()


def test_unknown_scene_through_the_registry():
    needs_scene_registry()
    import scenes

    with pytest.raises(HarnessError, match=r"unknown scene 'nope'; known scenes: "):
        scenes.get_scene("nope")


@pytest.mark.parametrize(
    "size,message",
    [
        ((0, 8), "width must be an integer >= 1, got 0"),
        ((8, -1), "height must be an integer >= 1, got -1"),
        ((2.5, 8), "width must be an integer >= 1, got 2.5"),
    ],
)
def test_get_references_bad_resolution_touches_no_cache(size, message, tmp_path):
    needs_module("harness.frames.cache")
    needs_scene_registry()
    import scenes
    from harness.frames.cache import get_references

    with pytest.raises(HarnessError, match=message):
        get_references(scenes.get_scene("cylinder"), *size, 0.1, spp=4, cache_dir=tmp_path / "c", progress=False)
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())


@pytest.mark.parametrize("where", ["root", "entry", "below"])
@pytest.mark.parametrize("command", ["compare", "report", "export"])
def test_out_in_the_reference_cache_is_refused(tmp_path, cli, snapshot, where, command):
    """--out the cache folder, or any folder inside it (an entry), is exit 2 before anything
    runs: a later --force render (which replaces entries) would delete the report, and the
    report's own replacement the entries. Nothing in the cache changes."""
    cache = tmp_path / "cache"
    entry = cache / "cylinder_64x36_r0.1_spp16_s0_0123456789ab"
    entry.mkdir(parents=True)
    (entry / "meta.json").write_text("{}")
    out = {"root": cache, "entry": entry, "below": entry / "report"}[where]
    before = snapshot(cache)
    r = cli([command, "--scenes", "cylinder", "--resolution", "64x36", "--cache-dir", cache, "--out", out])
    assert r.rc == 2 and "reference cache" in r.err and str(out) in r.err, r.err
    assert snapshot(cache) == before


def test_a_listed_command_without_its_module_is_an_error(cli, monkeypatch):
    """A command in COMMANDS whose module is missing fails every run with one line naming it; it
    never silently drops out of the CLI."""
    from harness.cli import main as cli_main

    monkeypatch.setattr(cli_main, "COMMANDS", [*cli_main.COMMANDS, "nonesuch"])
    r = cli(["compare", "--help"])
    assert r.rc == 2
    assert r.err.strip().splitlines() == [
        "ssct-harness: error: command 'nonesuch' is listed in harness.cli.main.COMMANDS, "
        "but its module harness/cli/commands/nonesuch.py is missing"
    ]
    commands = Path(cli_main.__file__).parent / "commands"
    assert all((commands / f"{c}.py").exists() for c in cli_main.COMMANDS[:-1])  # the real ones exist
