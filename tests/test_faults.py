"""The fault suite: corrupt caches, bad references, kills, read-only and full disks,
broken threshold files, unbounded values, duplicates, interrupts.

For every case: the exit status, the message, and that the cache and ``--out`` hold exactly what
they held before (byte for byte, same files), or a complete new entry that verifies. Tests run as
root, so read-only and full file systems are injected (``harness.io.atomic._probe`` for the
pre-flight probe, ``harness.io.atomic.write_file`` for the writes) rather than mounted.
A render is only done where it is the point; everything else reuses one fixture entry
(cylinder, 12x12, 4 spp) or feeds a finished render back in place of ``render.render_entry``.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import GLOSSY_SCENE

from harness.errors import HarnessError
from harness.frames import cache as R
from harness.frames import render
from harness.frames.entry import meta_digest
from harness.io import atomic
from harness.io.exr import exr_bytes

RES = ["--resolution", "12x12", "--spp", "4"]
pytestmark = pytest.mark.usefixtures("own_default_cache")


# -- helpers -------------------------------------------------------------------------------------------


def one_line_error(err: str, command: str) -> str:
    """The error line of a failed run; there must be exactly one and no traceback."""
    assert "Traceback" not in err, err
    lines = [l for l in err.splitlines() if l.startswith(f"ssct-harness {command}: ")]
    assert len(lines) == 1, err
    return lines[0]


def entry_of(cache: Path) -> Path:
    (e,) = [p for p in cache.iterdir() if not p.name.startswith(".")]
    return e


@pytest.fixture
def out(tmp_path) -> Path:
    """An --out folder holding an earlier report and things that are not part of it."""
    o = tmp_path / "out"
    o.mkdir()
    for name in ("index.html", "results.json", "SENTINEL"):
        (o / name).write_text(f"earlier {name}\n")
    (o / "bench").mkdir()
    (o / "bench" / "bench.json").write_text("{}\n")
    return o


def flip(path: Path, offset: int) -> None:
    b = bytearray(path.read_bytes())
    b[offset % len(b)] ^= 0x40
    path.write_bytes(bytes(b))


def fake_render(entry: Path):
    """A `render.render_entry` that returns the fixture entry's images (so an entry write costs no render)."""
    frame, refs = R.load_entry(entry)
    images = {k: getattr(refs, k) for k in (*render.LOBE_IMAGES, "full")}

    def _render(scene, width, height, roughness, spp, seed, progress):
        return frame, dict(images), refs.f0, {"render_seconds": {"total": 0.0}}

    return _render


def cylinder():
    import scenes

    return scenes.get_scene("cylinder")


def get(cache, **kw):
    return R.get_references(cylinder(), 12, 12, 0.1, spp=4, seed=0, cache_dir=cache, progress=False, **kw)


# -- 1. cache integrity -------------------------------------------------------------------------------


def damaged_copy(entry: Path, dest: Path) -> Path:
    """A copy of ``entry`` under ``dest`` with the same (keyed) name."""
    shutil.copytree(entry, dest / entry.name)
    return dest / entry.name


