"""The comparison engine: run methods on frames, time them, score them against references.

One *case* is a scene at one resolution and roughness: a :class:`~ssct.frame.Frame`
plus its references (``reflection``, ``reflection_seed2``, ``oracle``, ``ratio_oracle``, ``full``,
``meta``; see ``harness.frames.cache``). For each case the engine

1. times every point of the case (each method's default settings, and with a sweep its
   ``.sweep()`` and cone-step settings) in interleaved rounds (:mod:`harness.scoring.rounds`):
   one compile run of every point, then up to ``runs`` rounds that run every point once,
   round-robin, a point stopping once its place in its method's order by time is beyond the
   noise; each point keeps the median, min and quartiles of its rounds (``time_ms``);
2. scores each point's ``frame.specular_albedo * reflection.radiance`` over the reflective
   pixels against the reference, the one target of every output (:mod:`harness.scoring.verdict`:
   relMSE and HDR-FLIP against both reference seeds, split by screen-space class, with 95 %
   intervals), every metric for the default settings and :data:`SWEEP_METRICS` for the sweep's;
3. ranks the defaults of each case by total and by on-screen HDR-FLIP, tying those whose
   difference is inside its interval (:func:`harness.scoring.verdict.tie_ranks`).

It also scores the oracle and the ratio oracle against the reference (diagnostics: what the
colour buffer holds over the lobe) and the second-seed reference against the first (the
reference's noise, flagged above :data:`harness.frames.adaptive.NOISE_TARGET`).

:func:`compare` returns a :class:`Comparison`: ``.data`` is the JSON document written as
``results.json``, the :class:`~harness.scoring.document.ResultsDocument` that each case's step
returned its :class:`~harness.scoring.document.CaseEntries` to; ``.cases`` keep the images the
report shows.
Nothing here renders with Mitsuba; :func:`harness.frames.cases.mitsuba_cases` builds the cases
from ``scenes`` and ``harness.frames.cache`` lazily.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import logging
import math
import platform
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from harness.errors import HarnessError
from harness.frames.adaptive import NOISE_TARGET
from harness.frames.backend import versions
from harness.frames.cases import CaseSpec
from harness.io.atomic import write_atomically
from harness.io.jsonable import jsonable
from harness.io.labels import roughness_label
from harness.scoring import metrics
from harness.scoring.budget import budget_view, sample_key
from harness.scoring.document import CaseEntries, ResultsDocument
from harness.scoring.fronts import pareto_front
from harness.scoring.plugins import PluginError
from harness.scoring.progress import Progress
from harness.scoring.rounds import CONE_STEPS, MIN_ROUNDS, PRECISION, MethodPlan, plan_points, run_rounds
from harness.scoring.timing import DEFAULT_RUNS, QUANTILE_METHOD, load_average, machine_info, ties_in_order
from harness.scoring.verdict import HEADLINE, VERDICT_CONFIG, Truth, score_output, tie_ranks
from ssct import METHODS

log = logging.getLogger(__name__)

__all__ = [
    "ScoredCase",
    "MethodRun",
    "Comparison",
    "compare",
    "MethodPlan",
    "plan_points",
    "pareto_front",
    "write_atomically",
    "load_average",
    "SWEEP_METRICS",
    "flip_evaluations",
    "CONE_STEPS",
    "RANK_METRIC",
    "NOISE_TARGET",
]

#: What sweep points are scored with (the plot and the sweep tables show these; FLIP's HDR mode is
#: most of the scoring time, so the other metrics are computed for the default settings only).
SWEEP_METRICS = HEADLINE
#: What results.json's ``rank`` (total error) and ``rank_on_screen`` (the error on the pixels whose
#: lobe is on screen) rank by, within each case; lower is better, ties by the difference interval.
RANK_METRIC = "flip_hdr"


@dataclasses.dataclass
class MethodRun:
    """One method at one setting on one case."""

    method: str
    settings: Any
    reflection: Any  #: the last timed run's Reflection
    test: np.ndarray  #: frame.specular_albedo * reflection.radiance
    time_ms: dict  #: {"total", "min", "median", "q1", "q3", "rounds", "passes": {name: ms}}
    metrics: dict  #: against the reference (the totals of ``score``)
    score: Any = None  #: the harness.scoring.verdict.Score: classes, intervals, bootstrap samples, maps
    #: its IQR overlaps that of the method's next faster or next slower setting on the case
    #: (:func:`harness.scoring.timing.ties_in_order`): time does not rank them apart
    time_tied: bool = False
    rank: tuple | None = None  #: (rank, rank_on_screen) of a default, as results.json has them

    def on_screen(self, key: str = RANK_METRIC) -> float | None:
        """Its error ``key`` on the on-screen class (None without classes or on-screen pixels)."""
        c = (self.score.classes or {}).get("on_screen") if self.score is not None else None
        return None if c is None or c["metrics"] is None else c["metrics"][key]


@dataclasses.dataclass
class ScoredCase:
    """A loaded, scored case: what the report draws for one scene and roughness."""

    scene: str
    description: str
    roughness: float | str  #: a GGX alpha, or "scene" (its own materials, harness.io.labels)
    resolution: tuple[int, int]
    frame: Any
    references: Any
    oracle_metrics: dict
    noise_metrics: dict  #: the second seed against the first, with ``target`` and ``converged``
    runs: dict  #: method name -> MethodRun at the default settings
    sweep: dict  #: method name -> list of MethodRun, cheapest first
    cone_sweep: dict = dataclasses.field(default_factory=dict)  #: name -> runs by increasing cone_steps
    truth: Any = None  #: the harness.scoring.verdict.Truth the runs were scored against
    diagnostic_scores: dict = dataclasses.field(default_factory=dict)  #: "oracle", "ratio oracle" -> Score

    @property
    def mask(self) -> np.ndarray:
        return self.frame.reflective


@dataclasses.dataclass
class Comparison:
    data: dict  #: the results.json document
    cases: list  #: list of ScoredCase

    def json_text(self) -> str:
        """The results.json text: strict JSON (non-finite numbers, e.g. an infinite PSNR, are null)."""
        return json.dumps(jsonable(self.data), indent=1, allow_nan=False) + "\n"


# -- helpers ----------------------------------------------------------------


def settings_dict(settings) -> dict:
    return jsonable(dataclasses.asdict(settings)) if dataclasses.is_dataclass(settings) else {}


def _rank_results(entries: list, runs: dict) -> None:
    """Give each results.json entry of one case its ``rank`` (HDR-FLIP, total) and
    ``rank_on_screen`` (HDR-FLIP on the on-screen class; None without one): competition ranks
    where a method ties with the best of its group when their difference interval contains 0."""
    total = tie_ranks(
        {m: r.metrics[RANK_METRIC] for m, r in runs.items()},
        {m: r.score.sample(RANK_METRIC) for m, r in runs.items()},
    )
    on = {m: r.on_screen() for m, r in runs.items()}
    on_rank = (
        tie_ranks(on, {m: r.score.sample(RANK_METRIC, "on_screen") for m, r in runs.items()})
        if any(v is not None for v in on.values())
        else {}
    )
    for e in entries:
        e["rank"], e["rank_on_screen"] = total[e["method"]], on_rank.get(e["method"])
        runs[e["method"]].rank = (e["rank"], e["rank_on_screen"])


def _versions() -> dict:
    v = {"python": platform.python_version(), "numpy": np.__version__}
    try:
        v.update(versions())
    except ImportError:
        try:
            import drjit  # deferred: optional dependency: the fallback where versions() cannot import

            v["drjit"] = drjit.__version__
        except ImportError:
            pass
    v.update(metrics.METRIC_CONFIG["versions"])
    return v


# -- the engine -------------------------------------------------------------


def compare(
    specs: Iterable[CaseSpec],
    methods: dict,
    *,
    sweep: bool = True,
    runs: int = DEFAULT_RUNS,
    backend: str = "cpu",
    progress: bool | None = None,
    extra_config: dict | None = None,
) -> Comparison:
    """Run, time and score every method on every case.

    Parameters
    ----------
    specs : iterable of CaseSpec
        Cases to load, in order (each is loaded when its turn comes).
    methods : dict
        Name -> method (``ssct.methods.METHODS`` values: callable as
        ``method(frame, settings)``, with ``default_settings()`` and ``sweep()``).
    sweep : bool
        Also run each method's ``.sweep()`` settings (error against time).
    runs : int
        Timed rounds per case after one compile run of every point; each round runs every
        point once (``time_ms``: median, min, q1, q3 of the rounds).
    backend : str
        Recorded in the config (``config.machine.backend`` is the Dr.Jit backend the kernels ran on).
    progress : bool or None
        The bar (:class:`harness.scoring.progress.Progress`: calls and scores, and the time
        left): None shows it on a terminal only, True always, False never.
    extra_config : dict, optional
        Merged into ``config`` (spp, command line...).

    Returns
    -------
    Comparison

    Raises
    ------
    HarnessError
        If a method fails, returns a wrong shape, or any non-finite or negative
        radiance (naming method, scene, roughness and the count).
    """
    specs = list(specs)
    _check_fallbacks(specs, methods)
    guess = sum(len(m.sweep()) if sweep else 1 for m in methods.values())  # points per case, corrected per case
    doc = ResultsDocument(_config(methods, backend, runs, sweep))
    if extra_config:
        doc.config.update(extra_config)
    doc.config["machine"] = machine_info()
    cases = []
    bar = Progress(len(specs) * guess * (1 + runs), len(specs) * guess, progress)
    try:
        for spec in specs:
            bar.status(f"{spec.scene} r={roughness_label(spec.roughness)}: references")
            t0 = time.perf_counter()
            frame, refs = spec.load()
            t1 = time.perf_counter()
            case, entries = _score_case(spec, frame, refs, methods, (sweep, runs, guess), bar, doc.failed_methods())
            cases.append(case)
            doc.cases.append(entries)
            log.info(
                "%s (roughness %s): references %.1f s, methods and scores %.1f s",
                spec.scene,
                roughness_label(spec.roughness),
                t1 - t0,
                time.perf_counter() - t1,
            )
    finally:
        bar.close()
    doc.config["machine"]["load_after"] = load_average()
    doc.config["flip_evaluations"] = flip_evaluations(cases)
    doc = _drop_failed(doc, cases)
    # which method and setting at which frame budget, and whether it is separated from the next
    doc.budget = budget_view(doc.to_json(), RANK_METRIC, samples=bootstrap_samples(cases))
    return Comparison(doc.to_json(), cases)


def _check_fallbacks(specs: list, methods: dict) -> None:
    """HarnessError, before any case loads, for a method whose ``fallback`` names a map that a
    case's Frame will not have (``environment`` on a scene without an envmap or constant emitter,
    ``probe`` without ``--probe``)."""
    for spec in specs:
        if spec.fallbacks is None:
            continue
        for name, method in methods.items():
            wanted = getattr(getattr(method, "default_settings", lambda: None)(), "fallback", None)
            if wanted in ("environment", "probe") and wanted not in spec.fallbacks:
                why = "has no envmap or constant emitter" if wanted == "environment" else "has no probe (--probe)"
                raise HarnessError(
                    f"{name}: fallback={wanted!r}, but {spec.scene} (roughness {roughness_label(spec.roughness)}) "
                    f"{why}; nothing was rendered"
                )


def bootstrap_samples(cases: list) -> dict:
    """{:func:`harness.scoring.budget.sample_key`: {"total": ..., "on_screen": ...}}: the
    bootstrap samples of :data:`RANK_METRIC` of every scored run of ``cases`` (defaults, sweep
    and cone-step points), for the budget view's ``separated``."""
    out = {}
    for case in cases:
        runs = [*case.runs.values(), *(r for d in (case.sweep, case.cone_sweep) for l in d.values() for r in l)]
        for r in runs:
            entry = {"scene": case.scene, "roughness": case.roughness, "method": r.method}
            key = sample_key(dict(entry, settings=settings_dict(r.settings)))
            out[key] = {"total": r.score.sample(RANK_METRIC), "on_screen": r.score.sample(RANK_METRIC, "on_screen")}
    return out


