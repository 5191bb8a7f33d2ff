"""The CI gate (harness/suites/gate/, `ssct-harness check` and `baseline`).

Unit tests of threshold merging, unknown and missing entries, bounds, per-pixel baseline
comparison and atomic baseline writes; a synthetic end-to-end gate (analytic frames, exact
mirror references, the real kernels) that passes as measured and fails with the methods worsened
on purpose; and one small real run of `check` on the CI cylinder case with the committed
thresholds, default and worsened.
"""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest
import tomllib

from harness.errors import HarnessError
from harness.frames import synthetic
from harness.frames.cases import CaseSpec
from harness.suites import gate
from harness.suites.temporal import mirror_reference
from ssct import METHODS

SCENES = ["floor", "down"]


def _doc(text: str):
    return gate.parse_thresholds(tomllib.loads(text), known_scenes=SCENES, known_methods=list(METHODS))


# -- thresholds: merging, unknown and missing entries -----------------------------------------------

MERGE = """
[defaults]
relmse = { max = 1.0 }
flip_ldr = { max = 0.5 }
ssim = { min = 0.1 }
nonfinite = { max = 0 }

[floor]
flip_ldr = { max = 0.4 }          # scene-wide, over defaults

[floor.hzct]
relmse = { max = 0.02 }           # method, over defaults
flip_ldr = { max = 0.3 }          # method, over scene

[floor.sslr]
ssim = { min = 0.7 }
"""


def test_defaults_merge_under_scene_and_method():
    th = _doc(MERGE)
    assert th.problems == []
    b = gate.bounds_for(th, "floor", "hzct")
    assert (b["relmse"].value, b["relmse"].source) == (0.02, "floor.hzct")
    assert (b["flip_ldr"].value, b["flip_ldr"].source) == (0.3, "floor.hzct")
    assert (b["ssim"].value, b["ssim"].kind, b["ssim"].source) == (0.1, "min", "defaults")
    assert (b["nonfinite"].value, b["nonfinite"].source) == (0.0, "defaults")
    s = gate.bounds_for(th, "floor", "sslr")
    assert (s["relmse"].value, s["flip_ldr"].value, s["flip_ldr"].source) == (1.0, 0.4, "floor")
    assert (s["ssim"].value, s["ssim"].source) == (0.7, "floor.sslr")
    # another scene sees the defaults only
    d = gate.bounds_for(th, "down", "hzct")
    assert {k: v.source for k, v in d.items()} == {k: "defaults" for k in ("relmse", "flip_ldr", "ssim", "nonfinite")}


def test_bound_directions():
    mx, mn = gate.Bound("relmse", "max", 0.1), gate.Bound("psnr", "min", 20.0)
    assert mx.accepts(0.1) and mx.accepts(0.0) and not mx.accepts(0.1000001)
    assert mn.accepts(20.0) and mn.accepts(float("inf")) and not mn.accepts(19.99)
    assert not mx.accepts(float("nan")) and not mn.accepts(None)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[kitchen.hzct]\nrelmse = { max = 1 }", "unknown scene"),
        ("[floor.nope]\nrelmse = { max = 1 }", "unknown method"),
        ("[floor.hzct]\nrelmsee = { max = 1 }", "unknown metric"),
        ("[floor.hzct]\nrelmse = { max = 1, tol = 2 }", "upper bound"),
        ("[floor.hzct]\nrelmse = 0.1", "inline table"),
        ("[ci]\nscenes = ['floor', 'attic']\nresolution = [8, 8]\nroughness = 0.1", "unknown scene 'attic'"),
    ],
)
def test_unknown_or_malformed_entries_are_problems(text, fragment):
    th = _doc(text)
    assert any(fragment in p for p in th.problems), th.problems