@pytest.mark.parametrize("name", list(R.ENTRY_FILES) + ["meta.json"])
def test_a_byte_flip_in_any_file_is_caught_naming_the_entry_and_file(fixture_entry, tmp_path, name):
    size = (fixture_entry / name).stat().st_size
    for offset in (7, size // 2, size - 3):  # header, body, tail
        e = damaged_copy(fixture_entry, tmp_path / f"at-{offset}")
        flip(e / name, offset)
        with pytest.raises(R.CorruptEntry) as info:
            R.load_entry(e)
        msg = str(info.value)
        assert msg.startswith(f"cache entry {e} ") and name in msg and "--force" not in msg, msg


def test_random_byte_flips_never_load(fixture_entry, tmp_path):
    """The issue's probe: XOR 0x40 into random bytes of random files; 104 of 120 loaded before."""
    rng = np.random.default_rng(16)
    names = list(R.ENTRY_FILES) + ["meta.json"]
    for i in range(60):
        name = names[rng.integers(len(names))]
        e = damaged_copy(fixture_entry, tmp_path / f"flip-{i}")
        flip(e / name, int(rng.integers(1 << 30)))
        with pytest.raises(R.CorruptEntry, match=re.escape(name)):
            R.load_entry(e)
        shutil.rmtree(e.parent)


def _rewrite_meta(entry: Path, change) -> None:
    """Edit meta.json and re-seal it (a consistent forgery: only the cross-checks can catch it)."""
    meta = json.loads((entry / "meta.json").read_text())
    change(meta)
    meta["meta_sha256"] = meta_digest(meta)
    (entry / "meta.json").write_text(json.dumps(meta))


def test_meta_edits_are_caught(fixture_entry, tmp_path):
    e = damaged_copy(fixture_entry, tmp_path / "fov")
    meta = json.loads((e / "meta.json").read_text())
    meta["camera"]["fov_x"] = meta["camera"]["fov_x"] * 1.5  # the edit: 0.6988 -> 0.8516
    (e / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(R.CorruptEntry, match=r"meta\.json does not match its own sha256"):
        R.load_entry(e)
    # re-sealed edits: the key, the request and the sizes are cross-checked
    e = damaged_copy(fixture_entry, tmp_path / "key")
    _rewrite_meta(e, lambda m: m.update(key="0" * 24))
    with pytest.raises(R.CorruptEntry, match=r"key '0+' does not match the entry's name"):
        R.load_entry(e)
    e = damaged_copy(fixture_entry, tmp_path / "spp")
    _rewrite_meta(e, lambda m: m.update(spp=8))
    with pytest.raises(R.CorruptEntry, match=r"spp = 8, expected 4"):
        R.load_entry(e, {"spp": 4})
    e = damaged_copy(fixture_entry, tmp_path / "cam")
    _rewrite_meta(e, lambda m: m["camera"].update(width=13))
    with pytest.raises(R.CorruptEntry, match=r"camera is 13x12, entry is 12x12"):
        R.load_entry(e)


@pytest.mark.parametrize(
    "edit",
    [
        lambda c: c.update(fov_x=c["fov_x"] * 1.5),  # the edit, re-sealed
        lambda c: c.update(near=c["near"] * 2),
        lambda c: c["world_to_view"][0].__setitem__(3, c["world_to_view"][0][3] + 0.25),
    ],
)
def test_a_resealed_entry_with_another_camera_is_rendered_again(cache, caplog, cli, edit):
    """The key covers the scene, camera included, but meta.json can be re-signed: the camera an
    entry holds is checked against the one its scene defines, and an entry that fails is rendered
    again (a warning naming it), never scored with the edited camera."""
    entry = entry_of(cache)
    good = json.loads((entry / "meta.json").read_text())["camera"]
    _rewrite_meta(entry, lambda m: edit(m["camera"]))
    rc, _, err = cli(["references", "--scenes", "cylinder", *RES, "--no-progress", "--cache-dir", cache])
    assert rc == 0, err
    warn = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(f"cache entry {entry} is corrupt: its camera" in w and "rendering it again" in w for w in warn), warn
    assert json.loads((entry / "meta.json").read_text())["camera"] == good


def test_a_wrong_size_exr_names_the_entry(fixture_entry, tmp_path):
    e = damaged_copy(fixture_entry, tmp_path / "size")
    small = exr_bytes(
        {"R": np.zeros((6, 6), np.float32), "G": np.zeros((6, 6), np.float32), "B": np.zeros((6, 6), np.float32)}
    )
    (e / "reflection.exr").write_bytes(small)
    _rewrite_meta(e, lambda m: m["files"].update({"reflection.exr": hashlib.sha256(small).hexdigest()}))
    with pytest.raises(R.CorruptEntry, match=rf"cache entry {re.escape(str(e))} is corrupt: reflection\.exr is 6x6"):
        R.load_entry(e)


def test_an_old_format_entry_is_refused_cleanly(fixture_entry, tmp_path):
    e = damaged_copy(fixture_entry, tmp_path / "old")
    meta = json.loads((e / "meta.json").read_text())
    for k in ("files", "meta_sha256"):
        meta.pop(k)
    meta["references_version"] = "references-1"
    (e / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(R.CorruptEntry, match=r"has format 'references-1'"):
        R.load_entry(e)


@pytest.mark.slow
def test_a_corrupt_entry_is_rendered_again_and_replaced(cache, caplog, cli):
    entry = entry_of(cache)
    flip(entry / "reflection.exr", 1500)
    rc, _, err = cli(["references", "--scenes", "cylinder", *RES, "--no-progress", "--cache-dir", cache])
    assert rc == 0, err
    warn = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(
        f"cache entry {entry} is corrupt: reflection.exr does not match its sha256" in w and "rendering it again" in w
        for w in warn
    ), warn
    R.load_entry(entry)  # complete and verified
    assert sorted(p.name for p in cache.iterdir()) == [entry.name]  # no temporary folder left


# -- check: a corrupt cache is never a regression ------------------------------------------------------


def thresholds_text(**ci) -> str:
    c = {"scenes": '["cylinder"]', "methods": '["sslr"]', "resolution": "[12, 12]", "roughness": "0.1", "spp": "4"} | ci
    return (
        "[ci]\n"
        + "".join(f"{k} = {v}\n" for k, v in c.items())
        + "[cylinder.sslr]\nrelmse = { max = 1e6 }\nflip_hdr = { max = 1 }\nflip_ldr = { max = 1 }\n"
        "delta_e_itp = { max = 1e4 }\nssim = { min = -1 }\npsnr = { min = 0 }\ncoverage = { min = 0 }\n"
        "nonfinite = { max = 0 }\n"
    )


@pytest.fixture
def loose(tmp_path) -> Path:
    p = tmp_path / "loose.toml"
    p.write_text(thresholds_text())
    return p


@pytest.mark.slow
def test_check_on_a_corrupt_cache_is_not_a_regression(cache, loose, tmp_path, monkeypatch, cli, snapshot):
    argv = ["check", "--thresholds", loose, "--no-baselines", "--cache-dir", cache, "--json", tmp_path / "v.json"]
    rc, _, err = cli(argv)
    assert rc == 0, err
    entry = entry_of(cache)
    # corrupt, and the cache cannot take the new render: exit 2 naming the cache, never 1
    flip(entry / "oracle.exr", 900)
    before = snapshot(cache)

    monkeypatch.setattr(atomic, "_probe", _refuse(cache))
    rc, _, err = cli(argv)
    line = one_line_error(err, "check")
    assert rc == 2 and f"cache folder {str(cache)!r} is not writable" in line and "(EROFS)" in line, err
    assert snapshot(cache) == before
    assert json.loads((tmp_path / "v.json").read_text())["passed"] is False
    # writable again: rendered again, and the check passes
    monkeypatch.undo()
    monkeypatch.setenv("SSCT_CACHE_DIR", str(tmp_path / "default-cache"))
    rc, _, err = cli(argv)
    assert rc == 0, err
    R.load_entry(entry)


# -- 2, 3. references are validated before they are cached --------------------------------------------

# test_bad_input's glossy scene file with the emitter's radiance as a parameter
_SCENE = GLOSSY_SCENE.replace('<rgb name="intensity" value="10"/>', '<rgb name="intensity" value="{I}"/>')
assert "{I}" in _SCENE


@pytest.mark.slow
@pytest.mark.parametrize("intensity,what", [("1e39", r"NaN or Inf"), ("-10", r"negative"), ("1e30", r"above 1e\+15")])
def test_a_bad_emitter_fails_naming_scene_buffer_and_pixels_and_caches_nothing(intensity, what, tmp_path, cli):
    f = tmp_path / "emitter.xml"
    f.write_text(_SCENE.replace("{I}", intensity).replace("{extra}", ""))
    cache = tmp_path / "c"
    for command in (
        ["references", "--no-progress"],
        ["compare", "--methods", "sslr", "--no-sweep", "--runs", "1", "--scenes", "none", "--out", tmp_path / "o"],
    ):
        rc, _, err = cli([*command, "--scene-file", f, *RES, "--cache-dir", cache])
        line = one_line_error(err, command[0])
        assert rc == 2, err
        assert re.search(
            rf"scene emitter: the (color|full|reflection\w*|oracle|specular_albedo) buffer is invalid "
            rf"\(\d+ of 144 pixels are {what}",
            line,
        ), line
        assert "nothing was cached" in line
        assert not [p for p in cache.iterdir()] if cache.exists() else True
        assert not (tmp_path / "o").exists()


def test_validate_buffer_counts_pixels():
    a = np.ones((4, 5, 3), np.float32)
    render.validate_buffer("s", "reflection", a)
    a[0, 0, 1] = np.inf
    a[1, 1, :] = -1
    a[2, 2, 0] = 2e15
    with pytest.raises(
        HarnessError,
        match=r"^scene s: the reflection buffer is invalid \(1 of 20 pixels are NaN or "
        r"Inf; 1 of 20 pixels are negative; 1 of 20 pixels are above 1e\+15\)",
    ):
        render.validate_buffer("s", "reflection", a)


def test_a_nan_transform_is_an_error(tmp_path, cli):
    f = tmp_path / "nan.xml"
    f.write_text(
        _SCENE.replace("{I}", "10").replace(
            "{extra}",
            '<shape type="sphere" id="ball"><transform name="to_world"><translate x="nan" y="0" z="0"/>'
            '</transform><bsdf type="diffuse"/></shape>',
        )
    )
    rc, _, err = cli(
        [
            "references",
            "--no-progress",
            "--scene-file",
            f,
            "--resolution",
            "8x6",
            "--spp",
            "4",
            "--cache-dir",
            tmp_path / "c",
        ]
    )
    assert rc == 2 and "'ball' has a non-finite transform or vertices" in one_line_error(err, "references")
    assert not (tmp_path / "c").exists()


# -- kills at each step of the entry write -------------------------------------------------------------


class Killed(BaseException):
    """Stands for SIGKILL/SIGINT arriving at one step (BaseException: nothing catches it)."""


def kill_set_write_at(m, what: str, i: int, hard: bool) -> None:
    """Make the next :func:`harness.io.atomic.write_set` die at one step: the ``i``-th file write
    (``what`` "write", from 0), the carry of the folder's other files ("carry") or the swap
    ("swap"). ``hard``: as a SIGKILL, which leaves the temporary set behind (no clean-up runs).
    ``m`` is a monkeypatch context."""
    calls = {"n": 0}
    real_write, real_carry = atomic.write_file, atomic._carry

    def write_file(path, data):
        if what == "write" and calls["n"] == i:
            raise Killed(str(path))
        calls["n"] += 1
        real_write(path, data)

    def carry(src, dst):
        if what == "carry":
            raise Killed(str(src))
        real_carry(src, dst)

    def swap(a, b):
        raise Killed("swap")

    m.setattr(atomic, "write_file", write_file)
    m.setattr(atomic, "_carry", carry)
    if what == "swap":
        m.setattr(atomic, "exchange", swap)
    if hard:
        m.setattr(atomic.shutil, "rmtree", lambda *a, **k: None)


def kill_at(monkeypatch, step: int, *, hard: bool):
    """Raise Killed at the `step`-th file write of an entry; `hard`: no cleanup runs (SIGKILL)."""
    calls = {"n": 0}
    real = atomic.write_file

    def write_file(path, data):
        if calls["n"] == step:
            raise Killed(str(path))
        calls["n"] += 1
        real(path, data)

    monkeypatch.setattr(atomic, "write_file", write_file)
    if hard:
        monkeypatch.setattr(R.shutil, "rmtree", lambda *a, **k: None)


STEPS = len(R.ENTRY_FILES) + 1  # every file, then meta.json


@pytest.mark.parametrize("hard", [False, True], ids=["interrupt", "sigkill"])
@pytest.mark.parametrize("replace", [False, True], ids=["new-entry", "replacing"])
def test_a_kill_at_any_step_of_the_entry_write_leaves_the_cache_as_it_was(
    fixture_entry, tmp_path, monkeypatch, replace, hard, snapshot
):
    monkeypatch.setattr(render, "render_entry", fake_render(fixture_entry))
    for step in list(range(STEPS)) + ["swap"]:
        cache = tmp_path / f"c-{step}"
        if replace:
            shutil.copytree(fixture_entry.parent, cache)
        else:
            cache.mkdir()
        before = snapshot(cache)
        with monkeypatch.context() as m:
            if step == "swap":

                def boom(*a):
                    raise Killed("swap")

                m.setattr(atomic, "exchange", boom)
                m.setattr(R.os, "rename", boom)
                if hard:
                    m.setattr(R.shutil, "rmtree", lambda *a, **k: None)
            else:
                kill_at(m, step, hard=hard)
            with pytest.raises(Killed):
                get(cache, force=replace)
        left = {k: v for k, v in snapshot(cache).items() if "/.tmp-" not in k}
        tmp = [p for p in cache.iterdir() if p.name.startswith(".tmp-")]
        assert len(tmp) == (1 if hard else 0), (step, tmp)
        left[str(cache)] = [n for n in left[str(cache)] if not n.startswith(".tmp-")]
        assert left == before, step
        # the next run ignores what a killed one left and makes a complete entry
        frame, refs = get(cache)
        R.load_entry(refs.meta["cache_path"])


@pytest.mark.parametrize("errno_", [errno.ENOSPC, errno.EROFS, errno.EIO])
def test_a_failing_disk_during_the_entry_write_exits_2_and_leaves_the_cache(
    fixture_entry, tmp_path, monkeypatch, errno_, cli, snapshot
):
    monkeypatch.setattr(render, "render_entry", fake_render(fixture_entry))
    cache = tmp_path / "c"
    shutil.copytree(fixture_entry.parent, cache)
    before = snapshot(cache)
    real = atomic.write_file

    def write_file(path, data):
        if Path(path).name == "oracle.exr":
            raise atomic.with_path(OSError(errno_, os.strerror(errno_)), path)
        real(path, data)

    monkeypatch.setattr(atomic, "write_file", write_file)
    rc, _, err = cli(["references", "--scenes", "cylinder", *RES, "--no-progress", "--force", "--cache-dir", cache])
    line = one_line_error(err, "references")
    assert rc == 2 and "oracle.exr" in line and f"({errno.errorcode[errno_]})" in line, err
    assert snapshot(cache) == before


def test_a_read_only_cache_refuses_before_rendering_but_serves_what_it_has(cache, tmp_path, monkeypatch, cli, snapshot):
    def read_only(folder):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(folder))

    monkeypatch.setattr(atomic, "_probe", read_only)

    def no_render(*a, **k):
        raise AssertionError("rendered although the cache cannot take the entry")

    monkeypatch.setattr(render, "render_entry", no_render)
    before = snapshot(cache)
    # cached: read-only is fine
    rc, _, err = cli(["references", "--scenes", "cylinder", *RES, "--no-progress", "--cache-dir", cache])
    assert rc == 0, err
    # a new entry: refused before rendering, one line naming the folder and the cause
    rc, _, err = cli(
        [
            "references",
            "--scenes",
            "cylinder",
            "--resolution",
            "12x12",
            "--spp",
            "5",
            "--no-progress",
            "--cache-dir",
            cache,
        ]
    )
    line = one_line_error(err, "references")
    assert rc == 2 and f"cache folder {str(cache)!r} is not writable" in line and "Read-only file system" in line
    assert snapshot(cache) == before


@pytest.mark.parametrize("layout", ["is-a-file", "under-a-file"])
def test_cache_dir_that_is_or_lies_under_a_file(tmp_path, layout, cli):
    f = tmp_path / "file"
    f.write_text("x\n")
    cache = f if layout == "is-a-file" else f / "cache"
    for argv in (
        ["references", "--scenes", "cylinder", *RES, "--no-progress"],
        ["compare", "--scenes", "cylinder", *RES, "--roughness", "0.1", "--methods", "sslr", "--out", tmp_path / "o"],
    ):
        rc, _, err = cli([*argv, "--cache-dir", cache])
        line = one_line_error(err, argv[0])
        assert rc == 2 and repr(str(cache)) in line, err
        assert ("exists and is not a folder" if layout == "is-a-file" else "is a file, not a folder (ENOTDIR)") in line
        assert f.read_text() == "x\n" and not (tmp_path / "o").exists()


# -- 4. reports are written as a set ------------------------------------------------------------------

FILES = {"results.json": "new results\n", "index.html": "new index\n"}


@pytest.mark.parametrize("hard", [False, True], ids=["interrupt", "sigkill"])
def test_a_kill_at_any_step_of_the_report_write_leaves_the_old_report(out, tmp_path, monkeypatch, hard, snapshot):
    steps = [("write", i) for i in range(len(FILES))] + [("carry", 0), ("swap", 0)]
    for what, i in steps:
        before = snapshot(out)
        with monkeypatch.context() as m:
            kill_set_write_at(m, what, i, hard)
            with pytest.raises(Killed):
                atomic.write_set(out, FILES)
        assert snapshot(out) == before, (what, i)
        leftovers = [p for p in out.parent.iterdir() if p.name.startswith(".out.set-")]
        assert len(leftovers) == (1 if hard else 0)
        for p in leftovers:
            shutil.rmtree(p)
    # and a write that completes swaps in the whole set, keeping what is not part of it
    atomic.write_set(out, FILES)
    assert (out / "results.json").read_text() == "new results\n" and (out / "index.html").read_text() == "new index\n"
    assert (out / "SENTINEL").read_text() == "earlier SENTINEL\n" and (out / "bench" / "bench.json").exists()
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"]


def test_a_new_report_folder_is_created_whole(tmp_path):
    atomic.write_set(tmp_path / "a" / "b", FILES)
    assert sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == ["index.html", "results.json"]
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["b"]


@pytest.mark.slow
def test_compare_with_a_full_out_disk_keeps_the_old_report_and_the_cache(cache, out, monkeypatch, cli, snapshot):
    """The issue's ENOSPC on index.html after results.json was replaced."""
    before = snapshot(out, cache)
    real = atomic.write_file

    def write_file(path, data):
        if Path(path).name == "index.html":
            raise atomic.with_path(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)), path)
        real(path, data)

    monkeypatch.setattr(atomic, "write_file", write_file)
    rc, _, err = cli(
        [
            "compare",
            "--scenes",
            "cylinder",
            *RES,
            "--roughness",
            "0.1",
            "--methods",
            "sslr",
            "--no-sweep",
            "--runs",
            "1",
            "--cache-dir",
            cache,
            "--out",
            out,
        ]
    )
    line = one_line_error(err, "compare")
    assert rc == 2 and "index.html" in line and "No space left on device (ENOSPC)" in line, err
    assert snapshot(out, cache) == before
    assert [p.name for p in out.parent.iterdir() if p.name.startswith(".")] == []