def flip_evaluations(cases: list) -> dict:
    """results.json's ``config.flip_evaluations``: the HDR-FLIP maps the scoring of the cases'
    outputs computed (``hdr_maps``: one per distinct output and reference seed), the outputs it
    scored and how many of them were distinct (by ``harness.scoring.verdict.output_digest``)."""
    maps = sum(c.truth.flip_evaluations for c in cases)
    return {
        "hdr_maps": maps,
        "outputs_scored": sum(c.truth.outputs_scored for c in cases),
        "distinct_outputs": maps // 2,
        "rule": "one HDR-FLIP map per distinct output and reference seed; identical outputs share a score",
    }


def _config(methods: dict, backend: str, runs: int, sweep: bool) -> dict:
    """results.json's ``config``: versions, backend, metrics, timing, sweep, verdict, methods, date
    (the machine is added by the caller)."""
    return {
        "versions": _versions(),
        "backend": backend,
        "metrics": metrics.metric_config(),
        "timing": {
            "rounds": runs,
            "runs": runs,
            "interleaved": True,
            "order": "one compile run of every point of a case, then the rounds: each runs every "
            "point once, round-robin, the start moving each round",
            "warmup_runs": 1,
            "statistic": "median",
            "spread": f"q1, q3: numpy.quantile, method {QUANTILE_METHOD!r}",
            "ties": "two points whose [q1, q3] overlap are not ranked apart by time (time_tied)",
            "early_stop": f"after {MIN_ROUNDS} rounds a point stops once its [q1, q3] is apart from its "
            f"method's next faster and next slower setting, or spans at most {PRECISION:.0%} of its median; "
            "time_ms.rounds says how many it ran",
            "source": "sum of Reflection.timings_ms (Dr.Jit kernel history), "
            "wall clock when a method reports no passes",
        },
        "sweep": sweep,
        "sweep_metrics": list(SWEEP_METRICS),
        "verdict": VERDICT_CONFIG,
        "noise_target": {"relmse": NOISE_TARGET, "of": "reference_noise[].metrics.relmse"},
        "cone_steps": list(CONE_STEPS),
        "methods": list(methods),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def _builtin_names() -> set:
    return set(METHODS)


def _drop_failed(doc: ResultsDocument, cases: list) -> ResultsDocument:
    """The document without the methods that failed (:meth:`ResultsDocument.without_failed`), and
    the cases without them (so the report shows the others whole); PluginError when no method is
    left."""
    failed = doc.failed_methods()
    if not failed:
        return doc
    doc = doc.without_failed()
    if not doc.config["methods"]:
        first = next(f for c in doc.cases for f in c.failed)
        raise PluginError(first["error"] + " (no other method ran; nothing was written)")
    for case in cases:
        for d in (case.runs, case.sweep, case.cone_sweep):
            for m in failed:
                d.pop(m, None)
    return doc


def _check_case(spec, frame, refs) -> str:
    """HarnessError unless the frame and its references fit the case; returns the case's name."""
    where = f"{spec.scene} (roughness {roughness_label(spec.roughness)}, {spec.resolution[0]}x{spec.resolution[1]})"
    H, W = frame.shape
    if (W, H) != tuple(spec.resolution):
        raise HarnessError(f"{where}: frame is {W}x{H}, expected {spec.resolution[0]}x{spec.resolution[1]}")
    for name in ("reflection", "reflection_seed2", "oracle"):
        a = np.asarray(getattr(refs, name))
        if a.shape != (H, W, 3):
            raise HarnessError(f"{where}: references.{name} has shape {a.shape}, expected {(H, W, 3)}")
        if metrics.count_nonfinite(a):
            raise HarnessError(
                f"{where}: references.{name} has {metrics.count_nonfinite(a)} non-finite or negative pixels"
            )
    if not frame.reflective.any():
        raise HarnessError(f"{where}: the frame has no reflective pixel; nothing to score")
    return where


def _score_case(spec, frame, refs, methods, timing, bar, failed: set) -> tuple[ScoredCase, CaseEntries]:
    """Check, time (interleaved rounds over every point of every method) and score one case;
    ``timing`` = (sweep, runs, the points per case ``bar`` was told of); `failed`: the methods that
    failed on an earlier case. Returns the case and its results.json entries."""
    sweep, runs, guess = timing
    where = _check_case(spec, frame, refs)
    H, W = frame.shape
    mask = frame.reflective
    truth = Truth.of(refs, mask, where)
    entries, oracle_m, noise_m, diagnostics = _score_references(spec, refs, truth, where)

    glossy = bool((np.asarray(frame.roughness)[mask] > 0).any())
    todo = {n: m for n, m in methods.items() if n not in failed}  # failed on an earlier case: not run again
    contain = set(todo) - _builtin_names()  # a built-in method that fails is a bug of this repository
    plans, lost = {}, {}
    for name, method in todo.items():
        try:
            plans[name] = plan_points(name, method, spec, where, sweep, glossy, frame)
        except HarnessError as e:
            if name not in contain:
                raise
            lost[name] = str(e)
    points = [p for plan in plans.values() for p in plan.points]
    bar.plan("call", (len(points) - guess) * (1 + runs))
    bar.plan("score", len(points) - guess)
    postfix = f"{spec.scene} r={roughness_label(spec.roughness)}"

    def say(text):
        bar.status(f"{postfix}: {text}")

    def work(done, dropped):
        if dropped:
            bar.plan("call", -dropped)
        if done:
            bar.did("call", done)

    lost.update(run_rounds(frame, points, runs, contain=contain, say=say, work=work))
    case_runs, case_sweep, case_cone = {}, {}, {}
    for name, plan in plans.items():
        if name not in lost:
            try:
                bar.status(f"{postfix}: scoring {name}")
                result, swept = _score_plan(plan, spec, frame, truth, (case_runs, case_sweep, case_cone), bar.did)
                entries.results.append(result)
                entries.sweep += swept
            except HarnessError as e:
                if name not in contain:
                    raise
                lost[name] = str(e)
        else:
            bar.plan("score", -len(plan.points))  # a lost method's points are not scored
    for name, error in lost.items():
        log.debug("%s", error)
        entries.failed.append({"method": name, "scene": spec.scene, "roughness": spec.roughness, "error": error})
    entries.results = [e for e in entries.results if e["method"] not in lost]
    entries.sweep = [e for e in entries.sweep if e["method"] not in lost]
    _rank_results(entries.results, case_runs)
    case = ScoredCase(
        spec.scene,
        spec.description,
        spec.roughness,
        (W, H),
        frame,
        refs,
        oracle_m,
        noise_m,
        case_runs,
        case_sweep,
        case_cone,
        truth,
        diagnostics,
    )
    return case, entries


def _score_references(spec, refs, truth, where: str) -> tuple:
    """Score what a case's references say about themselves: the oracle and the ratio oracle
    against the reference (diagnostics) and the second seed against the first (the noise, with
    ``target`` and ``converged``, warned about when over the target). Returns (the case's
    :class:`CaseEntries`, its results still to come; the oracle's metrics; the noise metrics;
    {"oracle", "ratio oracle": Score})."""
    mask = truth.mask
    H, W = mask.shape
    key = {"scene": spec.scene, "resolution": [W, H], "roughness": spec.roughness}
    oracle = score_output(refs.oracle, truth, label=f"oracle of {where}")
    oracle_entry = dict(key, pixels=int(mask.sum()), **_score_fields(oracle))  # pixels: reflective
    diagnostics = {"oracle": oracle}
    ratio_entry = None
    if getattr(refs, "visible_weight", None) is not None:
        ratio = score_output(refs.ratio_oracle, truth, keys=HEADLINE, label=f"ratio oracle of {where}")
        ratio_entry = dict(key, **_score_fields(ratio))
        diagnostics["ratio oracle"] = ratio
    noise_m = metrics.score(refs.reflection_seed2, truth.r1, mask, label=f"second-seed reference of {where}")
    noise_m.update(target=NOISE_TARGET, converged=bool(noise_m["relmse"] <= NOISE_TARGET))
    if not noise_m["converged"]:
        log.warning(
            "%s: the reference noise (two-seed relMSE %.2g) is over the target %.0e; ranks there are weaker "
            "(render it again with more --spp)",
            where,
            noise_m["relmse"],
            NOISE_TARGET,
        )
    adaptive = (getattr(refs, "meta", None) or {}).get("adaptive")
    entries = CaseEntries(oracle_entry, ratio_entry, dict(key, metrics=noise_m, adaptive=adaptive))
    return entries, oracle.metrics, noise_m, diagnostics


def _score_fields(score) -> dict:
    """A Score's results.json fields: ``metrics`` (the totals), ``classes`` and ``interval``."""
    return {"metrics": score.metrics, "classes": score.classes, "interval": score.interval}


def _measured_run(plan, point, frame, truth) -> MethodRun:
    """A measured point scored against the case's ``truth`` (every metric for the default
    settings, :data:`SWEEP_METRICS` for the others)."""
    keys = metrics.METRIC_KEYS if point.settings == plan.default else SWEEP_METRICS
    refl = point.last
    test = np.asarray(frame.specular_albedo, dtype=np.float32) * np.asarray(refl.radiance, dtype=np.float32)
    run = MethodRun(plan.name, point.settings, refl, test, point.time_ms(), {})
    run.score = score_output(test, truth, keys=keys, label=point.label)
    run.metrics = run.score.metrics
    return run


def _score_plan(plan, spec, frame, truth, out, tick) -> tuple[dict, list]:
    """Score one method's measured points against the case's ``truth`` into ``out`` = (case_runs,
    case_sweep, case_cone); ``tick("score")`` after each point. Returns its results.json entries:
    the default's (unranked) and the other points'."""
    case_runs, case_sweep, case_cone = out
    W, H = spec.resolution
    runs = []
    for p in plan.points:
        runs.append(_measured_run(plan, p, frame, truth))
        tick("score")
    ordered = sorted(runs, key=_time_key)
    for run, tied in zip(ordered, ties_in_order([r.time_ms for r in ordered])):
        run.time_tied = tied  # its place in the order by time is within the IQRs
    default = next(r for r in runs if r.settings == plan.default)
    case_runs[plan.name] = default
    result = dict(
        scene=spec.scene,
        method=plan.name,
        resolution=[W, H],
        roughness=spec.roughness,
        settings=settings_dict(default.settings),
        **_score_fields(default.score),
        time_ms=default.time_ms,
        trace=trace_counts(default.reflection),
        **work_counts(default.reflection),
    )
    entries = []
    if plan.swept:
        swept = [r for r in runs if r.settings in plan.swept]
        case_sweep[plan.name] = sorted(swept, key=_time_key)
        entries += [_sweep_entry(spec, plan.name, r) for r in swept]
    if plan.cone:
        cone = [r for r in runs if r.settings in plan.cone]
        entries += [_sweep_entry(spec, plan.name, r) for r in cone if r.settings not in plan.swept]
        case_cone[plan.name] = sorted([default, *cone], key=lambda r: r.settings.cone_steps)
    return result, entries


def _time_key(run) -> tuple:
    """Order by median time; a point without a time (an external method that reported none) last."""
    t = run.time_ms.get("total")
    ok = t is not None and math.isfinite(float(t))
    return (not ok, float(t) if ok else 0.0)


#: The counts of a Reflection's diagnostics that results.json keeps per run (``trace``).
TRACE_COUNTS = ("rays", "hits", "unfinished")


def trace_counts(reflection) -> dict | None:
    """What the run traced, from its diagnostics: ``rays`` (traced rays), ``hits`` (rays that found
    a valid hit) and ``unfinished`` ({pass: rays whose iteration budget ran out}); None for a
    method that reports none of them (a plugin, an external result)."""
    diag = getattr(reflection, "diagnostics", None) or {}
    out = {k: jsonable(diag[k]) for k in TRACE_COUNTS if k in diag}
    return out or None


def _int_counts(value) -> dict | None:
    """A {name: int} dict as it is; None for anything else."""
    ok = isinstance(value, dict) and all(
        isinstance(k, str) and isinstance(v, (int, np.integer)) and not isinstance(v, bool) for k, v in value.items()
    )
    return {k: int(v) for k, v in value.items()} if ok else None


def work_counts(reflection) -> dict:
    """The run's work counters (``ssct.work``) for a results.json entry: ``work`` (flat integer
    totals, ``fetches`` and ``rays`` among them) and ``work_passes`` ({pass: {counter: int}}),
    from ``diagnostics['work']`` and ``['work_passes']``; each None for a method that reports
    none, or not as integers (a plugin, an external result)."""
    diag = getattr(reflection, "diagnostics", None) or {}
    work = _int_counts(diag.get("work"))
    raw = diag.get("work_passes")
    passes = {str(k): _int_counts(v) for k, v in raw.items()} if isinstance(raw, dict) else None
    if work is None or passes is None or any(v is None for v in passes.values()):
        passes = None
    return {"work": work, "work_passes": passes if work is not None else None}


def _sweep_entry(spec, name, run) -> dict:
    return dict(
        scene=spec.scene,
        method=name,
        roughness=spec.roughness,
        settings=settings_dict(run.settings),
        time_ms=run.time_ms,
        time_tied=run.time_tied,
        **_score_fields(run.score),
        trace=trace_counts(run.reflection),
        **work_counts(run.reflection),
    )