@pytest.mark.parametrize(
    "text,fragment",
    [
        ("[floor.hzct]\nrelmse = { max = 'a' }", "relmse.max = 'a' is not a number"),
        ("[floor.hzct]\nrelmse = { max = inf }", "relmse.max = inf must be a finite number"),
        ("[floor.hzct]\nrelmse = { max = -1 }", "relmse.max = -1 must be a finite number in [0, 1e+30]"),
        ("[defaults]\ncoverage = { min = -5 }", "coverage.min = -5 must be a finite number in [0, 1]"),
        ("[defaults]\nssim = { min = 2 }", "ssim.min = 2 must be a finite number in [-1, 1]"),
        ("[floor.hzct]\nssim = { max = 1 }", "ssim.max = 1: ssim is gated from below"),
        ("[floor.hzct]\nrelmse = { min = 1 }", "relmse.min = 1: relmse is gated from above"),
        ("[defaults]\ncoverage = { max = 1 }", "coverage.max = 1: coverage is gated from below"),
        ("[floor.hzct]\nrelmse = { max = 0.0111, min = 0.5 }", "relmse.min = 0.5: relmse is gated from above"),
    ],
)
def test_bounds_that_disable_the_gate_are_a_broken_file(text, fragment):
    """Not a problem to be reported as a regression (exit 1): the file is refused (exit 2)."""
    with pytest.raises(HarnessError, match=re.escape(fragment)):
        _doc(text)


def test_bad_ci_table_raises():
    with pytest.raises(HarnessError, match=r"\[ci\]"):
        _doc("[ci]\nscenes = ['floor']")
    with pytest.raises(HarnessError, match="invalid"):
        _doc("[ci]\nscenes = ['floor']\nresolution = [0, 8]\nroughness = 0.1")


def test_load_thresholds_errors(tmp_path):
    with pytest.raises(HarnessError, match="does not exist"):
        gate.load_thresholds(tmp_path / "none.toml")
    p = tmp_path / "bad.toml"
    p.write_text("[floor.hzct\nrelmse = 1")
    with pytest.raises(HarnessError, match="not valid TOML"):
        gate.load_thresholds(p)


def test_missing_entries_and_unbounded_metrics_fail():
    th = _doc(MERGE)
    full = {k: 0.0 for k in gate.GATED} | {"ssim": 1.0, "psnr": 99.0, "coverage": 1.0}
    gates, problems = gate.evaluate_gates(th, {("floor", "hzct"): full, ("down", "ssct"): full})
    assert any("[down.ssct]: missing entry" in p for p in problems)
    # psnr, coverage, flip_hdr and delta_e_itp have no bound anywhere in MERGE
    unbounded = {g.metric for g in gates if g.allowed is None}
    assert unbounded == {"psnr", "coverage", "flip_hdr", "delta_e_itp"}
    assert all(not g.passed for g in gates if g.allowed is None)
    v = gate.Verdict(gates, [], problems)
    assert not v.passed and "FAILED" in v.format()


def _unit_bounds():
    """Thresholds with every gated metric bounded by 1 (max) or 0 (min), and a [floor.hzct] entry."""
    text = (
        "[defaults]\n"
        + "\n".join(f"{m} = {{ {k} = {1.0 if k == 'max' else 0.0} }}" for m, k in gate.GATED.items())
        + "\n[floor.hzct]\n"
    )
    return _doc(text)


def test_regression_fails_and_in_bounds_passes():
    th = _unit_bounds()
    assert th.problems == []
    ok = {m: 0.5 for m in gate.GATED}
    gates, problems = gate.evaluate_gates(th, {("floor", "hzct"): ok})
    assert problems == [] and all(g.passed for g in gates)
    bad = dict(ok, relmse=1.5)
    gates, _ = gate.evaluate_gates(th, {("floor", "hzct"): bad})
    assert [g.metric for g in gates if not g.passed] == ["relmse"]
    assert "FAIL" in gate.Verdict(gates, [], []).format()


def test_a_failed_gate_says_whether_the_breach_is_within_the_noise():
    th = _unit_bounds()
    bad = dict({m: 0.5 for m in gate.GATED}, relmse=1.1, flip_hdr=1.5)
    intervals = {("floor", "hzct"): {"relmse": [0.9, 1.3], "flip_hdr": [1.2, 1.8]}}
    gates, _ = gate.evaluate_gates(th, {("floor", "hzct"): bad}, intervals)
    notes = {g.metric: g.note for g in gates if not g.passed}
    assert "inside the 95 % interval" in notes["relmse"] and "within the noise" in notes["relmse"]
    assert "beyond the 95 % interval" in notes["flip_hdr"] and "beyond the noise" in notes["flip_hdr"]
    gates, _ = gate.evaluate_gates(th, {("floor", "hzct"): bad})  # no interval: no claim
    assert all(g.note == "" for g in gates if not g.passed)