# -- 5. I/O failures: exit 2, one line, before any work ------------------------------------------------


def _refuse(path_prefix: Path):
    def probe(folder):
        if str(folder).startswith(str(path_prefix)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(folder))

    return probe


def _no_work(monkeypatch):
    def nothing(*a, **k):
        raise AssertionError("work started before the pre-flight checks")

    monkeypatch.setattr(render, "render_entry", nothing)
    monkeypatch.setattr(R, "load_entry", nothing)


COMPARE = ["--scenes", "cylinder", *RES, "--roughness", "0.1", "--methods", "sslr", "--no-sweep", "--runs", "1"]


@pytest.mark.parametrize("command", ["compare", "report", "stability", "bench", "temporal"])
def test_a_read_only_out_is_refused_before_any_work(command, out, cache, monkeypatch, cli, snapshot):
    monkeypatch.setattr(atomic, "_probe", _refuse(out.parent))
    _no_work(monkeypatch)
    extra = {
        "compare": COMPARE + ["--cache-dir", cache],
        "report": COMPARE + ["--cache-dir", cache],
        "stability": ["--cases", "res_1x1"],
        "bench": ["--scene", "synthetic:floor_and_wall"],
        "temporal": ["--synthetic"],
    }[command]
    before = snapshot(out, cache)
    rc, _, err = cli([command, *extra, "--out", out])
    line = one_line_error(err, command)
    assert rc == 2 and f"--out {str(out)!r} is not writable" in line and "Read-only file system (EROFS)" in line, err
    assert snapshot(out, cache) == before


