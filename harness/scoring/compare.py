"""The comparison engine: run methods on frames, time them, score them against references.

One *case* is a scene at one resolution and roughness: a :class:`~ssct.frame.Frame`
plus its references (``reflection``, ``reflection_seed2``, ``oracle``, ``ratio_oracle``, ``full``,
``meta``; see ``harness.frames.cache``). For each case and method the engine

1. runs the method once to compile its kernels (Dr.Jit caches them), then
   ``runs`` more times, and keeps the median time per pass and in total;
2. scores ``frame.specular_albedo * reflection.radiance`` over the reflective
   pixels against the reference and against both screen-space limits, the oracle and the ratio
   oracle (:func:`harness.scoring.metrics.score`); its *own* error is against the limit its
   estimator follows (``Method.limit``, :mod:`harness.scoring.oracles`);
3. optionally runs the method's ``.sweep()`` settings the same way, for the
   error-against-time plot.

It also scores both limits against the reference (what screen space cannot see, ``oracle[]`` and
``ratio_oracle[]``) and the second-seed reference against the first (the reference's noise floor).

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
import os
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from harness.errors import HarnessError
from harness.io.atomic import write_atomically
from harness.io.jsonable import jsonable
from harness.scoring import metrics
from harness.scoring.oracles import case_limits, limit_fields, method_limit
from harness.scoring.timing import DEFAULT_RUNS, run_timed

log = logging.getLogger(__name__)

__all__ = [
    "CaseSpec",
    "ScoredCase",
    "MethodRun",
    "Comparison",
    "compare",
    "run_timed",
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

#: Cone steps of the cone-step sweep (methods with a ``cone_steps`` setting, glossy frames only:
#: on a mirror-only frame the cone tracer reads one texel per ray and cone steps change nothing).
CONE_STEPS = (1, 3, 7, 12)
#: What sweep points are scored with (the plot and the sweep tables show these; FLIP's HDR mode is
#: most of the scoring time, so the other metrics are computed for the default settings only).
SWEEP_METRICS = ("relmse", "flip_hdr")
#: What results.json's ``rank`` (total error, against the reference) and ``rank_own`` (the method's
#: own error, against the limit it follows) rank by, within each case; lower is better.
RANK_METRIC = "flip_hdr"
#: Scores within this relative difference of the best of their group share its rank.
RANK_TOLERANCE = 0.005


@dataclasses.dataclass(frozen=True)
class CaseSpec:
    """A case to load: ``load()`` returns ``(frame, references)`` (rendered or from the cache)."""

    scene: str
    roughness: float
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
    time_ms: dict  #: {"total": ms, "passes": {name: ms}}
    metrics: dict  #: against the reference
    metrics_vs_oracle: dict | None = None
    limits: dict | None = None  #: results.json's limit fields (oracles.limit_fields): limit, own, below_limit...

    @property
    def own(self) -> dict | None:
        """The metrics against the limit the method follows (``limits["own"]``)."""
        return None if self.limits is None else self.limits["own"]


@dataclasses.dataclass
class ScoredCase:
    """A loaded, scored case: what the report draws for one scene and roughness."""

    scene: str
    description: str
    roughness: float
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


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the (time, error) points that no other point beats in both, by increasing time.

    A point is on the front if every faster (or equally fast) point has a larger error.
    """
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        err = points[i][1]
        if err is not None and math.isfinite(err) and err < best:
            front.append(i)
            best = err
    return front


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
        Timed runs per setting after one compile run; medians are reported.
    backend : str
        Recorded in the config.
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
    data["config"]["machine"] = {"cpus": os.cpu_count(), "load_before": load_average()}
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
            bar.set_postfix_str(f"{spec.scene} r={spec.roughness:g}: references")
            t0 = time.perf_counter()
            frame, refs = spec.load()
            t1 = time.perf_counter()
            case = _score_case(spec, frame, refs, methods, sweep, runs, bar, data)
            cases.append(case)
            log.info(
                "%s (roughness %g): references %.1f s, methods and scores %.1f s",
                spec.scene,
                spec.roughness,
                t1 - t0,
                time.perf_counter() - t1,
            )
    finally:
        bar.close()
    data["config"]["machine"]["load_after"] = load_average()
    _drop_failed(data, cases)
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
                "runs": runs,
                "warmup_runs": 1,
                "statistic": "median",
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


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, rounded to 0.01 (None where the system has none):
    timings from a busy machine are inflated and noisy. Recorded by compare and bench."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _score_case(spec, frame, refs, methods, sweep, runs, bar, data) -> ScoredCase:
    where = f"{spec.scene} (roughness {spec.roughness:g}, {spec.resolution[0]}x{spec.resolution[1]})"
    H, W = frame.shape
    if (W, H) != tuple(spec.resolution):
        raise HarnessError(f"{where}: frame is {W}x{H}, expected {spec.resolution[0]}x{spec.resolution[1]}")
    mask = frame.reflective
    ref = np.asarray(refs.reflection, dtype=np.float32)
    for name in ("reflection", "reflection_seed2", "oracle"):
        a = np.asarray(getattr(refs, name))
        if a.shape != (H, W, 3):
            raise HarnessError(f"{where}: references.{name} has shape {a.shape}, expected {(H, W, 3)}")
        if metrics.count_nonfinite(a):
            raise HarnessError(
                f"{where}: references.{name} has {metrics.count_nonfinite(a)} non-finite or negative pixels"
            )
    if not mask.any():
        raise HarnessError(f"{where}: the frame has no reflective pixel; nothing to score")
    key = {"scene": spec.scene, "resolution": [W, H], "roughness": spec.roughness}
    oracle_m = metrics.score(refs.oracle, ref, mask, label=f"oracle of {where}")
    noise_m = metrics.score(refs.reflection_seed2, ref, mask, label=f"second-seed reference of {where}")
    data["oracle"].append(dict(key, metrics=oracle_m))
    lim = case_limits(refs, ref, mask, where, oracle_m)
    if lim.scores["ratio_oracle"] is not None:
        data["ratio_oracle"].append(dict(key, metrics=lim.scores["ratio_oracle"]))
    data["reference_noise"].append(dict(key, metrics=noise_m))
    bar.update(1)

    case_runs, case_sweep, case_cone = {}, {}, {}
    first = len(data["results"])  # this case's entries start here
    glossy = bool((np.asarray(frame.roughness)[mask] > 0).any())
    failed = {f["method"] for f in data["failed"]}
    for name, method in methods.items():
        if name in failed:  # failed on an earlier case: not run again
            continue
        try:
            opts = (sweep, glossy, runs, lim)
            _score_method(
                name, method, spec, where, frame, refs, ref, opts, bar, data, (case_runs, case_sweep, case_cone)
            )
        except HarnessError as e:
            if name in _builtin_names():
                raise  # a built-in method that fails is a bug of this repository: the run fails
            log.debug("%s", e)
            data["results"][first:] = [r for r in data["results"][first:] if r["method"] != name]
            case_runs.pop(name, None)
            data["failed"].append({"method": name, "scene": spec.scene, "roughness": spec.roughness, "error": str(e)})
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