def test_check_refuses_a_ci_case_over_the_noise_target(llvm_kernels):
    """run_cases stops without a verdict when a CI case's reference noise is over its target
    (a second seed 1.5x the first: two-seed relMSE far above 1e-3), and runs on a converged one."""
    import types

    sc = synthetic.floor_and_wall(48, 32, roughness=0.0)
    frame = sc.frame()
    ref = mirror_reference(sc, frame)

    def spec(seed2):
        refs = types.SimpleNamespace(reflection=ref, reflection_seed2=seed2, oracle=ref, full=ref, meta={})
        return CaseSpec("floor", 0.0, (48, 32), lambda: (frame, refs), "synthetic floor")

    with pytest.raises(HarnessError, match="over the target"):
        gate.run_cases([spec(ref * 1.5)], {"sslr": METHODS["sslr"]}, progress=False)
    run = gate.run_cases([spec(ref)], {"sslr": METHODS["sslr"]}, progress=False)
    assert run.cases[0].reference_noise["converged"] is True


def test_changed_metric_config_is_a_problem():
    text = (
        "[ci]\nscenes = ['floor']\nresolution = [8, 8]\nroughness = 0.1\nmetric_config = 'deadbeef0000'\n[floor.hzct]\n"
    )
    th = _doc(text)
    _, problems = gate.evaluate_gates(th, {("floor", "hzct"): {}})
    assert any("metric_config" in p for p in problems)
    th = _doc(text.replace("deadbeef0000", gate.metric_config_digest()))
    _, problems = gate.evaluate_gates(th, {("floor", "hzct"): {}})
    assert not any("metric_config" in p for p in problems)


def test_committed_thresholds_cover_the_ci_set():
    th = gate.load_thresholds(gate.DEFAULT_THRESHOLDS)
    assert th.problems == [], th.problems
    assert th.ci is not None and th.ci.metric_config, "[ci] must record the metric config it was measured under"
    for scene in th.ci.scenes:
        for method in th.ci.methods:
            assert (scene, method) in th.entries, f"[{scene}.{method}] missing"
            assert set(gate.bounds_for(th, scene, method)) == set(gate.GATED)
            p = gate.baseline_path(gate.DEFAULT_BASELINES, scene, method)
            assert p.is_file(), f"{p} missing: run `ssct-harness baseline update` and commit it"
            assert p.stat().st_size < 150_000, f"{p} is {p.stat().st_size} bytes: keep baselines small"


# -- baselines --------------------------------------------------------------------------------------


def _arrays(seed=0, shape=(9, 13)):
    rng = np.random.default_rng(seed)
    rad = rng.uniform(0, 4, shape + (3,)).astype(np.float32)
    rad[0, :3] = 0.0
    cov = rng.uniform(0, 1, shape).astype(np.float32)
    return rad, cov


def test_baseline_identical_passes_perturbed_fails(tmp_path):
    rad, cov = _arrays()
    p = tmp_path / "floor_hzct.npz"
    gate.save_baseline(p, rad, cov, {"resolution": [13, 9], "roughness": 0.1, "frame": "abc"})
    r = gate.check_baseline(p, rad.copy(), cov.copy(), expect={"resolution": [13, 9], "roughness": 0.1})
    assert r.passed and r.status == "match" and r.radiance["max_abs"] == 0.0

    # within rtol 1e-5: still a match (Mitsuba LLVM renders are reproducible to ~1e-6 only)
    tiny = rad * np.float32(1 + 2e-6)
    assert gate.check_baseline(p, tiny, cov).passed

    worse = rad.copy()
    worse[4, 7, 1] *= 1.001
    r = gate.check_baseline(p, worse, cov, expect={"frame": "abc"})
    assert not r.passed and r.status == "differs"
    assert r.radiance["bad"] == 1 and r.radiance["worst"] == [4, 7, 1]
    assert r.radiance["max_rel"] == pytest.approx(1e-3, rel=1e-3)
    assert "the method's output changed" in r.note

    cov2 = cov.copy()
    cov2[0, 0] = 1.0 - cov2[0, 0] if cov2[0, 0] != 0.5 else 0.0
    r = gate.check_baseline(p, rad, cov2, expect={"frame": "xyz"})
    assert not r.passed and r.coverage["bad"] == 1 and "input frame differs" in r.note

    nan = rad.copy()
    nan[1, 1, 0] = np.nan
    assert not gate.check_baseline(p, nan, cov).passed