def test_an_out_name_over_255_bytes(tmp_path, cache, cli):
    o = tmp_path / ("r" * 256)
    rc, _, err = cli(["compare", *COMPARE, "--cache-dir", cache, "--out", o])
    line = one_line_error(err, "compare")
    assert rc == 2 and "(ENAMETOOLONG)" in line and "rrrr" in line, err
    assert not o.parent.joinpath("cache").joinpath("x").exists()
    # a new folder below an existing one: the pre-flight check names the long component
    rc, _, err = cli(["compare", *COMPARE, "--cache-dir", cache, "--out", tmp_path / "new" / ("r" * 256)])
    line = one_line_error(err, "compare")
    assert rc == 2 and "ENAMETOOLONG" in line, err
    assert not (tmp_path / "new").exists()


def test_check_json_on_a_read_only_folder_is_refused_first(tmp_path, loose, cache, monkeypatch, cli):
    monkeypatch.setattr(atomic, "_probe", _refuse(tmp_path / "ro"))
    _no_work(monkeypatch)
    (tmp_path / "ro").mkdir()
    rc, _, err = cli(
        ["check", "--thresholds", loose, "--no-baselines", "--cache-dir", cache, "--json", tmp_path / "ro" / "v.json"]
    )
    line = one_line_error(err, "check")
    assert rc == 2 and "--json" in line and "(EROFS)" in line, err
    assert list((tmp_path / "ro").iterdir()) == []


