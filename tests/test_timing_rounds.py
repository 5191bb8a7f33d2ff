"""Timing that can order settings: every point of a case measured in interleaved rounds.

Fake methods (behind the real ssct.methods.Method interface, on the synthetic frames of
tests/report_fakes.py) whose ``timings_ms`` are scripted, so every statistic is known exactly: the
round-robin order the methods see, min/median/q1/q3 against numpy, the IQR-overlap rule, the
defaults (7 rounds), ``--runs 0`` and the shapes of results.json.
"""

from __future__ import annotations

import gc
import json
import logging
import types
import weakref

import numpy as np
import pytest
from report_fakes import FakeSettings, fake_case

from harness.cli.main import build_parser
from harness.errors import HarnessError
from harness.scoring import compare as C
from harness.scoring import rounds as RD
from harness.scoring import timing as T
from harness.scoring import verdict
from ssct.frame import Reflection
from ssct.methods import Method

#: The fake sweep: four settings, cheapest first; the default (steps 8) is among them.
STEPS = (2, 4, 8, 16)


def scripted_method(name, log=None, times=None, fail_at=None, drift=False):
    """A Method whose run `k` of a setting reports the pass times ``times(settings, k)`` (k = 0 is
    the compile run) and appends ``(name, steps, cone_steps)`` to `log`; call `fail_at` raises;
    `drift`: the radiance changes from one call to the next (not deterministic)."""
    calls = {"n": 0}
    seen: dict = {}

    def run(frame, settings):
        calls["n"] += 1
        if fail_at is not None and calls["n"] >= fail_at:
            raise RuntimeError("scripted failure")
        k = seen[settings] = seen.get(settings, -1) + 1
        if log is not None:
            log.append((name, settings.steps, settings.cone_steps))
        H, W = frame.shape
        level = 0.01 * settings.steps + (1e-3 * calls["n"] if drift else 0.0)
        rad = np.full((H, W, 3), level, np.float32)
        t = times(settings, k) if times else {"trace": 0.1 * settings.steps, "composite": 0.05}
        return Reflection(rad, np.ones((H, W), np.float32), t, {})

    def sweep():
        return [FakeSettings(steps=s) for s in STEPS]

    return Method(name, name.upper(), FakeSettings, run, sweep)


def _case(roughness=0.0):
    return fake_case("floor", 40, 32, roughness)[0]


# -- the order ----------------------------------------------------------------------------------


def test_round_start_moves_and_spreads():
    # at least as many points as rounds: the starts spread evenly over the list
    assert [RD.round_start(r, 14, 7) for r in range(7)] == [0, 2, 4, 6, 8, 10, 12]
    # fewer points than rounds: every point leads in turn
    assert [RD.round_start(r, 3, 7) for r in range(7)] == [0, 1, 2, 0, 1, 2, 0]
    assert RD.round_order(list("abcd"), 1, 4) == list("bcda")
    for n, rounds in ((1, 7), (2, 7), (9, 7), (80, 7), (5, 1)):
        firsts = {RD.round_start(r, n, rounds) for r in range(rounds)}
        assert len(firsts) == min(n, rounds)  # no point is always first


def test_points_of_every_method_are_interleaved_round_robin():
    log: list = []
    methods = {n: scripted_method(n, log) for n in ("aa", "bb")}
    rounds = 3
    comp = C.compare([_case(0.1)], methods, runs=rounds, progress=False)
    # each method: its four sweep settings, then the cone steps 1, 3, 12 (glossy case)
    points = [(n, s, 7) for n in methods for s in STEPS] + [(n, 8, c) for n in methods for c in (1, 3, 12)]
    points = [p for n in methods for p in points if p[0] == n]
    n = len(points)
    assert len(log) == n * (1 + rounds)
    assert log[:n] == points  # one compile run of every point first, in order
    for r in range(rounds):
        block = log[n * (1 + r) : n * (2 + r)]
        k = RD.round_start(r, n, rounds)
        assert block == points[k:] + points[:k]  # every point once, round-robin from a moving start
    assert len({log[n * (1 + r)] for r in range(rounds)}) == rounds
    for entry in comp.data["results"] + comp.data["sweep"]:
        assert entry["time_ms"]["rounds"] == rounds