def test_baseline_missing_mismatch_unreadable(tmp_path):
    rad, cov = _arrays()
    assert gate.check_baseline(tmp_path / "none.npz", rad, cov).status == "missing"
    p = tmp_path / "b.npz"
    gate.save_baseline(p, rad, cov, {"resolution": [13, 9], "roughness": 0.1})
    assert gate.check_baseline(p, rad, cov, expect={"resolution": [26, 18]}).status == "mismatch"
    r2, c2 = _arrays(shape=(5, 5))
    assert gate.check_baseline(p, r2, c2).status == "mismatch"
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    assert gate.check_baseline(junk, rad, cov).status == "unreadable"


@pytest.mark.parametrize(
    "damage, fragment",
    [
        (lambda r, c: (np.where(np.arange(r.size).reshape(r.shape) == 7, np.nan, r), c), "1 NaN or Inf"),
        (lambda r, c: (r[:10], c[:10]), "its meta says 128x72: the file is broken"),
        (lambda r, c: (r, c[:10]), "not one image"),
    ],
)
def test_a_broken_baseline_is_exit_2_before_anything_runs(tmp_path, damage, fragment):
    """A baseline that disagrees with itself (a NaN, which no run writes; images of another size
    than its own meta) is a broken file, exit 2 naming it, not a regression (exit 1)."""
    import shutil

    from harness.cli import main as cli

    d = tmp_path / "baselines"
    shutil.copytree(gate.DEFAULT_BASELINES, d)
    r, c, meta = gate.load_baseline(d / "cylinder_sslr.npz")
    gate.save_baseline(d / "cylinder_sslr.npz", *damage(r, c), meta)
    out = tmp_path / "v.json"
    assert cli.main(["check", "--scenes", "cylinder", "--baselines", str(d), "--json", str(out)]) == 2
    err = json.loads(out.read_text())["error"]
    assert "cylinder_sslr.npz" in err and fragment in err, err


def test_compare_arrays_tolerance_formula():
    old = np.array([0.0, 1.0, 100.0])
    # |new - old| <= 1e-6 + 1e-5 * |old|
    assert gate.compare_arrays(old + [9e-7, 1.0e-5, 1.0e-3], old)["bad"] == 0
    assert gate.compare_arrays(old + [2e-6, 0, 0], old)["bad"] == 1
    assert gate.compare_arrays(old + [0, 2e-5, 0], old)["bad"] == 1
    assert gate.compare_arrays(old + [0, 0, 2e-3], old)["bad"] == 1


def test_failed_write_keeps_the_old_baseline(tmp_path, monkeypatch):
    rad, cov = _arrays()
    p = tmp_path / "b.npz"
    gate.save_baseline(p, rad, cov, {})
    before = p.read_bytes()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        gate.save_baseline(p, rad * 2, cov, {})
    monkeypatch.undo()
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["b.npz"]  # no temporary file left


def test_baseline_update_after_a_failed_run_writes_nothing(tmp_path, monkeypatch):
    from harness.cli import main as cli
    from harness.cli.commands import baseline as B

    rad, cov = _arrays()
    p = gate.baseline_path(tmp_path, "cylinder", "hzct")
    gate.save_baseline(p, rad, cov, {})
    before = p.read_bytes()

    def failing_run(args, **kw):
        raise HarnessError("hzct on cylinder failed: 3 of 9216 radiance pixels are NaN")

    monkeypatch.setattr(B, "execute", failing_run)
    assert cli.main(["baseline", "update", "--baselines", str(tmp_path)]) == 2
    assert p.read_bytes() == before and sorted(x.name for x in tmp_path.iterdir()) == [p.name]


# -- overrides --------------------------------------------------------------------------------------