@pytest.mark.parametrize(
    "kind,message",
    [
        ("binary", r"is not UTF-8 text"),
        ("folder", r"is a folder"),
        ("max-inf", r"relmse\.max = inf must be a finite number in \[0, 1e\+30\]"),
        ("max-negative", r"flip_ldr\.max = -0\.1 must be a finite number in \[0, 1\]"),
        ("coverage-min-negative", r"coverage\.min = -5 must be a finite number in \[0, 1\]"),
        ("psnr-min-nan", r"psnr\.min = nan must be"),
        ("huge-resolution", r"\[ci\] has an invalid value: resolution 100000x100000 is larger than 4096x4096"),
        ("huge-spp", r"\[ci\] has an invalid value: spp 4294967297 is above the limit 65536"),
        ("duplicate-scene", r"\[ci\] has an invalid value: scenes lists 'cylinder' more than once"),
    ],
)
def test_broken_thresholds_exit_2_with_a_verdict(kind, message, tmp_path, cache, monkeypatch, cli):
    _no_work(monkeypatch)
    p = tmp_path / "t.toml"
    text = thresholds_text()
    if kind == "binary":
        p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    elif kind == "folder":
        p.mkdir()
    else:
        text = {
            "max-inf": text.replace("relmse = { max = 1e6 }", "relmse = { max = inf }"),
            "max-negative": text.replace("flip_ldr = { max = 1 }", "flip_ldr = { max = -0.1 }"),
            "coverage-min-negative": text.replace("coverage = { min = 0 }", "coverage = { min = -5 }"),
            "psnr-min-nan": text.replace("psnr = { min = 0 }", "psnr = { min = nan }"),
            "huge-resolution": thresholds_text(resolution="[100000, 100000]"),
            "huge-spp": thresholds_text(spp="4294967297"),
            "duplicate-scene": thresholds_text(scenes='["cylinder", "cylinder"]'),
        }[kind]
        p.write_text(text)
    v = tmp_path / "v.json"
    rc, _, err = cli(["check", "--thresholds", p, "--no-baselines", "--cache-dir", cache, "--json", v])
    line = one_line_error(err, "check")
    assert rc == 2 and re.search(message, line), err
    doc = json.loads(v.read_text())
    assert doc["passed"] is False and re.search(message, doc["error"])