def test_only_the_last_reflection_is_kept(llvm_kernels):
    frame = types.SimpleNamespace(shape=(8, 10))
    made = []

    def method(_frame, settings):
        r = Reflection(np.zeros((8, 10, 3), np.float32), np.zeros((8, 10), np.float32), {"p": 1.0}, {})
        made.append(weakref.ref(r.radiance))
        return r

    p = RD.TimedPoint("m", method, None, "m")
    assert RD.run_rounds(frame, [p], 5, min_rounds=5) == {}  # no early stop
    gc.collect()
    assert len(made) == 6 and [w() is not None for w in made] == [False] * 5 + [True]
    assert p.last.radiance is made[-1]()


# -- the statistics ------------------------------------------------------------------------------

#: Scripted pass times per (steps, run k): k = 0 is the compile run, never counted.
RNG = np.random.default_rng(20)
SCRIPT = {s: RNG.uniform(0.5, 3.0, size=(12, 2)) * s for s in STEPS}


def _scripted(settings, k):
    trace, cone = SCRIPT[settings.steps][k]
    return {"trace": float(trace), "cone": float(cone)}


@pytest.mark.parametrize("rounds", [1, 2, 7, 10])
def test_statistics_of_the_rounds_match_numpy(rounds):
    comp = C.compare([_case()], {"mine": scripted_method("mine", times=_scripted)}, runs=rounds, progress=False)
    sweep = comp.data["sweep"]
    assert len(sweep) == len(STEPS)
    for e in sweep:
        t = e["time_ms"]
        assert min(rounds, RD.MIN_ROUNDS) <= t["rounds"] <= rounds  # a settled point stops early
        runs = SCRIPT[e["settings"]["steps"]][1 : 1 + t["rounds"]]  # the compile run is left out
        totals = runs.sum(axis=1)
        assert t["min"] == pytest.approx(totals.min())
        assert t["median"] == t["total"] == pytest.approx(np.median(totals))
        assert t["q1"] == pytest.approx(np.quantile(totals, 0.25, method="linear"))
        assert t["q3"] == pytest.approx(np.quantile(totals, 0.75, method="linear"))
        assert t["min"] <= t["q1"] <= t["median"] <= t["q3"]
        assert t["passes"] == {
            "trace": pytest.approx(np.median(runs[:, 0])),
            "cone": pytest.approx(np.median(runs[:, 1])),
        }
    (res,) = comp.data["results"]
    assert res["time_ms"] == next(e for e in sweep if e["settings"]["steps"] == 8)["time_ms"]


def test_time_stats_directly():
    t = T.time_stats([4.0, 1.0, 3.0, 2.0], [{"a": 1.0}, {"a": 3.0, "b": 1.0}, {"a": 2.0}, {"a": 4.0}])
    assert t == {
        "total": 2.5,
        "min": 1.0,
        "median": 2.5,
        "q1": 1.75,
        "q3": 3.25,
        "rounds": 4,
        "passes": {"a": 2.5, "b": 0.0},  # a pass missing from a round counts 0 there
    }
    with pytest.raises(ValueError):
        T.time_stats([])


def test_wall_clock_when_no_pass_is_reported():
    def run(frame, settings):
        H, W = frame.shape
        return Reflection(np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.float32), {}, {})

    method = Method("bare", "BARE", FakeSettings, run, lambda: [FakeSettings()])
    comp = C.compare([_case()], {"bare": method}, runs=4, sweep=False, progress=False)
    t = comp.data["results"][0]["time_ms"]
    assert t["passes"] == {} and t["rounds"] == RD.MIN_ROUNDS  # one point: settled after the minimum
    assert 0 < t["min"] <= t["q1"] <= t["median"] <= t["q3"] and t["total"] == t["median"]


# -- the IQR-overlap rule ------------------------------------------------------------------------


def _t(q1, q3, median=None):
    return {"total": median if median is not None else (q1 + q3) / 2, "q1": q1, "q3": q3}