def test_parse_override():
    assert gate.parse_override("hzct.max_iterations=4", METHODS) == ("hzct", "max_iterations", 4)
    assert gate.parse_override(" sslr.stride_px = 3.5", METHODS) == ("sslr", "stride_px", 3.5)
    for bad, msg in [
        ("hzct.max_iterations", "malformed"),
        ("foo.bar=1", "unknown method"),
        ("hzct.nope=1", "no field"),
        ("hzct.max_iterations=x", "not a valid int"),
        ("sslr.stride_px=inf", "not a valid float"),
    ]:
        with pytest.raises(HarnessError, match=msg):
            gate.parse_override(bad, METHODS)
    m = gate.apply_overrides(METHODS, [("hzct", "max_iterations", 4)])
    assert m["hzct"].default_settings().max_iterations == 4 and m["hzct"].sweep() == [m["hzct"].default_settings()]
    assert m["ssct"] is METHODS["ssct"]


def test_check_rejects_bad_arguments_before_running(tmp_path, capsys):
    from harness.cli import main as cli

    out = tmp_path / "v.json"
    for argv in (
        ["--set", "hzct.nope=1"],
        ["--scenes", "kitchen"],
        ["--methods", "rtx"],
        ["--thresholds", str(tmp_path / "none.toml")],
    ):
        assert cli.main(["check", "--json", str(out)] + argv) == 2
    assert "error" in capsys.readouterr().err


# -- the gate end to end on synthetic frames (real kernels, exact mirror references) ----------------


def _synthetic_spec(name, builder, W=64, H=40):
    sc = builder(W, H, roughness=0.0)
    frame = sc.frame()
    ref = mirror_reference(sc, frame)
    rng = np.random.default_rng(1)
    seed2 = np.clip(ref * (1 + 0.01 * rng.standard_normal(ref.shape)), 0, None).astype(np.float32)

    class Refs:
        reflection, reflection_seed2, oracle, full = ref, seed2, ref, ref
        meta = {"spp": None, "synthetic": True}

    return CaseSpec(name, 0.0, (W, H), lambda: (frame, Refs), f"synthetic {builder.__name__}")


@pytest.fixture(scope="module")
def synthetic_gate(tmp_path_factory, llvm_kernels):
    specs = [_synthetic_spec("floor", synthetic.floor_and_wall), _synthetic_spec("down", synthetic.looking_down)]
    run = gate.run_cases(specs, METHODS, seed2=True, progress=False)
    ci = gate.CIConfig(tuple(SCENES), tuple(METHODS), (64, 40), 0.0, None)
    text = gate.propose_thresholds(run, ci)
    th = _doc(text)
    th.path = "synthetic thresholds"
    d = tmp_path_factory.mktemp("baselines")
    changes = gate.update_baselines(run, d)
    return specs, run, th, text, d, changes


def test_measured_thresholds_and_baselines_pass(synthetic_gate):
    specs, run, th, text, d, changes = synthetic_gate
    assert th.problems == []
    n = len(SCENES) * len(METHODS)
    assert [c for _, c in changes] == ["new"] * n
    assert "# measured" in text and "margin" in text and f'metric_config = "{gate.metric_config_digest()}"' in text
    v = gate.check(th, run, baselines_dir=d)
    assert v.passed, v.format()
    assert len(v.gates) == n * len(gate.GATED) and len(v.baselines) == n
    # a second run of the deterministic methods reproduces the baselines bit for bit
    again = gate.run_cases(specs, METHODS, progress=False)
    v2 = gate.check(th, again, baselines_dir=d)
    assert v2.passed and all(b.radiance["max_abs"] == 0 for b in v2.baselines)
    assert [c for _, c in gate.update_baselines(again, d)] == ["unchanged"] * n