@pytest.mark.parametrize("flag,value", [("--rtol", "inf"), ("--atol", "nan"), ("--rtol", "-1")])
def test_tolerances_must_be_finite(flag, value, tmp_path, loose, cache, monkeypatch, cli):
    _no_work(monkeypatch)
    rc, _, err = cli(["check", "--thresholds", loose, "--cache-dir", cache, flag, value])
    assert rc == 2 and f"{flag} must be a finite number >= 0" in one_line_error(err, "check")


def test_baseline_update_on_a_read_only_folder_is_refused_first(tmp_path, loose, cache, monkeypatch, cli):
    b = tmp_path / "baselines"
    b.mkdir()
    monkeypatch.setattr(atomic, "_probe", _refuse(b))
    _no_work(monkeypatch)
    rc, _, err = cli(["baseline", "update", "--thresholds", loose, "--cache-dir", cache, "--baselines", b])
    line = one_line_error(err, "baseline")
    assert rc == 2 and f"--baselines {str(b)!r} is not writable" in line and "(EROFS)" in line, err
    assert list(b.iterdir()) == []


def test_an_oserror_inside_a_command_is_one_line_exit_2(monkeypatch, tmp_path, cli):
    from harness.cli.commands import stability

    def boom(args):
        raise OSError(errno.EIO, os.strerror(errno.EIO), str(tmp_path / "x"))

    monkeypatch.setattr(stability, "run", boom)
    rc, _, err = cli(["stability", "--out", tmp_path / "o"])
    assert (
        rc == 2
        and one_line_error(err, "stability")
        == f"ssct-harness stability: error: {str(tmp_path / 'x')!r}: Input/output error (EIO)"
    )