def test_faster_needs_disjoint_interquartile_ranges():
    assert T.faster(_t(1, 2), _t(3, 4)) is True
    assert T.faster(_t(3, 4), _t(1, 2)) is False
    assert T.faster(_t(1, 3), _t(2, 4)) is None  # overlap
    assert T.faster(_t(1, 4), _t(2, 3)) is None  # one inside the other
    assert T.faster(_t(1, 2), _t(2, 3)) is None  # touching ranges overlap
    # a reported time without quartiles (an external method) is one value
    assert T.faster({"total": 1.0, "passes": {}}, _t(2, 3)) is True
    assert T.faster({"total": 2.5, "passes": {}}, _t(2, 3)) is None
    assert T.faster({"total": None, "passes": {}}, _t(2, 3)) is None
    assert T.faster({"total": float("nan")}, _t(2, 3)) is None


def test_ties_in_order():
    times = [_t(1, 2), _t(1.5, 2.5), _t(3, 4), _t(5, 6), _t(5.5, 7)]
    assert T.ties_in_order(times) == [True, True, False, True, True]
    assert T.ties_in_order([]) == [] and T.ties_in_order([_t(1, 2)]) == [False]


def test_sweep_points_that_time_cannot_order_are_flagged():
    """Settings 2 and 4 overlap in time (their IQRs), 8 and 16 stand apart: the sweep is ordered by
    median and the overlapping pair is flagged ``time_tied``."""
    spread = {2: (5.0, 6.0), 4: (5.2, 6.2), 8: (9.0, 9.5), 16: (20.0, 21.0)}
    wiggle = (0.0, 1.0, 0.5, 0.25, 0.75, 0.6, 0.4, 0.1)

    def times(settings, k):
        lo, hi = spread[settings.steps]
        return {"trace": lo + (hi - lo) * wiggle[k % len(wiggle)]}

    comp = C.compare([_case()], {"mine": scripted_method("mine", times=times)}, progress=False)
    by = {e["settings"]["steps"]: e for e in comp.data["sweep"]}
    assert {s: by[s]["time_tied"] for s in STEPS} == {2: True, 4: True, 8: False, 16: False}
    assert T.faster(by[2]["time_ms"], by[4]["time_ms"]) is None
    assert T.faster(by[4]["time_ms"], by[8]["time_ms"]) is True
    ordered = comp.cases[0].sweep["mine"]
    assert [r.settings.steps for r in ordered] == [2, 4, 8, 16]
    assert [r.time_tied for r in ordered] == [True, True, False, False]


# -- defaults, the knob and results.json ---------------------------------------------------------


def test_defaults_are_seven_rounds():
    assert T.DEFAULT_RUNS == 7
    assert build_parser().parse_args(["compare"]).runs == 7
    assert build_parser().parse_args(["report"]).runs == 7
    comp = C.compare([_case()], {"mine": scripted_method("mine")}, sweep=False, progress=False)
    assert comp.data["config"]["timing"]["rounds"] == 7
    assert comp.data["results"][0]["time_ms"]["rounds"] == RD.MIN_ROUNDS  # a lone point is settled


# -- early stop ----------------------------------------------------------------------------------


def _points(times: dict):
    """TimedPoints of one method whose run k of setting `steps` takes ``times[steps](k)`` ms."""
    frame = types.SimpleNamespace(shape=(4, 5))
    seen: dict = {}

    def method(_frame, settings):
        k = seen[settings] = seen.get(settings, -1) + 1
        return Reflection(np.zeros((4, 5, 3), np.float32), np.zeros((4, 5), np.float32), {"p": times[settings](k)}, {})

    return frame, [RD.TimedPoint("m", method, s, f"m {s}") for s in times]


def test_points_apart_stop_at_the_minimum_and_tied_noisy_ones_run_every_round():
    wide = lambda base: lambda k: base * (1.0 + 0.3 * ((k * 7) % 5 - 2))  # +-60 %: a wide IQR
    frame, points = _points(
        {1: lambda k: 1.0 + 0.01 * k, 10: lambda k: 10.0 + 0.01 * k, 20: wide(20.0), 21: wide(21.0)}
    )
    work = []
    assert RD.run_rounds(frame, points, 7, work=lambda done, dropped: work.append((done, dropped))) == {}
    rounds = {p.settings: len(p.totals) for p in points}
    assert rounds == {1: RD.MIN_ROUNDS, 10: RD.MIN_ROUNDS, 20: 7, 21: 7}
    done, dropped = (sum(w[i] for w in work) for i in (0, 1))
    assert done == 4 + sum(rounds.values()) and done + dropped == 4 * (1 + 7)  # the bar's total holds


