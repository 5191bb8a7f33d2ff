"""Work counters (ssct/work.py): every built-in method reports, per frame and per pass, integer
counts of the work it did, in ``diagnostics["work"]`` and ``["work_passes"]``.

The counts are the same on two runs and on 1 and 2 LLVM threads, for all 8 methods; they add up
(``fetches`` is the sum of the per-buffer fetches, the totals the sum of the passes); they match
what can be derived by hand (rays per pixel, the pyramid's texels, the ray setup's reads, a frame
whose rays all come closer: no traversal, no hit, no cone); and a plugin without counters gets
``work`` null in results.json.
"""

from __future__ import annotations

import drjit as dr
import numpy as np
import pytest
import tomllib
from report_fakes import fake_case

from harness.frames import synthetic
from harness.scoring import compare as C
from harness.scoring.plugins import resolve_methods
from ssct.frame import Camera, Frame
from ssct.methods import METHODS, SSCTSettings, SSLRSettings, SSSRSettings
from ssct.pipeline import PATH_HIZ
from ssct.work import FETCH_KEYS

pytestmark = pytest.mark.usefixtures("llvm_kernels")

W, H = 64, 48


@pytest.fixture(scope="module")
def glossy_frame():
    # alpha 0.1: below SSSR@paper's roughness threshold (0.2), so every method traces
    return synthetic.looking_down(width=W, height=H, roughness=0.1).frame()


def _work(refl):
    return refl.diagnostics["work"], refl.diagnostics["work_passes"]


@pytest.mark.parametrize("name", list(METHODS))
def test_counts_are_identical_across_runs_and_thread_counts(name, glossy_frame):
    first = _work(METHODS[name](glossy_frame))
    assert first == _work(METHODS[name](glossy_frame))
    threads = dr.thread_count()
    try:
        dr.set_thread_count(1)
        one = _work(METHODS[name](glossy_frame))
        dr.set_thread_count(2)
        two = _work(METHODS[name](glossy_frame))
    finally:
        dr.set_thread_count(threads)
    assert one == first and two == first
    work, passes = first
    assert work["rays"] > 0 and work["fetches"] > 0
    assert all(isinstance(v, int) and v >= 0 for v in work.values())


@pytest.mark.parametrize(
    "name, settings",
    [(n, None) for n in METHODS]
    + [("ssct", SSCTSettings(resolution_scale=0.5)), ("sslr", SSLRSettings(resolution_scale=0.5))]
    + [("ssct", SSCTSettings(fallback_mode="linear")), ("sssr", SSSRSettings(fallback_mode="hiz"))],
)
def test_counts_add_up_and_name_the_timed_passes(name, settings, glossy_frame):
    refl = METHODS[name](glossy_frame, settings)
    work, passes = _work(refl)
    assert list(passes) == list(refl.timings_ms)  # one row per timed pass, in its order
    for row in passes.values():
        assert row["fetches"] == sum(row.get(k, 0) for k in FETCH_KEYS)
    assert work["fetches"] == sum(work[k] for k in FETCH_KEYS)
    keys = {k for row in passes.values() for k in row}
    assert {k: sum(row.get(k, 0) for row in passes.values()) for k in keys} == {
        k: v for k, v in work.items() if k in keys
    }


