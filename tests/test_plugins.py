"""Plugin methods: ``--methods module.path:NAME`` and the entry-point group ``ssct_harness.methods``.

The example plugin (examples/plugin_march.py) is resolved, run on an analytic frame (its hits
checked against the exact mirror hits), scored by the compare engine and drawn in the report,
timed by bench and run by stability, beside the built-ins. A plugin that does not import, is not
a method, has no settings dataclass or returns something other than a Reflection exits 2 with a
message naming it, and writes nothing. (The Mitsuba end-to-end run of the example through
compare and check is in tests/test_external.py, which shares its references.)
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from report_fakes import fake_case, mirror_lookup

from harness.cli.main import main
from harness.frames import synthetic
from harness.scoring import compare as C
from harness.scoring.plugins import ENTRY_POINT_GROUP, PluginError, installed_names, resolve_methods
from harness.suites import gate

REPO = Path(__file__).resolve().parents[1]
SPEC = "examples.plugin_march:march"


@pytest.fixture(autouse=True)
def _repo_cwd(monkeypatch):
    monkeypatch.chdir(REPO)  # module.path:NAME is found from the current folder, as documented


def test_resolve_keeps_the_order_and_the_names_as_written():
    m = resolve_methods(f"sslr,{SPEC},examples.plugin_march:METHOD")
    assert list(m) == ["sslr", SPEC, "examples.plugin_march:METHOD"]
    assert m[SPEC].name == SPEC and m[SPEC].settings_cls.__name__ == "MarchSettings"
    assert [s.steps for s in m[SPEC].sweep()] == [32, 64, 128, 256]
    assert m[SPEC].default_settings() in m[SPEC].sweep()
    with pytest.raises(Exception, match=r"duplicate method 'examples.plugin_march:march'"):
        resolve_methods(f"{SPEC},{SPEC}")


def test_example_plugin_finds_the_exact_mirror_hits():
    scene = synthetic.floor_and_wall(64, 48)
    frame = scene.frame()
    methods = resolve_methods(f"{SPEC},examples.plugin_march:METHOD")
    r = methods[SPEC](frame)
    again = methods["examples.plugin_march:METHOD"](frame)
    assert np.array_equal(r.radiance, again.radiance)  # the callable and the Method are one method
    found, vis = mirror_lookup(scene, frame)
    hit = r.coverage > 0
    mask = frame.reflective
    assert not (hit & ~mask).any() and not (hit & ~vis).any()  # never a hit where no mirror hit is on screen
    assert hit[mask & vis].mean() > 0.95
    same = np.abs(r.radiance - found).max(axis=-1) < 1e-6
    assert same[hit].mean() > 0.85  # the colour at the exact hit pixel (or its neighbour)
    assert (r.radiance[~hit] == 0).all()


BAD_PLUGINS = {
    "missing_module": (
        "nosuchmodule_xyz:f",
        None,
        r"plugin method 'nosuchmodule_xyz:f': cannot import 'nosuchmodule_xyz'",
    ),
    "missing_name": (
        "badplug:nothing",
        "x = 1\n",
        r"plugin method 'badplug:nothing': module 'badplug' has no 'nothing'",
    ),
    "raises_on_import": (
        "badplug:f",
        "raise RuntimeError('no GPU here')\n",
        r"plugin method 'badplug:f': importing 'badplug' failed: RuntimeError: no GPU here",
    ),
    "not_callable": ("badplug:x", "x = 3\n", r"plugin method 'badplug:x' is a int, not an ssct.Method or a callable"),
    "no_settings": (
        "badplug:f",
        "def f(frame, settings):\n    return None\n",
        r"plugin method 'badplug:f': cannot tell its settings class",
    ),
    "settings_not_dataclass": (
        "badplug:f",
        "class S: pass\ndef f(frame, settings: S):\n    return None\n",
        r"plugin method 'badplug:f': its settings class .* is not a dataclass",
    ),
    "bad_sweep": (
        "badplug:f",
        "import dataclasses\n@dataclasses.dataclass(frozen=True)\nclass S:\n    a: int = 1\n"
        "def f(frame, settings: S):\n    return None\nf.sweep = lambda: [1, 2]\n",
        r"plugin method 'badplug:f': its defaults and sweep\(\) must be S instances, got int",
    ),
    "malformed": ("badplug", None, r"unknown method 'badplug'"),
}


@pytest.mark.parametrize("case", list(BAD_PLUGINS))
def test_a_plugin_that_does_not_load_exits_2_naming_it(case, tmp_path, monkeypatch, cli, snapshot):
    spec, source, message = (x.replace("badplug", f"bp_{case}") if x else x for x in BAD_PLUGINS[case])
    if source is not None:  # a module name of its own: Python caches imports
        (tmp_path / f"bp_{case}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    out.mkdir()
    (out / "sentinel.txt").write_text("keep")
    before = snapshot(out)
    for command in (
        ["stability", "--cases", "res_3x5"],
        ["compare", "--scenes", "cylinder", "--resolution", "64x36"],
        ["bench", "--scene", "synthetic:floor_and_wall", "--resolutions", "16x12", "--no-peer"],
    ):
        rc, stdout, stderr = cli([*command, "--methods", f"sslr,{spec}", "--out", out])
        assert rc == 2, stderr
        assert "Traceback" not in stderr
        assert re.search(message, stderr), stderr
        assert snapshot(out) == before


PLUGIN_RETURNING = """
import dataclasses
import numpy as np
from ssct import Reflection