def test_a_narrow_spread_settles_a_tied_point():
    """Equal times, each round within 1 %: tied for ever, but known: both stop at the minimum."""
    frame, points = _points({1: lambda k: 5.0 + 0.01 * (k % 3), 2: lambda k: 5.0 + 0.01 * ((k + 1) % 3)})
    RD.run_rounds(frame, points, 7)
    assert [len(p.totals) for p in points] == [RD.MIN_ROUNDS] * 2
    assert T.ties_in_order([p.time_ms() for p in sorted(points, key=lambda p: p.time_ms()["median"])]) == [True] * 2


@pytest.mark.parametrize("command", ["compare", "report"])
def test_runs_zero_is_rejected(cli, tmp_path, command):
    placeholder = tmp_path / "placeholder.xml"
    placeholder.write_text("<scene version='3.0.0'/>\n")
    out, cache = tmp_path / "out", tmp_path / "cache"
    argv = [command, "--scenes", "none", "--scene-file", placeholder, "--runs", "0", "--out", out]
    r = cli([*argv, "--cache-dir", cache, "--methods", "sslr", "--no-sweep"])
    assert r.rc == 2
    assert r.err.strip() == f"ssct-harness {command}: error: --runs must be >= 1, got 0"
    assert len(r.err.strip().splitlines()) == 1
    assert not out.exists() and not cache.exists()


def test_runs_help_says_rounds(cli):
    r = cli(["compare", "--help"])
    text = " ".join(r.out.split())
    assert "timed rounds per case" in text and "default: 7" in text


def test_results_json_shapes():
    comp = C.compare([_case(0.1)], {"mine": scripted_method("mine", times=_scripted)}, runs=3, progress=False)
    doc = json.loads(comp.json_text())
    timing = doc["config"]["timing"]
    assert timing["rounds"] == 3 and timing["interleaved"] is True
    assert timing["warmup_runs"] == 1 and timing["statistic"] == "median"
    assert "linear" in timing["spread"]
    machine = doc["config"]["machine"]
    assert {"backend", "cpu", "threads", "cpus", "load_before", "load_after", "note"} <= set(machine)
    assert machine["backend"] in ("llvm", "cuda") and machine["cpu"] and machine["threads"] >= 1
    if machine["backend"] == "llvm":
        assert machine["note"] == "CPU times (Dr.Jit on LLVM) are not GPU times"
    else:
        assert machine["note"].startswith("GPU kernel times on ")
    stats = {"total", "min", "median", "q1", "q3", "rounds", "passes"}
    for e in doc["results"] + doc["sweep"]:
        assert set(e["time_ms"]) == stats and e["time_ms"]["rounds"] == 3
    for e in doc["sweep"]:
        assert set(C.SWEEP_METRICS) <= set(e["interval"]) and isinstance(e["time_tied"], bool)
    # four sweep settings and the cone steps 1, 3 and 12 of the glossy case, each once
    assert sorted((e["settings"]["steps"], e["settings"]["cone_steps"]) for e in doc["sweep"]) == sorted(
        [(s, 7) for s in STEPS] + [(8, c) for c in (1, 3, 12)]
    )


def test_sweep_points_are_scored_against_the_reference_like_the_defaults():
    comp = C.compare([_case(0.1)], {"mine": scripted_method("mine")}, runs=1, progress=False)
    case = comp.cases[0]
    by = {(e["settings"]["steps"], e["settings"]["cone_steps"]): e for e in comp.data["sweep"]}
    for run in case.sweep["mine"] + case.cone_sweep["mine"]:
        want = verdict.score_output(run.test, case.truth, keys=C.SWEEP_METRICS)
        entry = by[(run.settings.steps, run.settings.cone_steps)]
        for k in C.SWEEP_METRICS:
            assert entry["metrics"][k] == pytest.approx(want.metrics[k], rel=1e-6)
            assert entry["interval"][k] == pytest.approx(want.interval[k], rel=1e-6)