def test_ctrl_c_exits_130_with_one_line(monkeypatch, tmp_path, cli):
    from harness.cli.commands import stability

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(stability, "run", interrupted)
    rc, _, err = cli(["stability", "--out", tmp_path / "o"])
    assert rc == 130 and "interrupted" in one_line_error(err, "stability")


def test_an_internal_error_is_never_exit_1(monkeypatch, tmp_path, cli):
    from harness.cli.commands import stability

    def bug(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(stability, "run", bug)
    rc, _, err = cli(["stability", "--out", tmp_path / "o"])
    assert rc == 2 and "internal error: ZeroDivisionError: a bug" in err


# -- 7. bounds ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv,message",
    [
        (
            ["references", "--scenes", "cylinder", "--resolution", "12x12", "--spp", "4294967297"],
            r"--spp must be at most 65536, got 4294967297",
        ),
        (
            ["compare", "--scenes", "cylinder", "--resolution", "12x12", "--spp", "4294967297"],
            r"--spp must be at most 65536",
        ),
        (["temporal", "--spp", "70000"], r"--spp must be at most 65536"),
        (["compare", "--scenes", "cylinder", "--resolution", "20000x2"], r"has a side above 16384"),
        (["compare", "--scenes", "cylinder", "--runs", "100000"], r"--runs must be at most 1000"),
    ],
)
def test_upper_bounds(argv, message, tmp_path, monkeypatch, cli):
    _no_work(monkeypatch)
    rc, _, err = cli(
        [
            *argv,
            "--out" if argv[0] != "references" else "--no-progress",
            *([tmp_path / "o"] if argv[0] != "references" else []),
            "--cache-dir",
            tmp_path / "c",
        ]
        if argv[0] != "temporal"
        else [*argv, "--out", tmp_path / "o"]
    )
    assert rc == 2 and re.search(message, one_line_error(err, argv[0])), err
    assert not (tmp_path / "o").exists() and not (tmp_path / "c").exists()


