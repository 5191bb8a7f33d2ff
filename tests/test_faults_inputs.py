"""The fault suite for inputs: every file the harness reads is read with
bounds (only a regular file, a size cap per kind, JSON and TOML with nesting and integer limits:
harness/io/bounded.py), a cache entry that cannot be read is rendered again (a folder in place of
a file, a FIFO, a dangling or foreign symbolic link), and scene-file, plugin and external values
are validated like the CLI's (GGX alpha, field of view, timings, EXR channel types, baselines'
dtypes).

Each case asserts the exit status, the one line naming the file (or the warning naming the entry)
and the state of the cache and ``--out``. One cylinder entry (12x12, 4 spp) is rendered for the
module; re-renders reuse its images (``fake_render``). A guard (SIGALRM) turns a hang into a
failure.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import warnings
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import GLOSSY_SCENE
from test_faults import RES, entry_of, fake_render, one_line_error, thresholds_text

from harness.errors import HarnessError
from harness.frames import cache as R
from harness.frames import render
from harness.io import bounded
from harness.io.exr import exr_bytes, rgb

pytestmark = pytest.mark.usefixtures("cpu_backend", "own_default_cache")


@pytest.fixture(autouse=True)
def no_hang():
    """Fail (rather than hang) a test that blocks for 60 s: a FIFO read, a loop on a truncated file."""

    def alarm(*_):
        raise TimeoutError("the test blocked for 60 s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def fifo(path: Path) -> Path:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif os.path.lexists(path):
        path.unlink()
    os.mkfifo(path)
    return path


def dev_zero(path: Path) -> Path:
    if os.path.lexists(path):
        path.unlink()
    path.symlink_to("/dev/zero")
    return path


DEEP_JSON = "[" * 200_000 + "]" * 200_000
BIG_INT_JSON = '{"total_ms": ' + "7" * 100_000 + "}"


# -- the bounded reader ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kind,message",
    [
        ("fifo", "is a FIFO, not a regular file"),
        ("dev-zero", "is a character device, not a regular file"),
        ("folder", "is a folder, not a regular file"),
        ("dangling", "is a dangling symbolic link"),
        ("missing", "does not exist"),
        ("too-large", r"is 2048 bytes, more than the 1024 bytes it may have"),
    ],
)
def test_read_bytes_reads_regular_files_only_and_within_the_cap(kind, message, tmp_path):
    p = tmp_path / "f"
    if kind == "fifo":
        fifo(p)
    elif kind == "dev-zero":
        dev_zero(p)
    elif kind == "folder":
        p.mkdir()
    elif kind == "dangling":
        p.symlink_to(tmp_path / "nowhere")
    elif kind == "too-large":
        p.write_bytes(b"x" * 2048)
    with pytest.raises(HarnessError) as info:
        bounded.read_bytes(p, 1024, f"the file {str(p)!r}")
    msg = str(info.value)
    assert msg.startswith(f"the file {str(p)!r} ") and re.search(message, msg) and "\n" not in msg, msg
    if kind == "too-large":
        assert bounded.read_bytes(p, 10, head=True) == b"x" * 10


@pytest.mark.parametrize(
    "text,message",
    [
        (DEEP_JSON, r"nests 200000 levels deep, more than the 64 it may"),
        ('{"a": ' + "1" * 100_000 + "}", r"holds an integer of 100000 digits, more than the 20 it may"),
        ('{"a": -' + "9" * 5_000 + "}", r"holds an integer of 5000 digits"),
        ('{"a": [1, 2', r"is not JSON"),
    ],
)
def test_json_is_parsed_with_depth_and_integer_limits(text, message):
    with pytest.raises(HarnessError, match=message):
        bounded.load_json(text, "meta.json")
    # brackets inside strings are not nesting; floats and NaN read as Python's json reads them
    assert bounded.load_json('{"s": "' + "[" * 1000 + '", "x": 1e400, "n": NaN, "i": -12}', "x")["i"] == -12


@pytest.mark.parametrize(
    "text,message",
    [
        ("a = " + "[" * 100_000 + "]" * 100_000, r"nests 100000 levels deep"),
        ("x = {" + "a = {" * 50_000 + "}" * 50_001, r"nests 50001 levels deep"),
        ("[" + ".".join(["t"] * 100_000) + "]\nx = 1", r"has a dotted key of 100000 parts"),
        ("x = " + "9" * 5_000, r"holds a number of 100 digits or more"),
        ("x = 9223372036854775808", r"x is an integer outside 64 bits"),
        ("x = [1, 2", r"is not valid TOML"),
    ],
)
def test_toml_is_parsed_with_depth_and_integer_limits(text, message):
    with pytest.raises(HarnessError, match=message):
        bounded.load_toml(text, "thresholds file 't.toml'")
    doc = bounded.load_toml("s = \"[[[[\" # [[[[\nt = '''{{{'''\nf = [1.5, 2.5]\n[a.b]\nc = [[1], [2]]\n", "t")
    assert doc["a"]["b"]["c"] == [[1], [2]]


# -- --thresholds ----------------------------------------------------------------------------------------


def _no_work(monkeypatch):
    def nothing(*a, **k):
        raise AssertionError("work started before the pre-flight checks")

    monkeypatch.setattr(render, "render_entry", nothing)
    monkeypatch.setattr(R, "load_entry", nothing)


THRESHOLDS = {
    "fifo": (lambda p: fifo(p), r"is a FIFO, not a regular file"),
    "dev-zero": (lambda p: dev_zero(p), r"is a character device, not a regular file"),
    "too-large": (lambda p: p.write_text(thresholds_text() + "#" * (1 << 20)), r"is 1\.\d+ MiB, more than the 1 MiB"),
    "nested": (lambda p: p.write_text("x = " + "[" * 100_000 + "]" * 100_000), r"nests 100000 levels deep"),
    "dotted": (lambda p: p.write_text("[" + ".".join(["a"] * 100_000) + "]\n"), r"has a dotted key of 100000 parts"),
    "big-int": (lambda p: p.write_text(thresholds_text(spp="9" * 5_000)), r"holds a number of 100 digits or more"),
    "int64": (lambda p: p.write_text(thresholds_text(spp=str(2**64))), r"ci\.spp is an integer outside 64 bits"),
}


@pytest.mark.parametrize("kind", list(THRESHOLDS))
def test_bad_thresholds_files_are_one_line_naming_the_file(kind, tmp_path, cache, monkeypatch, cli, snapshot):
    _no_work(monkeypatch)
    make, message = THRESHOLDS[kind]
    p = tmp_path / "t.toml"
    make(p)
    before = snapshot(cache)
    v = tmp_path / "v.json"
    rc, _, err = cli(["check", "--thresholds", p, "--no-baselines", "--cache-dir", cache, "--json", v])
    line = one_line_error(err, "check")
    assert rc == 2 and f"thresholds file {str(p)!r}" in line and re.search(message, line), err
    assert len(line) < 400
    assert json.loads(v.read_text())["passed"] is False
    assert snapshot(cache) == before


# -- cache entries that cannot be read are rendered again -------------------------------------------------


def _huge(p: Path, text: str) -> None:
    p.unlink()
    p.write_text(text)


ENTRY_FILES = {
    "meta-fifo": ("meta.json", fifo, "meta.json is a FIFO, not a regular file"),
    "meta-dev-zero": ("meta.json", dev_zero, "meta.json is a character device"),
    "meta-folder": ("meta.json", lambda p: (p.unlink(), p.mkdir()), "meta.json is a folder"),
    "meta-nested": ("meta.json", lambda p: _huge(p, DEEP_JSON), "meta.json nests 200000 levels deep"),
    "meta-big-int": (
        "meta.json",
        lambda p: _huge(p, '{"spp": ' + "4" * 100_000 + "}"),
        "meta.json holds an integer of 100000 digits",
    ),
    "exr-fifo": ("reflection.exr", fifo, "reflection.exr is a FIFO, not a regular file"),
    "exr-dev-zero": ("color.exr", dev_zero, "color.exr is a character device"),
    "exr-folder": ("oracle.exr", lambda p: (p.unlink(), p.mkdir()), "oracle.exr is a folder"),
    "png-folder": ("full.png", lambda p: (p.unlink(), p.mkdir()), "full.png is a folder"),
}


def _references(cache, cli, monkeypatch, entry):
    monkeypatch.setattr(render, "render_entry", fake_render(entry))
    return cli(["references", "--scenes", "cylinder", *RES, "--no-progress", "--cache-dir", cache])


@pytest.mark.parametrize("kind", list(ENTRY_FILES))
def test_an_entry_file_that_cannot_be_read_is_rendered_again(kind, fixture_entry, cache, caplog, monkeypatch, cli):
    name, damage, message = ENTRY_FILES[kind]
    entry = entry_of(cache)
    damage(entry / name)
    rc, out, err = _references(cache, cli, monkeypatch, fixture_entry)
    assert rc == 0, err
    warn = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(f"cache entry {entry} is corrupt: {message}" in w and "rendering it again" in w for w in warn), warn
    R.load_entry(entry)  # complete, verified, regular files again
    assert sorted(p.name for p in cache.iterdir()) == [entry.name]  # no .tmp-* left behind


def test_a_dangling_symlink_entry_is_rendered_again(fixture_entry, cache, caplog, monkeypatch, cli):
    entry = entry_of(cache)
    shutil.rmtree(entry)
    entry.symlink_to(cache / "gone")
    rc, _, err = _references(cache, cli, monkeypatch, fixture_entry)
    assert rc == 0, err
    warn = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(f"cache entry {entry} is a dangling symbolic link; rendering it again" in w for w in warn), warn
    assert entry.is_dir() and not entry.is_symlink()
    R.load_entry(entry)
    assert sorted(p.name for p in cache.iterdir()) == [entry.name]


def test_an_entry_that_is_a_file_is_rendered_again(fixture_entry, cache, caplog, monkeypatch, cli):
    entry = entry_of(cache)
    shutil.rmtree(entry)
    entry.write_text("not an entry")
    rc, _, err = _references(cache, cli, monkeypatch, fixture_entry)
    assert rc == 0, err
    warn = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(f"cache entry {entry} is not a folder; rendering it again" in w for w in warn), warn
    R.load_entry(entry)
    assert sorted(p.name for p in cache.iterdir()) == [entry.name]


def test_an_entry_linked_to_another_is_rendered_again_and_the_other_kept(
    fixture_entry, cache, caplog, monkeypatch, cli, snapshot
):
    entry = entry_of(cache)
    monkeypatch.setattr(render, "render_entry", fake_render(fixture_entry))
    other_cache = cache.parent / "other"
    assert (
        cli(["references", "--scenes", "cylinder", *RES, "--seed", "5", "--no-progress", "--cache-dir", other_cache]).rc
        == 0
    )
    other = entry_of(other_cache)
    shutil.rmtree(entry)
    entry.symlink_to(other)
    before = snapshot(other_cache)
    rc, _, err = _references(cache, cli, monkeypatch, fixture_entry)
    assert rc == 0, err
    warn = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(f"cache entry {entry} is corrupt" in w and "rendering it again" in w for w in warn), warn
    assert entry.is_dir() and not entry.is_symlink()
    R.load_entry(entry)
    assert sorted(p.name for p in cache.iterdir()) == [entry.name]  # neither a .tmp-* folder nor link left
    assert snapshot(other_cache) == before  # the entry it pointed to is untouched


# -- scene files ------------------------------------------------------------------------------------------


def _alpha_exr(path: Path, worst: float) -> None:
    """A 4x4 float alpha texture, all 0.2 but one texel ``worst``."""
    import mitsuba as mi

    a = np.full((4, 4, 1), 0.2, np.float32)
    a[2, 1] = worst
    mi.Bitmap(a).write(str(path))


def _scene(tmp_path, text) -> Path:
    p = tmp_path / "s.xml"
    p.write_text(text)
    return p


SCENES = {
    "fov-nan": (
        lambda d: _scene(
            d, GLOSSY_SCENE.replace('name="fov" value="60"', 'name="fov" value="nan"').replace("{extra}", "")
        ),
        r"the sensor is invalid \(camera\.fov_x must be in \(0, 180\) degrees, got nan\)",
    ),
    "alpha-negative": (
        lambda d: _scene(d, GLOSSY_SCENE.replace('value="0.1"', 'value="-0.5"').replace("{extra}", "")),
        r"BSDF 'RoughConductor' .*has alpha\.value = -0\.5; a GGX alpha must be a finite number in \[0, 1\]",
    ),
    "alpha-inf": (
        lambda d: _scene(d, GLOSSY_SCENE.replace('value="0.1"', 'value="inf"').replace("{extra}", "")),
        r"has alpha\.value = inf; a GGX alpha must be a finite number in \[0, 1\]",
    ),
    "alpha-above-1": (
        lambda d: _scene(
            d,
            GLOSSY_SCENE.replace(
                "{extra}",
                '<shape type="sphere"><bsdf type="roughplastic" id="shiny"><float name="alpha" value="1.5"/></bsdf></shape>',
            ),
        ),
        r"BSDF 'shiny' has alpha = 1\.5",
    ),
    "alpha-texel-above-1": (
        lambda d: (
            _alpha_exr(d / "a.exr", 1.5),
            _scene(
                d,
                GLOSSY_SCENE.replace(
                    '<float name="alpha" value="0.1"/>',
                    '<texture type="bitmap" name="alpha"><string name="filename" value="a.exr"/>'
                    '<boolean name="raw" value="true"/></texture>',
                ).replace("{extra}", ""),
            ),
        )[1],
        r"has alpha\.data = 1\.5; a GGX alpha must be a finite number in \[0, 1\]",
    ),
    "mesh-fifo": (
        lambda d: (
            fifo(d / "m.obj"),
            _scene(
                d, GLOSSY_SCENE.replace("{extra}", '<shape type="obj"><string name="filename" value="m.obj"/></shape>')
            ),
        )[1],
        r"'m\.obj' \(.*m\.obj\) is not a regular file",
    ),
    "file-fifo": (lambda d: fifo(d / "s.xml"), r"scene file .*s\.xml is not a regular file"),
}


@pytest.mark.parametrize("kind", list(SCENES))
def test_scene_file_values_are_validated_like_cli_values(kind, tmp_path, cli):
    make, message = SCENES[kind]
    p = make(tmp_path)
    cache = tmp_path / "cache"
    rc, _, err = cli(["references", "--scene-file", p, "--resolution", "8x6", "--spp", "1", "--cache-dir", cache])
    line = one_line_error(err, "references")
    assert rc == 2 and f"scene file {p}" in line and re.search(message, line), err
    assert not cache.exists() or not any(cache.iterdir())  # nothing cached


def test_roughness_rejects_what_scene_files_may_not_hold(cli, tmp_path):
    for bad in ("-0.5", "inf", "nan", "1.5"):
        rc, _, err = cli(["references", "--scenes", "cylinder", "--roughness", bad, "--cache-dir", tmp_path])
        assert rc == 2 and "roughness" in err, err


# -- compare --external -----------------------------------------------------------------------------------


@pytest.fixture
def external(tmp_path) -> Path:
    d = tmp_path / "ext" / "cylinder_r0.1"
    d.mkdir(parents=True)
    (d / "radiance.exr").write_bytes(exr_bytes(rgb(np.full((12, 12, 3), 0.25, np.float32))))
    (d / "timings.json").write_text('{"total_ms": 1.5}')
    return d


def _uint_exr(p: Path) -> None:
    import mitsuba as mi

    mi.Bitmap(np.full((12, 12, 3), 3, np.uint32), mi.Bitmap.PixelFormat.RGB).write(str(p))


def _truncate(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) - 40])


EXTERNAL = {
    "radiance-fifo": ("radiance.exr", fifo, "is a FIFO, not a regular file"),
    "radiance-dev-zero": ("radiance.exr", dev_zero, "is a character device, not a regular file"),
    "radiance-uint": ("radiance.exr", _uint_exr, r"channels B, G, R are UINT; only float \(HALF or FLOAT\) channels"),
    "radiance-truncated": ("radiance.exr", _truncate, r"cannot be read as OpenEXR: the file is cut short"),
    "radiance-header-cut": ("radiance.exr", lambda p: p.write_bytes(p.read_bytes()[:300]), "the header"),
    "coverage-fifo": ("coverage.exr", fifo, "is a FIFO, not a regular file"),
    "timings-fifo": ("timings.json", fifo, "is a FIFO, not a regular file"),
    "timings-dev-zero": ("timings.json", dev_zero, "is a character device"),
    "timings-nested": ("timings.json", lambda p: p.write_text(DEEP_JSON), "nests 200000 levels deep"),
    "timings-big-int": ("timings.json", lambda p: p.write_text(BIG_INT_JSON), "holds an integer of 100000 digits"),
    "timings-5000-digits": (
        "timings.json",
        lambda p: p.write_text('{"total_ms": ' + "5" * 5_000 + "}"),
        "holds an integer of 5000 digits",
    ),
    "timings-negative": ("timings.json", lambda p: p.write_text('{"total_ms": -5}'), r"total_ms = -5 is not a finite"),
    "timings-nan": ("timings.json", lambda p: p.write_text('{"total_ms": NaN}'), r"total_ms = nan is not a finite"),
}


@pytest.mark.parametrize("kind", list(EXTERNAL))
def test_bad_external_files_are_one_line_naming_the_file(kind, external, cache, tmp_path, cli, snapshot):
    name, damage, message = EXTERNAL[kind]
    target = external / name
    damage(target)
    out = tmp_path / "out"
    before = snapshot(cache)
    argv = ["compare", "--scenes", "cylinder", *RES, "--roughness", "0.1", "--methods", "none", "--runs", "1"]
    rc, _, err = cli([*argv, "--external", f"ext={external.parent}", "--cache-dir", cache, "--out", out])
    line = one_line_error(err, "compare")
    assert rc == 2 and str(target) in line and re.search(message, line), err
    assert "MemoryStream" not in err and len(line) < 400
    assert not out.exists() and snapshot(cache) == before


def test_the_external_fixture_itself_is_scored(external, cache, tmp_path, cli):
    out = tmp_path / "out"
    argv = ["compare", "--scenes", "cylinder", *RES, "--roughness", "0.1", "--methods", "none", "--runs", "1"]
    rc, _, err = cli([*argv, "--external", f"ext={external.parent}", "--cache-dir", cache, "--out", out])
    assert rc == 0, err
    (res,) = json.loads((out / "results.json").read_text())["results"]
    assert res["time_ms"]["total"] == 1.5


# -- plugin timings ---------------------------------------------------------------------------------------

PLUGIN = """
import dataclasses
import numpy as np
from ssct import Reflection