def test_gate_bites_when_methods_are_worsened(synthetic_gate):
    """Cut every method's search (Hi-Z iterations, the fallback's traversal iterations and march steps, the
    linear march's steps and extent samples) to 2, and SSLR's binary refinement off: each method must fail at least one quality gate, and every
    baseline must differ."""
    specs, run, th, text, d, _ = synthetic_gate
    search = {
        "max_iterations": 2,
        "fallback_iterations": 2,
        "fallback_steps": 2,
        "max_steps": 2,
        "extent_steps": 2,
        "refine_steps": 0,
    }  # two samples with binary refinement still find a lone wall
    worse = gate.apply_overrides(
        METHODS, [(m, f, v) for m in METHODS for f, v in search.items() if hasattr(METHODS[m].default_settings(), f)]
    )
    v = gate.check(th, gate.run_cases(specs, worse, progress=False), baselines_dir=d)
    assert not v.passed
    failed = {(g.scene, g.method) for g in v.gates if not g.passed}
    assert failed == {(s, m) for s in SCENES for m in METHODS}, v.format()
    assert {b.status for b in v.baselines} == {"differs"}
    assert "FAILED" in v.format()
    doc = v.to_json()
    json.dumps(doc, allow_nan=False)
    assert doc["passed"] is False and doc["failures"]["baselines"] == len(SCENES) * len(METHODS)


def test_stored_frames_round_trip_bit_for_bit(synthetic_gate):
    """``baseline update`` stores each case's input frame beside its baselines, and it reads back
    as the same frame (the same digest)."""
    from harness.io.digest import frame_digest

    _, run, _, _, d, _ = synthetic_gate
    for case in run.cases:
        assert gate.frame_path(d, case.scene).is_file()
        assert frame_digest(gate.load_stored_frame(d, case.scene)) == case.frame
    assert gate.load_stored_frame(d, "nowhere") is None


def _rendered_elsewhere(spec, scale=1.01):
    """``spec`` as another machine would render it: the same scene, other bits (the colour buffer
    off by ``scale``, enough to move every method's output)."""
    import dataclasses

    frame, refs = spec.load()
    other = dataclasses.replace(frame, color=(frame.color * np.float32(scale)).astype(np.float32))
    return dataclasses.replace(spec, load=lambda: (other, refs))


def test_baselines_are_checked_on_the_stored_frame(synthetic_gate):
    """Where this machine renders a case's frame to other bits than the baseline's stored frame,
    the check runs the methods on the stored frame: the baselines then match bit for bit, and the
    note says the frames differ. Compared on the frame rendered here they would all differ."""
    specs, _, th, _, d, _ = synthetic_gate
    elsewhere = [_rendered_elsewhere(s) for s in specs]
    fresh = gate.run_cases(elsewhere, METHODS, progress=False)
    assert all(c.stored is None for c in fresh.cases)
    v = gate.check(th, fresh, baselines_dir=d)
    assert {b.status for b in v.baselines} == {"differs"}
    stored = gate.run_cases(elsewhere, METHODS, progress=False, baselines_dir=d)
    v = gate.check(th, stored, baselines_dir=d)
    assert all(b.passed and b.radiance["max_abs"] == 0 for b in v.baselines), v.format()
    assert all(w.passed for w in v.work) and len(v.work) == len(v.baselines)
    assert all("compared on the stored input frame" in b.note for b in v.baselines)
    assert "stored input frames" in v.format() and "color on" in v.format()
    assert [f["scene"] for f in v.to_json()["stored_frames"]] == SCENES


def test_the_stored_frame_still_catches_a_kernel_change(synthetic_gate):
    """On the stored frame, a method whose search is cut still fails its baseline."""
    specs, _, th, _, d, _ = synthetic_gate
    worse = gate.apply_overrides(METHODS, [("hzct", "max_iterations", 2)])
    v = gate.check(th, gate.run_cases([_rendered_elsewhere(s) for s in specs], worse, baselines_dir=d), baselines_dir=d)
    status = {(b.scene, b.method): b.status for b in v.baselines}
    assert {status[(s, "hzct")] for s in SCENES} == {"differs"}
    assert status[("floor", "sslr")] == "match"