def _texels_below_top(w, h):
    """Texels of every Hi-Z / mip level but the last (1x1), each level halving (at least 1)."""
    n = 0
    while (w, h) != (1, 1):
        n += w * h
        w, h = max(w // 2, 1), max(h // 2, 1)
    return n


@pytest.mark.parametrize("name", ["ssct", "hzct", "sslr", "sssr", "ssct@paper", "hzct@paper"])
def test_rays_and_setup_and_pyramid_fetches_match_the_frame(name, glossy_frame):
    refl = METHODS[name](glossy_frame)
    work, passes = _work(refl)
    n_px = int(glossy_frame.reflective.sum())
    rpp = METHODS[name].default_settings().rays_per_pixel if name.startswith("sssr") else 1
    assert work["rays"] == n_px * rpp  # every reflective pixel is glossy here
    setup = passes["ray_setup"]
    # depth and the normal-depth texel of the origin (SSSR reads the depth once more for the screen ray)
    assert setup["fetches_normal"] == work["rays"]
    assert setup["fetches_depth"] == (2 if name == "sssr" else 1) * work["rays"]
    if "hiz" in passes:
        st = METHODS[name].default_settings()
        # q_near, q_far (and q_back): every texel of each level below the top read once per plane;
        # with the closest-depth fallback (SSCT's default) also the quad's q_edge plane and the
        # level-0 gradients dq/dx, dq/dy of every pixel
        quad = name == "ssct" and st.fallback_mode == "hiz"
        n = (3 if st.thick_traversal else 2) + quad
        assert passes["hiz"]["fetches"] == n * _texels_below_top(W, H) + quad * 2 * W * H
    if "pre_convolution" in passes:
        # r, g, b, m; per level the horizontal and the vertical pass read 4 taps per texel
        sizes = [(W, H)]
        while sizes[-1] != (1, 1):
            sizes.append((max(sizes[-1][0] // 2, 1), max(sizes[-1][1] // 2, 1)))
        taps = sum(
            nw * h * (1 if w == 1 else 4) + nw * nh * (1 if h == 1 else 4) for (w, h), (nw, nh) in zip(sizes, sizes[1:])
        )
        assert passes["pre_convolution"] == {"fetches_color": 4 * taps, "fetches": 4 * taps}


@pytest.mark.parametrize("name", ["hzct", "sslr", "ssct@paper"])
def test_per_lane_iterations_sum_to_the_counters(name):
    # a mirror frame: each lane's diagnostics['iterations'] is its traversal's (HZCT, no fallback
    # ray here) or its march's steps (SSLR)
    frame = synthetic.floor_and_wall(width=W, height=H).frame()
    refl = METHODS[name](frame)
    work, passes = _work(refl)
    it = refl.diagnostics["iterations"].astype(np.int64)
    if name == "sslr":
        assert work["march_steps"] == it.sum() > 0
        # one plane fetch per sample, one per halving, one 1/z per end-of-ray lane, validation
        assert passes["linear_march"]["fetches_depth"] >= work["march_steps"] + work["refine_steps"]
    else:
        assert "fallback_march" not in passes  # no ray comes closer on this frame
        on_hiz = refl.diagnostics["path"] == PATH_HIZ
        assert work["hiz_iterations"] == it[on_hiz].sum() > 0
        # one Hi-Z pair fetch per iteration, the rest: end-of-ray hits and (SSCT) the retry test
        assert passes["hiz_trace"]["fetches_depth"] >= work["hiz_iterations"]


def _facing_wall(width=32, height=24):
    """A reflective wall facing the camera at z = 2: every mirror ray comes back towards it."""
    cam = Camera(width, height, 60.0, 0.1, 100.0)
    shape = (height, width)
    normal = np.zeros(shape + (3,), np.float32)
    normal[..., 2] = -1.0
    return Frame(
        cam,
        np.full(shape + (3,), 0.5, np.float32),
        np.full(shape, 2.0, np.float32),
        normal,
        np.zeros(shape, np.float32),
        np.full(shape + (3,), 0.9, np.float32),
        np.ones(shape, bool),
    )


def test_rays_towards_the_camera_cost_hzct_only_its_pyramid_and_ray_setup():
    frame = _facing_wall()
    refl = METHODS["hzct"](frame)
    work, passes = _work(refl)
    n = frame.reflective.size
    assert refl.diagnostics["hits"] == 0
    assert work["rays"] == n and work["hiz_iterations"] == 0 and work["circles"] == 0
    assert passes["hiz_trace"]["fetches"] == 0 and passes["cone_trace"]["fetches"] == 0
    # a mirror: no pre-integration, no pre-convolution
    assert list(passes) == ["hiz", "ray_setup", "hiz_trace", "cone_trace"]
    # the pyramid's three planes, and per ray its depth and normal-depth texel
    assert work["fetches"] == 3 * _texels_below_top(32, 24) + 2 * n


def test_sssr_rays_follow_rays_per_pixel_and_the_roughness_threshold(glossy_frame):
    n_px = int(glossy_frame.reflective.sum())
    for rpp in (1, 3):
        work, _ = _work(METHODS["sssr"](glossy_frame, SSSRSettings(rays_per_pixel=rpp)))
        assert work["rays"] == rpp * n_px
    work, passes = _work(METHODS["sssr"](glossy_frame, SSSRSettings(roughness_threshold=0.05)))
    assert work["rays"] == 0 and work["fetches"] == 0 and passes == {}


def test_results_json_has_work_for_builtins_and_none_for_a_plugin(monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # module.path:NAME from the repo
    spec = "examples.plugin_march:march"
    result = C.compare(
        [fake_case(width=32, height=24)[0]], resolve_methods(f"hzct,{spec}"), runs=1, sweep=False, progress=False
    )
    entries = {r["method"]: r for r in result.data["results"]}
    assert entries[spec]["work"] is None and entries[spec]["work_passes"] is None
    work = entries["hzct"]["work"]
    assert work["fetches"] > 0 and work["rays"] == entries["hzct"]["trace"]["rays"]
    assert set(entries["hzct"]["work_passes"]) == set(entries["hzct"]["time_ms"]["passes"])
    assert C.work_counts(object()) == {"work": None, "work_passes": None}


# -- bench and the CI gate -----------------------------------------------------------------------


def test_bench_rows_give_ns_per_fetch_per_pass(glossy_frame):
    from harness.suites.bench import work_fields

    refl = METHODS["hzct"](glossy_frame)
    n_px = int(glossy_frame.reflective.sum())
    ms = {k: 2.0 for k in refl.timings_ms}
    f = work_fields(refl, ms, 10.0, n_px)
    work, passes = _work(refl)
    assert f["work"] == work and f["work_passes"] == passes
    assert f["fetches_per_reflective_pixel"] == work["fetches"] / n_px
    assert f["ns_per_fetch"] == pytest.approx(10.0 * 1e6 / work["fetches"])
    assert f["ns_per_fetch_passes"] == {
        k: pytest.approx(2.0 * 1e6 / row["fetches"]) for k, row in passes.items() if row["fetches"]
    }
    none = work_fields(object(), {}, 1.0, n_px)  # a plugin: a dash on the page
    assert none["work"] is None and none["fetches_per_reflective_pixel"] is None and none["ns_per_fetch"] is None


def test_work_gate_fails_on_more_fetches_than_the_baseline_allows():
    from harness.suites.gate.gates import work_gate

    ok = work_gate("floor", "hzct", {"fetches": 1020}, {"fetches": 1000}, 0.02)
    assert ok.passed and ok.allowed == pytest.approx(1020.0) and ok.metric == "fetches"
    bad = work_gate("floor", "hzct", {"fetches": 1021}, {"fetches": 1000}, 0.02)
    assert not bad.passed and "+21" in bad.note
    assert work_gate("floor", "hzct", {"fetches": 10}, {"fetches": 1000}, 0.0).passed  # less work passes
    old = work_gate("floor", "hzct", {"fetches": 10}, None, 0.02)  # a baseline from before the counters
    assert not old.passed and "baseline update" in old.note


@pytest.mark.parametrize("value", ["-0.1", "2.0", "nan", '"5 %"'])
def test_fetches_tolerance_must_be_a_fraction(value):
    from harness.errors import HarnessError
    from harness.suites.gate import parse_thresholds

    text = f'[ci]\nscenes = ["floor"]\nresolution = [16, 8]\nroughness = 0.1\nfetches_tolerance = {value}\n'
    with pytest.raises(HarnessError, match="fetches_tolerance"):
        parse_thresholds(tomllib.loads(text), known_scenes=["floor"], known_methods=list(METHODS))
    good = parse_thresholds(
        tomllib.loads(text.replace(f"= {value}", "= 0.05")), known_scenes=["floor"], known_methods=list(METHODS)
    )
    assert good.ci.fetches_tolerance == 0.05


def test_check_gates_the_fetches_recorded_in_the_baselines(tmp_path, monkeypatch):
    from pathlib import Path

    from harness.frames.cases import CaseSpec
    from harness.suites import gate
    from harness.suites.temporal import mirror_reference

    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # module.path:NAME from the repo
    sc = synthetic.floor_and_wall(48, 32)
    frame = sc.frame()
    ref = mirror_reference(sc, frame)

    class Refs:
        reflection, reflection_seed2, oracle, full = ref, ref, ref, ref
        meta = {"spp": None, "synthetic": True}

    spec = CaseSpec("floor", 0.0, (48, 32), lambda: (frame, Refs), "synthetic floor")
    plugin = "examples.plugin_march:march"
    methods = resolve_methods(f"hzct,{plugin}")
    run = gate.run_cases([spec], methods, progress=False)
    ci = gate.CIConfig(("floor",), tuple(methods), (48, 32), 0.0, None)
    th = gate.parse_thresholds(
        tomllib.loads(gate.propose_thresholds(run, ci)),
        known_scenes=["floor"],
        known_methods=list(methods),
    )
    gate.update_baselines(run, tmp_path)
    v = gate.check(th, run, baselines_dir=tmp_path)
    assert v.passed, v.format()
    (w,) = v.work  # the plugin has no counters, so no work gate
    assert (w.method, w.metric, w.passed) == ("hzct", "fetches", True) and w.measured == run.cases[0].methods[
        "hzct"
    ].work["fetches"]
    assert "1 work gates" in v.format()
    # the baseline recorded fewer fetches than the method now makes: the work gate fails, nothing else
    path = gate.baseline_path(tmp_path, "floor", "hzct")
    r, c, meta = gate.load_baseline(path)
    meta["work"] = {**meta["work"], "fetches": int(w.measured / 1.05)}
    gate.save_baseline(path, r, c, meta)
    bad = gate.check(th, run, baselines_dir=tmp_path)
    assert not bad.passed and bad.failures() == {"gates": 0, "baselines": 0, "work": 1, "problems": 0}
    assert bad.to_json()["work"][0]["passed"] is False and "FAIL" in bad.format()
