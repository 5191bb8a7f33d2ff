"""The comparison engine: run methods on frames, time them, score them against references.

One *case* is a scene at one resolution and roughness: a :class:`~ssct.frame.Frame`
plus its references (``reflection``, ``reflection_seed2``, ``oracle``, ``ratio_oracle``, ``full``,
``meta``; see ``harness.frames.cache``). For each case the engine

1. times every point of the case (each method's default settings, and with a sweep its
   ``.sweep()`` and cone-step settings) in interleaved rounds (:mod:`harness.scoring.rounds`):
   one compile run of every point, then ``runs`` rounds that run every point once, round-robin;
   each point keeps the median, min and quartiles of its rounds (``time_ms``);
2. scores each point's ``frame.specular_albedo * reflection.radiance`` over the reflective
   pixels against the reference and against both screen-space limits, the oracle and the ratio
   oracle, every metric for the default settings and :data:`SWEEP_METRICS` for the sweep's; its
   *own* error is against the limit its estimator follows (``Method.limit``,
   :mod:`harness.scoring.oracles`).

It also scores the oracle against the reference (what screen space cannot see)
and the second-seed reference against the first (the reference's noise floor).

:func:`compare` returns a :class:`Comparison`: ``.data`` is the JSON document
written as ``results.json``; ``.cases`` keep the images the report shows.
Nothing here renders with Mitsuba; :func:`mitsuba_cases` builds the cases from
``scenes`` and ``harness.frames.cache`` lazily.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import logging
import math
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from harness.errors import HarnessError
from harness.io.atomic import write_atomically
from harness.io.jsonable import jsonable
from harness.io.labels import roughness_alpha, roughness_label
from harness.scoring import metrics
from harness.scoring.budget import budget_view
from harness.scoring.fronts import pareto_front
from harness.scoring.oracles import case_limits, limit_fields, method_limit
from harness.scoring.rounds import CONE_STEPS, MethodPlan, plan_points, run_rounds
from harness.scoring.timing import DEFAULT_RUNS, QUANTILE_METHOD, load_average, machine_info, ties_in_order

log = logging.getLogger(__name__)

__all__ = [
    "CaseSpec",
    "ScoredCase",
    "MethodRun",
    "Comparison",
    "compare",
    "MethodPlan",
    "plan_points",
    "score_point",
    "pareto_front",
    "ranks",
    "mitsuba_cases",
    "write_atomically",
    "load_average",
    "SWEEP_METRICS",
    "CONE_STEPS",
    "RANK_METRIC",
    "RANK_TOLERANCE",
]

#: What sweep points are scored with (the plot and the sweep tables show these; FLIP's HDR mode is
#: most of the scoring time, so the other metrics are computed for the default settings only).
SWEEP_METRICS = ("relmse", "flip_hdr")
#: What results.json's ``rank`` (total error, against the reference) and ``rank_own`` (the method's
#: own error, against the oracle) rank by, within each case; lower is better.
RANK_METRIC = "flip_hdr"
#: Scores within this relative difference of the best of their group share its rank.
RANK_TOLERANCE = 0.005


@dataclasses.dataclass(frozen=True)
class CaseSpec:
    """A case to load: ``load()`` returns ``(frame, references)`` (rendered or from the cache)."""

    scene: str
    roughness: float | str  #: a GGX alpha, or "scene" (its own materials, harness.io.labels)
    resolution: tuple[int, int]
    load: Callable[[], tuple[Any, Any]]
    description: str = ""


@dataclasses.dataclass
class MethodRun:
    """One method at one setting on one case."""

    method: str
    settings: Any
    reflection: Any  #: the last timed run's Reflection
    test: np.ndarray  #: frame.specular_albedo * reflection.radiance
    time_ms: dict  #: {"total", "min", "median", "q1", "q3", "rounds", "passes": {name: ms}}
    metrics: dict  #: against the reference
    metrics_vs_oracle: dict | None = None
    limits: dict | None = None  #: results.json's limit fields (oracles.limit_fields): limit, own, below_limit...
    #: its IQR overlaps that of the method's next faster or next slower setting on the case
    #: (:func:`harness.scoring.timing.ties_in_order`): time does not rank them apart
    time_tied: bool = False

    @property
    def own(self) -> dict | None:
        """The metrics against the limit the method follows (``limits["own"]``); the oracle's for a
        run scored without limits."""
        return self.metrics_vs_oracle if self.limits is None else self.limits["own"]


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
    noise_metrics: dict
    runs: dict  #: method name -> MethodRun at the default settings
    sweep: dict  #: method name -> list of MethodRun, cheapest first
    cone_sweep: dict = dataclasses.field(default_factory=dict)  #: name -> runs by increasing cone_steps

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


def ranks(values: dict, higher_better: bool = False, rel_tol: float = 0.0) -> dict:
    """Competition ranks (1 = best). Values within `rel_tol` (relative) of the best value of
    their group share its rank: differences that small are not worth an ordering."""
    items = sorted(values.items(), key=lambda kv: -kv[1] if higher_better else kv[1])
    out, lead, r = {}, None, 0
    for i, (k, v) in enumerate(items):
        if lead is None or abs(v - lead) > rel_tol * max(abs(lead), 1e-12):
            r, lead = i + 1, v
        out[k] = r
    return out


def _rank_results(entries: list, runs: dict) -> None:
    """Give each results.json entry of one case its ``rank`` (HDR-FLIP against the reference) and
    ``rank_own`` (HDR-FLIP against the limit it follows, ``own``: the part the method itself gets wrong)."""
    total = ranks({m: r.metrics[RANK_METRIC] for m, r in runs.items()}, rel_tol=RANK_TOLERANCE)
    own = ranks({m: r.own[RANK_METRIC] for m, r in runs.items()}, rel_tol=RANK_TOLERANCE)
    for e in entries:
        e["rank"], e["rank_own"] = total[e["method"]], own[e["method"]]


def _versions() -> dict:
    v = {"python": platform.python_version(), "numpy": np.__version__}
    try:
        from harness.frames.backend import versions

        v.update(versions())
    except ImportError:
        try:
            import drjit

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
        tqdm's ``disable`` is ``not progress``; None shows a bar on a terminal only.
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
    from tqdm import tqdm

    specs = list(specs)
    points = {name: (len(m.sweep()) if sweep else 1) for name, m in methods.items()}
    total_steps = len(specs) * (1 + sum(points.values()))
    data = _new_document(methods, backend, runs, sweep)
    if extra_config:
        data["config"].update(extra_config)
    data["config"]["machine"] = machine_info()
    cases = []
    bar = tqdm(
        total=total_steps,
        disable=None if progress is None else not progress,
        unit="step",
        desc="compare",
        dynamic_ncols=True,
    )
    try:
        for spec in specs:
            bar.set_postfix_str(f"{spec.scene} r={roughness_label(spec.roughness)}: references")
            t0 = time.perf_counter()
            frame, refs = spec.load()
            t1 = time.perf_counter()
            case = _score_case(spec, frame, refs, methods, sweep, runs, bar, data)
            cases.append(case)
            log.info(
                "%s (roughness %s): references %.1f s, methods and scores %.1f s",
                spec.scene,
                roughness_label(spec.roughness),
                t1 - t0,
                time.perf_counter() - t1,
            )
    finally:
        bar.close()
    data["config"]["machine"]["load_after"] = load_average()
    _drop_failed(data, cases)
    data["budget"] = budget_view(data, RANK_METRIC)  # which method and setting at which frame budget
    return Comparison(data, cases)


def _new_document(methods: dict, backend: str, runs: int, sweep: bool) -> dict:
    """An empty results.json document: its config (versions, backend, metrics, timing, sweep,
    methods, date) and the lists the cases fill."""
    return {
        "config": {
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
                "source": "sum of Reflection.timings_ms (Dr.Jit kernel history), "
                "wall clock when a method reports no passes",
            },
            "sweep": sweep,
            "sweep_metrics": list(SWEEP_METRICS),
            "cone_steps": list(CONE_STEPS),
            "methods": list(methods),
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        },
        "results": [],
        "oracle": [],
        "ratio_oracle": [],  #: like oracle[], where the case has a ratio oracle
        "reference_noise": [],
        "sweep": [],
        "failed": [],  #: plugin methods that failed: {method, scene, roughness, error}; dropped when empty
    }


def _builtin_names() -> set:
    from ssct import METHODS

    return set(METHODS)


def _drop_failed(data: dict, cases: list) -> None:
    """Take the methods in ``data["failed"]`` out of the results, the sweeps and the cases (so the
    report shows the others whole); PluginError when no method is left. No failure: no key."""
    failed = {f["method"] for f in data["failed"]}
    if not failed:
        del data["failed"]
        return
    data["config"]["methods"] = [m for m in data["config"]["methods"] if m not in failed]
    if not data["config"]["methods"]:
        from harness.scoring.plugins import PluginError

        raise PluginError(data["failed"][0]["error"] + " (no other method ran; nothing was written)")
    for key in ("results", "sweep"):
        data[key] = [r for r in data[key] if r["method"] not in failed]
    for case in cases:
        for d in (case.runs, case.sweep, case.cone_sweep):
            for m in failed:
                d.pop(m, None)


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


def _score_case(spec, frame, refs, methods, sweep, runs, bar, data) -> ScoredCase:
    """Check, time (interleaved rounds over every point of every method) and score one case."""
    where = _check_case(spec, frame, refs)
    H, W = frame.shape
    mask = frame.reflective
    ref = np.asarray(refs.reflection, dtype=np.float32)
    key = {"scene": spec.scene, "resolution": [W, H], "roughness": spec.roughness}
    oracle_m = metrics.score(refs.oracle, ref, mask, label=f"oracle of {where}")
    noise_m = metrics.score(refs.reflection_seed2, ref, mask, label=f"second-seed reference of {where}")
    data["oracle"].append(dict(key, metrics=oracle_m, pixels=int(mask.sum())))  # reflective pixels
    lim = case_limits(refs, ref, mask, where, oracle_m)
    if lim.scores["ratio_oracle"] is not None:
        data["ratio_oracle"].append(dict(key, metrics=lim.scores["ratio_oracle"]))
    data["reference_noise"].append(dict(key, metrics=noise_m))
    bar.update(1)

    glossy = bool((np.asarray(frame.roughness)[mask] > 0).any())
    failed = {f["method"] for f in data["failed"]}
    todo = {n: m for n, m in methods.items() if n not in failed}  # failed on an earlier case: not run again
    contain = set(todo) - _builtin_names()  # a built-in method that fails is a bug of this repository
    plans, lost = {}, {}
    for name, method in todo.items():
        try:
            plans[name] = plan_points(name, method, spec, where, sweep, glossy)
        except HarnessError as e:
            if name not in contain:
                raise
            lost[name] = str(e)
    points = [p for plan in plans.values() for p in plan.points]
    bar.total += len(points) - sum(len(m.sweep()) if sweep else 1 for m in methods.values())  # compare's guess
    bar.refresh()
    postfix = f"{spec.scene} r={roughness_label(spec.roughness)}"

    def say(text):
        bar.set_postfix_str(f"{postfix}: {text}")

    lost.update(run_rounds(frame, points, runs, contain=contain, say=say))
    case_runs, case_sweep, case_cone = {}, {}, {}
    first = len(data["results"])  # this case's entries start here
    for name, plan in plans.items():
        if name not in lost:
            try:
                bar.set_postfix_str(f"{postfix}: scoring {name}")
                _score_plan(plan, spec, frame, (refs, lim), data, (case_runs, case_sweep, case_cone))
            except HarnessError as e:
                if name not in contain:
                    raise
                lost[name] = str(e)
        bar.update(len(plan.points))
    for name, error in lost.items():
        log.debug("%s", error)
        data["failed"].append({"method": name, "scene": spec.scene, "roughness": spec.roughness, "error": error})
    _rank_results(data["results"][first:], case_runs)
    return ScoredCase(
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
    )


def score_point(test, image, mask, label: str, keys=SWEEP_METRICS) -> dict:
    """The metrics in `keys` of one point's output `test` against one `image` (the reference, an
    oracle) over the reflective pixels: the one place a point is scored against an image."""
    return metrics.score(test, np.asarray(image, np.float32), mask, label=label, keys=keys)


def _measured_run(plan, point, frame, refs, lim) -> MethodRun:
    """A measured point scored against the reference and both limits of the case (``lim``, every
    metric for the default settings, :data:`SWEEP_METRICS` for the others)."""
    keys = metrics.METRIC_KEYS if point.settings == plan.default else SWEEP_METRICS
    refl = point.last
    test = np.asarray(frame.specular_albedo, dtype=np.float32) * np.asarray(refl.radiance, dtype=np.float32)
    mask = frame.reflective
    run = MethodRun(plan.name, point.settings, refl, test, point.time_ms(), {})
    run.metrics = score_point(test, refs.reflection, mask, point.label, keys)
    run.limits = limit_fields(test, run.metrics, method_limit(point.method), lim, keys, point.label)
    run.metrics_vs_oracle = run.limits["metrics_vs_oracle"]
    return run


def _score_plan(plan, spec, frame, scoring, data, out) -> None:
    """Score one method's measured points against ``scoring`` = (references, case limits), into
    ``data`` (results[], sweep[]) and ``out`` = (case_runs, case_sweep, case_cone)."""
    refs, lim = scoring
    case_runs, case_sweep, case_cone = out
    W, H = spec.resolution
    runs = [_measured_run(plan, p, frame, refs, lim) for p in plan.points]
    ordered = sorted(runs, key=_time_key)
    for run, tied in zip(ordered, ties_in_order([r.time_ms for r in ordered])):
        run.time_tied = tied  # its place in the order by time is within the IQRs
    default = next(r for r in runs if r.settings == plan.default)
    case_runs[plan.name] = default
    data["results"].append(
        dict(
            scene=spec.scene,
            method=plan.name,
            resolution=[W, H],
            roughness=spec.roughness,
            settings=settings_dict(default.settings),
            metrics=default.metrics,
            **default.limits,
            time_ms=default.time_ms,
            trace=trace_counts(default.reflection),
            **work_counts(default.reflection),
        )
    )
    if plan.swept:
        swept = [r for r in runs if r.settings in plan.swept]
        case_sweep[plan.name] = sorted(swept, key=_time_key)
        data["sweep"] += [_sweep_entry(spec, plan.name, r) for r in swept]
    if plan.cone:
        cone = [r for r in runs if r.settings in plan.cone]
        data["sweep"] += [_sweep_entry(spec, plan.name, r) for r in cone if r.settings not in plan.swept]
        case_cone[plan.name] = sorted([default, *cone], key=lambda r: r.settings.cone_steps)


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
        metrics=run.metrics,
        **run.limits,
        trace=trace_counts(run.reflection),
        **work_counts(run.reflection),
    )


# -- cases from Mitsuba -----------------------------------------------------


def mitsuba_cases(
    scene_names: Sequence[str],
    resolution: tuple[int, int],
    roughnesses: Sequence[float | str],
    *,
    scene_files: Sequence[str] = (),
    spp: int | None = None,
    force: bool = False,
    cache_dir=None,
    progress: bool = True,
) -> list[CaseSpec]:
    """CaseSpecs whose ``load()`` renders (or reuses from the cache) a scene's Frame and References;
    a roughness is a GGX alpha or ``"scene"`` (every material as the scene has it, textures included)."""
    from harness.frames import cache as R

    kw = {"force": force, "cache_dir": cache_dir, "progress": progress}
    if spp is not None:
        kw["spp"] = spp
    W, H = resolution
    specs = []

    def spec(name, description, scene_for):
        for r in roughnesses:
            a = roughness_alpha(r)
            specs.append(
                CaseSpec(
                    name,
                    roughness_label(r) if a is None else a,
                    (W, H),
                    lambda a=a: R.get_references(scene_for(a), W, H, a, **kw),
                    description,
                )
            )

    if scene_names:
        import scenes

        for name in scene_names:
            sc = scenes.get_scene(name)
            spec(name, getattr(sc, "description", ""), lambda r, sc=sc: sc)
    for path in scene_files:
        from harness.frames.scene_file import load_scene_file

        try:
            first = load_scene_file(path)
        except HarnessError:
            raise
        except Exception as e:  # name the file, never a traceback
            raise HarnessError(f"cannot load scene file {str(path)!r}: {type(e).__name__}: {e}") from None
        spec(
            getattr(first, "name", Path(path).stem),
            getattr(first, "description", str(path)),
            lambda r, path=path: load_scene_file(path, roughness=r),
        )
    return specs