def test_a_baseline_for_another_case_or_target_is_a_mismatch(synthetic_gate, tmp_path):
    """A baseline records its case's content key and the LLVM target of its kernels; another key
    (the scene or its render settings changed) or target is a mismatch, whatever the pixels."""
    _, run, _, _, d, _ = synthetic_gate
    case = run.cases[0]
    r = case.methods["sslr"]
    path = tmp_path / "b.npz"
    gate.save_baseline(path, r.radiance, r.coverage, {"key": "k1", "llvm_target": "x86-64-v3"})
    for expect, word in (({"key": "k2"}, "case key"), ({"llvm_target": "x86-64-v4"}, "LLVM target")):
        b = gate.check_baseline(path, r.radiance, r.coverage, expect=expect)
        assert b.status == "mismatch" and word in b.note and not b.passed
    assert gate.check_baseline(path, r.radiance, r.coverage, expect={"key": "k1", "llvm_target": "x86-64-v3"}).passed


def test_an_unreadable_stored_frame_stops_the_check_before_it_runs(tmp_path):
    from harness.cli import main as cli

    (tmp_path / "cylinder_frame.npz").write_bytes(b"not an npz")
    out = tmp_path / "v.json"
    assert cli.main(["check", "--scenes", "cylinder", "--baselines", str(tmp_path), "--json", str(out)]) == 2
    assert "stored frame" in json.loads(out.read_text())["error"]


# -- one small real run: the CI cylinder case with the committed thresholds -------------------------


@pytest.mark.slow
def test_check_cli_on_the_ci_cylinder_case(tmp_path):
    """`ssct-harness check --scenes cylinder` passes the committed thresholds and baselines
    (rendering the cylinder's CI reference into the cache on a cold run), and fails with exit
    status 1 when HZCT/SSCT get 8 Hi-Z iterations instead of 64 (SSCT's fallback 8 instead of 256) and SSLR 2
    samples per ray instead of 256, unrefined."""
    from harness.cli import main as cli

    ok, bad = tmp_path / "ok.json", tmp_path / "bad.json"
    assert cli.main(["check", "--scenes", "cylinder", "--json", str(ok)]) == 0
    doc = json.loads(ok.read_text())
    gated = gate.load_thresholds().ci.methods  # the CI set's methods (thresholds.toml [ci])
    assert doc["passed"] and len(doc["gates"]) == len(gated) * len(gate.GATED) and len(doc["baselines"]) == len(gated)
    assert doc["config"]["llvm_target"] == gate.BASELINE_LLVM_TARGET == "x86-64-v3"
    rc = cli.main(
        [
            "check",
            "--scenes",
            "cylinder",
            "--methods",
            "sslr,hzct,ssct",
            "--json",
            str(bad),
            "--set",
            "hzct.max_iterations=8",
            "--set",
            "ssct.max_iterations=8",
            "--set",
            "ssct.fallback_iterations=8",
            "--set",
            "sslr.extent_steps=2",
            "--set",
            "sslr.refine_steps=0",
        ]
    )
    assert rc == 1
    doc = json.loads(bad.read_text())
    assert not doc["passed"] and doc["config"]["overrides"]
    failing = {(g["method"], g["metric"]) for g in doc["gates"] if not g["passed"]}
    for m in ("sslr", "hzct", "ssct"):
        assert (m, "coverage") in failing and (m, "flip_ldr") in failing, failing
    assert {b["status"] for b in doc["baselines"]} == {"differs"}


@pytest.mark.parametrize("run_fails", [False, True])
def test_a_verdict_that_cannot_be_renamed_into_place_is_one_line(tmp_path, monkeypatch, cli, run_fails):
    """EXDEV (or any OSError) at the --json rename: exit 2 and one line, also when the run itself
    failed first (the line then names both)."""
    import errno

    real = os.replace

    def replace(a, b, *args, **kw):
        if str(b).endswith("v.json"):
            raise OSError(errno.EXDEV, os.strerror(errno.EXDEV), str(a), None, str(b))
        return real(a, b, *args, **kw)

    if run_fails:

        def boom(*a, **k):
            raise HarnessError("the run broke")

        monkeypatch.setattr(gate, "run_cases", boom)
    monkeypatch.setattr(os, "replace", replace)
    r = cli(["check", "--scenes", "cylinder", "--methods", "sslr", "--json", tmp_path / "v.json"])
    lines = [ln for ln in r.err.splitlines() if ln.strip() and not ln.startswith("INFO")]
    assert r.rc == 2 and len(lines) == 1 and "EXDEV" in lines[0], r.err
    assert ("the run broke" in lines[0]) == run_fails