# -- 8. duplicates and empty items -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv,message",
    [
        (["check", "--scenes", "cylinder,cylinder"], r"duplicate CI scene 'cylinder' in 'cylinder,cylinder'"),
        (["compare", "--scenes", "cylinder,window,cylinder"], r"duplicate scene 'cylinder'"),
        (["compare", "--scenes", "cylinder", "--roughness", "0.1,0.10"], r"duplicate roughness '0\.1'"),
        (
            ["compare", "--scenes", "cylinder", "--roughness", "0.1,,0.2"],
            r"empty item in the roughness list '0\.1,,0\.2'",
        ),
        (["compare", "--scenes", "cylinder", "--methods", "sslr,"], r"empty item in the method list"),
        (["references", "--scenes", "cylinder,cylinder"], r"duplicate scene 'cylinder'"),
        (["bench", "--resolutions", "64x64,64x64"], r"duplicate resolution '64x64'"),
        (["stability", "--methods", "sslr,sslr"], r"duplicate method 'sslr'"),
    ],
)
def test_duplicates_and_empty_items_are_errors(argv, message, tmp_path, loose, monkeypatch, cli):
    _no_work(monkeypatch)
    extra = {"check": ["--thresholds", loose, "--no-baselines"], "references": ["--no-progress"]}.get(
        argv[0], ["--out", tmp_path / "o"]
    )
    rc, _, err = cli([*argv, *extra])
    assert rc == 2 and re.search(message, one_line_error(err, argv[0])), err
    assert not (tmp_path / "o").exists()


def test_the_same_scene_file_twice(tmp_path, cli):
    f = tmp_path / "s.xml"
    f.write_text(_SCENE.replace("{I}", "10").replace("{extra}", ""))
    for command in (["references", "--no-progress"], ["compare", "--scenes", "none", "--out", tmp_path / "o"]):
        rc, _, err = cli(
            [*command, "--scene-file", f, "--scene-file", tmp_path / "." / "s.xml", "--cache-dir", tmp_path / "c"]
        )
        assert rc == 2 and "is given twice" in one_line_error(err, command[0])
    assert not (tmp_path / "c").exists()