def test_point_planning_keeps_each_setting_once():
    m = scripted_method("mine")
    spec = _case(0.1)
    plan = C.plan_points("mine", m, spec, "here", sweep=True, glossy=True)
    assert [p.settings for p in plan.points] == [
        *(FakeSettings(steps=s) for s in STEPS),
        *(FakeSettings(cone_steps=c) for c in (1, 3, 12)),
    ]
    # a cone-step setting that the sweep already has is not run twice
    m2 = Method("two", "TWO", FakeSettings, m.run_fn, lambda: [FakeSettings(), FakeSettings(cone_steps=3)])
    plan2 = C.plan_points("two", m2, spec, "here", sweep=True, glossy=True)
    assert [p.settings.cone_steps for p in plan2.points] == [7, 3, 1, 12]
    assert C.plan_points("mine", m, spec, "here", sweep=False, glossy=True).points[0].settings == FakeSettings()


# -- what is kept from before: determinism warning, failure containment -------------------------


def test_nondeterministic_radiance_is_warned(caplog):
    with caplog.at_level(logging.WARNING, logger="harness.scoring.compare"):
        C.compare([_case()], {"mine": scripted_method("mine", drift=True)}, runs=2, sweep=False, progress=False)
    assert "mine on floor" in caplog.text and "not deterministic" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="harness.scoring.compare"):
        C.compare([_case()], {"mine": scripted_method("mine")}, runs=2, sweep=False, progress=False)
    assert "not deterministic" not in caplog.text


def test_plugin_failing_mid_round_is_dropped_and_the_others_stay_whole():
    log: list = []
    methods = {"good": scripted_method("good", log), "flaky": scripted_method("flaky", log, fail_at=7)}
    comp = C.compare([_case()], methods, runs=3, progress=False)
    assert comp.data["failed"] == [
        {
            "method": "flaky",
            "scene": "floor",
            "roughness": 0.0,
            "error": "flaky on floor (roughness 0, 40x32) failed: RuntimeError: scripted failure",
        }
    ]
    assert comp.data["config"]["methods"] == ["good"]
    assert {e["method"] for e in comp.data["results"] + comp.data["sweep"]} == {"good"}
    assert all(e["time_ms"]["rounds"] == 3 for e in comp.data["sweep"])
    assert sum(1 for n, *_ in log if n == "good") == 4 * 4  # warm + 3 rounds of its 4 points
    assert sum(1 for n, *_ in log if n == "flaky") == 6  # not called again after it failed
    assert set(comp.cases[0].runs) == {"good"}


def test_builtin_method_failure_fails_the_run():
    methods = {"ssct": scripted_method("ssct", fail_at=3)}
    with pytest.raises(HarnessError, match=r"ssct on floor .* failed: RuntimeError: scripted failure"):
        C.compare([_case()], methods, runs=2, progress=False)


def test_external_reported_time_is_kept():
    """A method with ``reported_time_ms`` (an external program's results) keeps that time."""
    inner = scripted_method("ext")
    reported = {"total": 1.5, "passes": {"x": 1.5}, "source": "timings.json"}

    class Reported:
        reported_time_ms = reported

        def __call__(self, frame, settings):
            return inner(frame, settings)

        def default_settings(self):
            return inner.default_settings()

        def sweep(self):
            return [inner.default_settings()]

    comp = C.compare([_case()], {"ext": Reported()}, runs=2, sweep=False, progress=False)
    assert comp.data["results"][0]["time_ms"] == reported


# -- the progress bar ----------------------------------------------------------------------------


def test_progress_counts_calls_and_scores_apart_and_gives_the_time_left(monkeypatch):
    from harness.scoring import progress as P

    clock = iter([0.0] + [0.1 * k for k in range(1, 6)] + [1.5] + [2.0])  # 5 calls of 0.1 s, a 1 s score
    monkeypatch.setattr(P.time, "perf_counter", lambda: next(clock))
    bar = P.Progress(calls=10, scores=3, progress=False)
    assert bar.eta() is None
    for _ in range(5):
        bar.did("call")
    assert bar.eta() is None  # no score has run: no estimate
    bar.did("score")
    assert bar.left == {"call": 5, "score": 2}
    assert bar.eta() == pytest.approx(5 * 0.1 + 2 * 1.0)
    bar.plan("call", -5)  # the rest of the rounds stopped early
    assert bar.eta() == pytest.approx(2 * 1.0)
    bar.close()