@dataclasses.dataclass(frozen=True)
class S:
    pass

def timed(value):
    def f(frame, settings: S):
        r = frame.reflective
        return Reflection(np.zeros(frame.color.shape, np.float32), r.astype(np.float32), {"trace": value})
    return f

negative = timed(-5.0)
nan = timed(float("nan"))
text = timed("fast")
"""


@pytest.mark.parametrize(
    "name,message", [("negative", r"\['trace'\] = -5\.0"), ("nan", r"\['trace'\] = nan"), ("text", r"'fast'")]
)
def test_plugin_timings_must_be_finite_and_not_negative(name, message, cache, tmp_path, monkeypatch, cli, snapshot):
    (tmp_path / "timedplug.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    out.mkdir()
    (out / "SENTINEL").write_text("keep")
    cache_before = snapshot(cache)
    argv = ["compare", "--scenes", "cylinder", *RES, "--roughness", "0.1", "--no-sweep", "--runs", "1"]
    rc, _, err = cli([*argv, "--methods", f"sslr,timedplug:{name}", "--cache-dir", cache, "--out", out])
    line = one_line_error(err, "compare")
    assert rc == 2 and f"timedplug:{name}" in line and re.search(message, line), err
    assert "not a finite number of milliseconds >= 0" in line
    # the other methods' results are still written (a plugin never costs them), the plugin's listed as failed
    doc = json.loads((out / "results.json").read_text())
    assert {r["method"] for r in doc["results"]} == {"sslr"}
    assert [f["method"] for f in doc["failed"]] == [f"timedplug:{name}"]
    assert (out / "SENTINEL").read_text() == "keep"
    assert snapshot(cache) == cache_before  # the cache is read, never written


# -- baselines ---------------------------------------------------------------------------------------------


def _npz(p: Path, radiance, coverage, meta="{}") -> Path:
    np.savez(p, radiance=radiance, coverage=coverage, meta=np.array(meta))
    return p


BASELINES = {
    "string-dtype": (
        lambda p: _npz(p, np.full((4, 4, 3), "x"), np.zeros((4, 4), np.float32)),
        r"radiance has dtype <U1, not a real float",
    ),
    "complex-dtype": (
        lambda p: _npz(p, np.zeros((4, 4, 3), np.complex64) + 1j, np.zeros((4, 4), np.float32)),
        r"radiance has dtype complex64, not a real float",
    ),
    "int-coverage": (
        lambda p: _npz(p, np.zeros((4, 4, 3), np.float32), np.zeros((4, 4), np.int64)),
        r"coverage has dtype int64, not a real float",
    ),
    "meta-nested": (
        lambda p: _npz(p, np.zeros((4, 4, 3), np.float32), np.zeros((4, 4), np.float32), "[" * 10_000 + "]" * 10_000),
        r"meta nests 10000 levels deep",
    ),
    "meta-not-text": (
        lambda p: _npz(p, np.zeros((4, 4, 3), np.float32), np.zeros((4, 4), np.float32), 5),
        r"meta is not one JSON string",
    ),
    "fifo": (fifo, r"is a FIFO, not a regular file"),
    "dev-zero": (dev_zero, r"is a character device, not a regular file"),
}


@pytest.mark.parametrize("kind", list(BASELINES))
def test_a_baseline_of_the_wrong_kind_is_one_harness_error(kind, tmp_path):
    from harness.suites import gate

    make, message = BASELINES[kind]
    p = tmp_path / "cylinder_sslr.npz"
    make(p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning, no other warning
        with pytest.raises(HarnessError, match=rf"^baseline {re.escape(repr(str(p)))} .*{message}"):
            gate.load_baseline(p)


def test_a_good_baseline_still_loads(tmp_path):
    from harness.suites import gate

    p = tmp_path / "b.npz"
    gate.save_baseline(p, np.ones((4, 4, 3), np.float32), np.ones((4, 4), np.float32), {"resolution": [4, 4]})
    r, c, meta = gate.load_baseline(p)
    assert r.shape == (4, 4, 3) and c.dtype == np.float32 and meta["resolution"] == [4, 4]


# -- reports ----------------------------------------------------------------------------------------------


def test_a_fifo_in_a_reports_folder_does_not_block_the_hub(tmp_path):
    from harness.report.common import is_hub
    from harness.report.hub import write_hub

    root = tmp_path / "reports"
    (root / "compare").mkdir(parents=True)
    fifo(root / "compare" / "results.json")
    fifo(root / "index.html")
    assert is_hub(root / "index.html") is False
    (root / "index.html").unlink()
    html = write_hub(root).read_text()  # the FIFO results.json is skipped, not waited on
    assert "<html" in html.lower()