def _score_method(name, method, spec, where, frame, refs, ref, opts, bar, data, out) -> None:
    """Run one method (its default, sweep and cone-step settings) on one case, into ``data`` and
    ``out`` = (case_runs, case_sweep, case_cone)."""
    sweep, glossy, runs, lim = opts
    case_runs, case_sweep, case_cone = out
    W, H = spec.resolution
    if hasattr(method, "for_case"):  # results another program wrote for each case (--external)
        method = method.for_case(spec.scene, spec.roughness)
    default = method.default_settings()
    limit = method_limit(method)
    todo = list(method.sweep()) if sweep else [default]
    if default not in todo:
        todo.append(default)
    done = []
    for settings in todo:
        label = f"{name} on {where}"
        bar.set_postfix_str(f"{spec.scene} r={spec.roughness:g}: {name}")
        run = _run_scored(
            name,
            method,
            frame,
            settings,
            runs,
            ref,
            label,
            metrics.METRIC_KEYS if settings == default else SWEEP_METRICS,
        )
        done.append(run)
        bar.update(1)
        if settings == default:
            run.limits = limit_fields(run.test, run.metrics, limit, lim, metrics.METRIC_KEYS, label)
            run.metrics_vs_oracle = run.limits["metrics_vs_oracle"]
            case_runs[name] = run
            data["results"].append(
                dict(
                    scene=spec.scene,
                    method=name,
                    resolution=[W, H],
                    roughness=spec.roughness,
                    settings=settings_dict(settings),
                    metrics=run.metrics,
                    **run.limits,
                    time_ms=run.time_ms,
                    trace=trace_counts(run.reflection),
                )
            )
    if sweep:
        swept = [r for r in done if r.settings in method.sweep()]
        case_sweep[name] = sorted(swept, key=lambda r: r.time_ms["total"])
        for r in swept:
            data["sweep"].append(_sweep_entry(spec, name, r, limit, lim))
    if sweep and glossy and any(f.name == "cone_steps" for f in dataclasses.fields(default)):
        todo = [dataclasses.replace(default, cone_steps=c) for c in CONE_STEPS if c != default.cone_steps]
        bar.total += len(todo)
        bar.refresh()
        cone = [case_runs[name]]
        for settings in todo:
            label = f"{name} (cone_steps {settings.cone_steps}) on {where}"
            bar.set_postfix_str(f"{spec.scene} r={spec.roughness:g}: {name} cone steps")
            r = _run_scored(name, method, frame, settings, runs, ref, label, SWEEP_METRICS)
            cone.append(r)
            data["sweep"].append(_sweep_entry(spec, name, r, limit, lim))
            bar.update(1)
        case_cone[name] = sorted(cone, key=lambda r: r.settings.cone_steps)