@dataclasses.dataclass(frozen=True)
class S:
    scale: float = 1.0

def wrong(frame, settings: S):
    return frame.color * settings.scale            # an image, not a Reflection

def objects(frame, settings: S):
    # a Reflection whose radiance is an object array (numbers boxed as Python objects)
    r = frame.reflective
    return Reflection(np.zeros(frame.color.shape, dtype=object), r.astype(np.float32))

def right(frame, settings: S):
    # the pixel's own colour with full coverage: safe, and it "finds" every hit (no hit points reported)
    r = frame.reflective
    return Reflection(np.where(r[..., None], frame.color, 0.0).astype(np.float32), r.astype(np.float32))
"""


def test_a_plugin_returning_the_wrong_type_exits_2_naming_it(tmp_path, monkeypatch, cli, snapshot):
    (tmp_path / "retplug.py").write_text(PLUGIN_RETURNING)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    rc, stdout, stderr = cli(["stability", "--cases", "res_3x5", "--methods", "retplug:right", "--out", out])
    assert rc == 0 and json.loads((out / "stability.json").read_text())["methods"] == ["retplug:right"]
    before = snapshot(out)
    for command in (
        ["stability", "--cases", "res_3x5"],
        ["bench", "--scene", "synthetic:floor_and_wall", "--resolutions", "16x12", "--no-peer", "--repeats", "1"],
    ):
        rc, stdout, stderr = cli([*command, "--methods", "retplug:wrong", "--out", out])
        assert rc == 2, stderr
        assert "plugin method 'retplug:wrong' returned a ndarray, not an ssct.Reflection" in stderr, stderr
        assert snapshot(out) == before
    with pytest.raises(PluginError, match="'retplug:wrong' returned a ndarray"):
        C.compare(
            [fake_case(width=32, height=24)[0]], resolve_methods("retplug:wrong"), runs=1, sweep=False, progress=False
        )


def _install_entry_point(root: Path, name: str, target: str) -> None:
    """A distribution on sys.path with one entry point, as pip would leave it."""
    info = root / "fakessr-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fakessr\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{name} = {target}\n")


def test_an_installed_plugin_is_a_method_by_its_entry_point_name(tmp_path, monkeypatch, cli):
    _install_entry_point(tmp_path / "site", "march", "examples.plugin_march:METHOD")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    assert "march" in installed_names()
    everything = resolve_methods("all")
    assert list(everything)[:6] == ["sslr", "sslr@paper", "hzct", "hzct@paper", "ssct", "ssct@paper"]
    assert "march" in everything and everything["march"].settings_cls.__name__ == "MarchSettings"
    out = tmp_path / "stab"
    rc, stdout, stderr = cli(["stability", "--cases", "roughness_0,res_3x5", "--methods", "sslr,march", "--out", out])
    doc = json.loads((out / "stability.json").read_text())
    assert doc["methods"] == ["sslr", "march"]
    mine = [c for c in doc["cases"] if c["method"] == "march"]
    assert {c["name"] for c in mine} == {"roughness_0", "res_3x5"}
    assert all(c["checks"]["runs"]["passed"] for c in mine), mine
    assert rc in (0, 1), stderr  # 1 only for a failed safety check, never 2


def test_an_entry_point_that_does_not_load_names_it(tmp_path, monkeypatch, cli):
    _install_entry_point(tmp_path / "site", "broken", "nosuchmodule_xyz.sub:METHOD")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    rc, stdout, stderr = cli(["stability", "--cases", "res_3x5", "--methods", "broken", "--out", tmp_path / "o"])
    assert (
        rc == 2
        and "plugin method 'broken' (entry point 'nosuchmodule_xyz.sub:METHOD' in ssct_harness.methods)" in stderr
    ), stderr
    assert not (tmp_path / "o").exists()


def test_a_plugin_is_scored_and_reported_like_a_builtin(tmp_path):
    from harness import report

    methods = resolve_methods(f"sslr,{SPEC}")
    result = C.compare([fake_case(width=48, height=32)[0]], methods, runs=1, sweep=True, progress=False)
    doc = result.data
    assert doc["config"]["methods"] == ["sslr", SPEC]
    (mine,) = [r for r in doc["results"] if r["method"] == SPEC]
    assert mine["settings"] == {"steps": 128, "step": 0.03, "thickness": 0.05}
    assert mine["time_ms"]["passes"].keys() == {"march"} and mine["time_ms"]["total"] > 0
    assert 0 <= mine["metrics"]["relmse"] < 1 and mine["metrics"]["nonfinite"] == 0
    assert sorted(s["settings"]["steps"] for s in doc["sweep"] if s["method"] == SPEC) == [32, 64, 128, 256]
    path = report.write_compare_report(result, tmp_path / "rep")
    html = Path(path).read_text()
    assert SPEC.upper() in html and json.loads((tmp_path / "rep" / "results.json").read_text())["config"][
        "methods"
    ] == ["sslr", SPEC]


def test_bench_times_a_plugin(tmp_path):
    out = tmp_path / "bench"
    assert (
        main(
            [
                "bench",
                "--out",
                str(out),
                "--scene",
                "synthetic:floor_and_wall",
                "--resolutions",
                "32x24",
                "--roughness",
                "0",
                "--repeats",
                "1",
                "--no-peer",
                "--methods",
                f"sslr,{SPEC}",
            ]
        )
        == 0
    )
    doc = json.loads((out / "bench.json").read_text())
    assert doc["config"]["methods"] == ["sslr", SPEC]
    (row,) = [r for r in doc["rows"] if r["method"] == SPEC]
    assert row["median_ms"] > 0 and row["paper_ms"] is None
    assert doc["config"]["settings"][SPEC]["steps"] == 128


def test_set_reaches_a_plugin_setting():
    methods = resolve_methods(SPEC)
    assert gate.parse_override(f"{SPEC}.steps=8", methods) == (SPEC, "steps", 8)
    pinned = gate.apply_overrides(methods, [(SPEC, "steps", 8)])[SPEC]
    assert pinned.default_settings().steps == 8


def test_a_plugin_returning_object_radiance_exits_2_in_one_line(tmp_path, monkeypatch, cli):
    (tmp_path / "objplug.py").write_text(PLUGIN_RETURNING)
    monkeypatch.syspath_prepend(str(tmp_path))
    argv = ["compare", "--scenes", "cylinder", "--resolution", "16x12", "--spp", "4", "--no-sweep", "--runs", "1"]
    rc, _, err = cli([*argv, "--methods", "objplug:objects", "--cache-dir", tmp_path / "c", "--out", tmp_path / "o"])
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("INFO")]
    assert rc == 2 and len(lines) == 1 and "radiance has dtype object" in lines[0], err