def _run_scored(name, method, frame, settings, runs, ref, label, keys) -> MethodRun:
    """Run one setting warm and timed, and score it against the reference (the metrics in `keys`)."""
    refl, t = run_timed(method, frame, settings, runs, label=label)
    test = np.asarray(frame.specular_albedo, dtype=np.float32) * np.asarray(refl.radiance, dtype=np.float32)
    return MethodRun(name, settings, refl, test, t, metrics.score(test, ref, frame.reflective, label=label, keys=keys))


#: The counts of a Reflection's diagnostics that results.json keeps per run (``trace``).
TRACE_COUNTS = ("rays", "hits", "unfinished")


def trace_counts(reflection) -> dict | None:
    """What the run traced, from its diagnostics: ``rays`` (traced rays), ``hits`` (rays that found
    a valid hit) and ``unfinished`` ({pass: rays whose iteration budget ran out}); None for a
    method that reports none of them (a plugin, an external result)."""
    diag = getattr(reflection, "diagnostics", None) or {}
    out = {k: jsonable(diag[k]) for k in TRACE_COUNTS if k in diag}
    return out or None


def _sweep_entry(spec, name, run, limit, lim) -> dict:
    """A sweep[] entry: its metrics (SWEEP_METRICS) against the reference and against both limits."""
    label = f"{name} ({settings_dict(run.settings)}) on {spec.scene} (roughness {spec.roughness:g})"
    return dict(
        scene=spec.scene,
        method=name,
        roughness=spec.roughness,
        settings=settings_dict(run.settings),
        time_ms=run.time_ms,
        metrics=run.metrics,
        **limit_fields(run.test, run.metrics, limit, lim, SWEEP_METRICS, label, known=run.limits),
        trace=trace_counts(run.reflection),
    )


# -- cases from Mitsuba -----------------------------------------------------


def mitsuba_cases(
    scene_names: Sequence[str],
    resolution: tuple[int, int],
    roughnesses: Sequence[float],
    *,
    scene_files: Sequence[str] = (),
    spp: int | None = None,
    force: bool = False,
    cache_dir=None,
    progress: bool = True,
) -> list[CaseSpec]:
    """CaseSpecs whose ``load()`` renders (or reuses from the cache) a scene's Frame and References."""
    from harness.frames import cache as R

    kw = {"force": force, "cache_dir": cache_dir, "progress": progress}
    if spp is not None:
        kw["spp"] = spp
    W, H = resolution
    specs = []

    def spec(name, description, scene_for):
        for r in roughnesses:
            specs.append(
                CaseSpec(
                    name,
                    float(r),
                    (W, H),
                    lambda r=r: R.get_references(scene_for(r), W, H, float(r), **kw),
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
