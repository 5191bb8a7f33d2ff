"""The CI run and its verdict: the CI case set (:func:`ci_specs`), every method on every case
(:func:`run_cases`), pinned settings (``--set``: :func:`parse_override`, :func:`apply_overrides`)
and the verdict of a run against the gates and the baselines (:func:`check`, :class:`Verdict`).

Two questions, two inputs. The gates ask how far each method is from the reference: the methods
run on the frame Mitsuba renders here, beside the references rendered with it. The baselines ask
whether the kernels changed: the methods run on the frame the baseline was made from
(:func:`harness.suites.gate.baselines.frame_path`), since another CPU renders the same scene to
other bits, with the kernels compiled for :data:`~harness.suites.gate.baselines.BASELINE_LLVM_TARGET`
(the caller pins it), so that their bits depend on the code alone. Where both frames are the
same (the machine that recorded the baselines) the methods run once."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import scenes as registry
from harness.errors import HarnessError
from harness.frames.cases import CaseSpec, mitsuba_cases
from harness.io.atomic import write_atomically
from harness.io.digest import frame_digest
from harness.io.jsonable import jsonable
from harness.io.labels import SCENE_ROUGHNESS
from harness.scoring import metrics
from harness.scoring.compare import compare, settings_dict, work_counts
from harness.scoring.timing import check_reflection
from harness.suites.gate.baselines import (
    BASELINE_ATOL,
    BASELINE_RTOL,
    DEFAULT_BASELINES,
    baseline_path,
    check_baseline,
    display_path,
    load_baseline,
    load_stored_frame,
)
from harness.suites.gate.gates import Gate, evaluate_gates, work_gate
from harness.suites.gate.thresholds import CIConfig, Thresholds, format_value


class PinnedMethod:
    """A method whose 'default' settings are replaced (what ``--set method.field=value`` runs)."""

    def __init__(self, method, settings):
        self._method = method
        self._settings = settings
        self.name = method.name
        self.title = getattr(method, "title", method.name)

    def __call__(self, frame, settings=None):
        return self._method(frame, self._settings if settings is None else settings)

    def default_settings(self):
        return self._settings

    def sweep(self):
        return [self._settings]


def parse_override(text: str, known_methods: Mapping) -> tuple[str, str, Any]:
    """'hzct.max_iterations=4' -> ('hzct', 'max_iterations', 4), typed like the settings field."""
    try:
        lhs, value = text.split("=", 1)
        method, field = lhs.strip().rsplit(".", 1)  # a plugin's name may hold dots (module.path:NAME)
    except ValueError:
        raise HarnessError(
            f"malformed setting {text!r}: expected METHOD.FIELD=VALUE, e.g. hzct.max_iterations=8"
        ) from None
    method, field, value = method.strip(), field.strip(), value.strip()
    if method not in known_methods:
        raise HarnessError(f"setting {text!r}: unknown method {method!r}; known: {', '.join(known_methods)}")
    cls = known_methods[method].settings_cls
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if field not in fields:
        raise HarnessError(f"setting {text!r}: {cls.__name__} has no field {field!r}; fields: {', '.join(fields)}")
    default = getattr(cls(), field)
    try:
        if isinstance(default, bool):
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(value)
            typed = value.lower() in ("true", "1")
        elif isinstance(default, int):
            typed = int(value)
        elif isinstance(default, str):
            typed = value
        else:
            typed = float(value)
            if not math.isfinite(typed):
                raise ValueError(value)
    except ValueError:
        raise HarnessError(f"setting {text!r}: {value!r} is not a valid {type(default).__name__}") from None
    return method, field, typed


def apply_overrides(methods: Mapping, overrides: Iterable[tuple[str, str, Any]]) -> dict:
    """Name -> method, with the methods that have overrides wrapped in :class:`PinnedMethod`."""
    changes: dict[str, dict] = {}
    for m, f, v in overrides:
        changes.setdefault(m, {})[f] = v
    out = {}
    for name, method in methods.items():
        if name in changes:
            try:
                s = dataclasses.replace(method.default_settings(), **changes[name])
            except (TypeError, ValueError) as e:
                raise HarnessError(f"settings {changes[name]} for {name}: {e}") from None
            out[name] = PinnedMethod(method, s)
        else:
            out[name] = method
    return out


def ci_specs(
    ci: CIConfig,
    *,
    scenes: Sequence[str] | None = None,
    cache_dir=None,
    force: bool = False,
    progress: bool | None = None,
) -> list[CaseSpec]:
    """CaseSpecs of the CI set (Mitsuba references, rendered once and cached in ``cache_dir``): every
    scene at ``[ci] roughness``, but a built-in scene with its own materials (``default_roughness``
    None: ``materials``) at its own roughness, ``"scene"``."""
    out = []
    for name in scenes or ci.scenes:
        own = name in registry.SCENES and registry.SCENES[name].default_roughness is None
        kw = {"spp": ci.spp, "force": force, "cache_dir": cache_dir, "progress": progress}
        out += mitsuba_cases([name], tuple(ci.resolution), [SCENE_ROUGHNESS if own else ci.roughness], **kw)
    return out


@dataclasses.dataclass
class MethodResult:
    method: str
    settings: dict
    metrics: dict  #: metrics.score against the reference, plus "coverage"
    metrics_seed2: dict | None  #: the same against the second-seed reference (calibration only)
    radiance: np.ndarray
    coverage: np.ndarray
    time_ms: dict
    work: dict | None = None  #: the run's work counters (ssct.work; None for a method without them)
    interval: dict | None = None  #: {metric: [lo, hi]}: the 95 % intervals of relmse and flip_hdr


@dataclasses.dataclass
class StoredRun:
    """Every method of a case run on the baseline's stored input frame (where it differs from the
    frame rendered here): what the baselines and the work gates compare."""

    frame: str  #: frame_digest of the stored frame
    outputs: dict  #: name -> (radiance (H, W, 3) float32, coverage (H, W) float32, work counters or None)
    note: str  #: how the frame rendered here differs from the stored one


@dataclasses.dataclass
class CICaseResult:
    """One case of a CI run: its input frame and digest, the reference's own noise and every
    method's :class:`MethodResult` (not a :class:`harness.scoring.compare.Case`, which it is made from)."""

    scene: str
    resolution: tuple
    roughness: float | str  #: a GGX alpha or "scene"
    frame: str  #: frame_digest of the input
    reference_noise: dict  #: second-seed reference against the first
    reference_meta: dict
    methods: dict  #: name -> MethodResult
    input: Any = None  #: the input Frame (what ``baseline update`` stores beside the baselines)
    stored: StoredRun | None = None  #: the methods on the baseline's stored frame, where it differs

    @property
    def key(self) -> str | None:
        """The case's content key (its cache entry's ``key``: scene, size, roughness, spp, code versions)."""
        return self.reference_meta.get("key")

    def outputs(self, name: str) -> tuple:
        """(radiance, coverage, work, frame digest) the baseline of method ``name`` is compared with."""
        if self.stored is not None:
            return (*self.stored.outputs[name], self.stored.frame)
        r = self.methods[name]
        return r.radiance, r.coverage, r.work, self.frame


@dataclasses.dataclass
class CIRun:
    cases: list
    wall_s: float
    config: dict

    def measured(self) -> dict:
        return {(c.scene, name): r.metrics for c in self.cases for name, r in c.methods.items()}

    def intervals(self) -> dict:
        """{(scene, method): {metric: [lo, hi]}}: the 95 % intervals the gates' messages quote."""
        return {(c.scene, name): r.interval or {} for c in self.cases for name, r in c.methods.items()}


def _mean_coverage(coverage, mask) -> float:
    return float(np.asarray(coverage, np.float64)[mask].mean())


def _check_converged(case, noise: dict) -> None:
    """HarnessError when a CI case's reference noise is over its target: its scores cannot gate."""
    if noise and not noise.get("converged", True):
        raise HarnessError(
            f"CI case {case.scene} (roughness {case.roughness}): the reference noise (two-seed relMSE "
            f"{noise['relmse']:.3g}) is over the target {noise['target']:g}, so its scores cannot gate; "
            f"render it with more --spp (the CI run stops without a verdict)"
        )


def run_cases(
    specs: Sequence[CaseSpec],
    methods: Mapping,
    *,
    seed2: bool = False,
    progress: bool | None = None,
    backend: str = "cpu",
    baselines_dir=None,
) -> CIRun:
    """Run every method (at its default, or pinned, settings) on every case and score it.

    Uses :func:`harness.scoring.compare.compare` without sweeps and with one timed run after the compile
    run (times are recorded but never gated). ``seed2`` also scores each method against the
    second-seed reference (how far a metric moves with the reference's noise; used to size margins).
    ``baselines_dir``: where a case's stored input frame differs from the one rendered here, run
    every method once more on the stored frame (:class:`StoredRun`, what :func:`check` compares
    with the baselines).
    """
    t0 = time.perf_counter()
    comp = compare(
        specs, dict(methods), sweep=False, runs=1, backend=backend, progress=progress, extra_config={"command": "check"}
    )
    if comp.data.get("failed"):  # a CI method that failed: never a verdict, nothing written
        f = comp.data["failed"][0]
        raise HarnessError(f"{f['error']}; the CI run stops without a verdict (nothing passes, no baseline is written)")
    cases = []
    for case in comp.cases:
        mask = case.frame.reflective
        noise = next(
            (
                n["metrics"]
                for n in comp.data["reference_noise"]
                if n["scene"] == case.scene and n["roughness"] == case.roughness
            ),
            {},
        )
        _check_converged(case, noise)
        out = {}
        for name, run in case.runs.items():
            m = dict(run.metrics)
            m["coverage"] = _mean_coverage(run.reflection.coverage, mask)
            m2 = None
            if seed2:
                m2 = metrics.score(
                    run.test,
                    np.asarray(case.references.reflection_seed2, np.float32),
                    mask,
                    label=f"{name} on {case.scene} vs the second-seed reference",
                )
                m2["coverage"] = m["coverage"]
            out[name] = MethodResult(
                name,
                settings_dict(run.settings),
                m,
                m2,
                np.asarray(run.reflection.radiance, np.float32),
                np.asarray(run.reflection.coverage, np.float32),
                run.time_ms,
                work_counts(run.reflection)["work"],
                dict(run.score.interval) if run.score is not None else None,
            )
        meta = getattr(case.references, "meta", {}) or {}
        result = CICaseResult(
            case.scene,
            tuple(case.resolution),
            case.roughness,
            frame_digest(case.frame),
            noise,
            dict(meta) if isinstance(meta, Mapping) else {},
            out,
            input=case.frame,
        )
        if baselines_dir is not None:
            result.stored = run_on_stored_frame(result, methods, baselines_dir)
        cases.append(result)
    return CIRun(cases, time.perf_counter() - t0, comp.data["config"])


def run_on_stored_frame(case: CICaseResult, methods: Mapping, baselines_dir) -> StoredRun | None:
    """Every method of ``case`` once on the baseline's stored input frame, or None where there is
    none, it is for another size, or it is the frame rendered here (then the case's own outputs are
    the ones to compare)."""
    stored = load_stored_frame(baselines_dir, case.scene)
    if stored is None or stored.shape != case.input.shape:
        return None
    digest = frame_digest(stored)
    if digest == case.frame:
        return None
    outputs = {}
    for name in case.methods:
        method = methods[name]
        label = f"{name} on {case.scene}'s stored baseline frame"
        refl = method(stored, method.default_settings())
        check_reflection(refl, stored, label)
        outputs[name] = (
            np.asarray(refl.radiance, np.float32),
            np.asarray(refl.coverage, np.float32),
            work_counts(refl)["work"],
        )
    return StoredRun(digest, outputs, frame_difference(case.input, stored))


def frame_difference(new, old) -> str:
    """One line: how far the frame rendered here lies from the stored one, per field."""
    parts = []
    for name in ("depth", "normal", "color", "specular_albedo", "roughness", "reflective"):
        a = np.asarray(getattr(new, name), np.float64)
        b = np.asarray(getattr(old, name), np.float64)
        with np.errstate(invalid="ignore"):
            d = np.where((a == b) | (np.isnan(a) & np.isnan(b)), 0.0, np.abs(a - b))
        d = np.where(np.isnan(d), np.inf, d)
        n = int(np.count_nonzero(d))
        if n:
            parts.append(f"{name} on {n} of {d.size} values (max |d| {float(d.max()):.3g})")
    return "this machine renders the frame differently from the stored one: " + (
        "; ".join(parts) if parts else "camera only"
    )


# -- the verdict ---------------------------------------------------------------------------------


@dataclasses.dataclass
class Verdict:
    gates: list
    baselines: list
    problems: list
    run: CIRun | None = None
    config: dict = dataclasses.field(default_factory=dict)
    work: list = dataclasses.field(default_factory=list)  #: the work gates (gates.work_gate), one per baseline

    @property
    def passed(self) -> bool:
        return (
            not self.problems
            and all(g.passed for g in self.gates)
            and all(b.passed for b in self.baselines)
            and all(w.passed for w in self.work)
        )

    def failures(self) -> dict:
        return {
            "gates": sum(not g.passed for g in self.gates),
            "baselines": sum(not b.passed for b in self.baselines),
            "work": sum(not w.passed for w in self.work),
            "problems": len(self.problems),
        }

    def to_json(self) -> dict:
        doc = {
            "passed": self.passed,
            "failures": self.failures(),
            "config": self.config,
            "gates": [g.to_json() for g in self.gates],
            "baselines": [b.to_json() for b in self.baselines],
            "work": [w.to_json() for w in self.work],
            "problems": list(self.problems),
        }
        if self.run is not None:
            doc["wall_s"] = self.run.wall_s
            doc["reference_noise"] = [{"scene": c.scene, "metrics": c.reference_noise} for c in self.run.cases]
            doc["stored_frames"] = [
                {"scene": c.scene, "frame": c.stored.frame, "rendered_here": c.frame, "note": c.stored.note}
                for c in self.run.cases
                if c.stored is not None
            ]
            doc["time_ms"] = [
                {"scene": c.scene, "method": n, "total": r.time_ms.get("total")}
                for c in self.run.cases
                for n, r in c.methods.items()
            ]
        return jsonable(doc)

    def write_json(self, path) -> None:
        write_atomically(Path(path), json.dumps(self.to_json(), indent=1, allow_nan=False) + "\n")

    def format(self) -> str:
        lines = [f"{'scene':10s} {'method':6s} {'metric':12s} {'measured':>11s}    {'allowed':>11s}  result"]
        for g in self.gates + self.work:
            op = "<=" if g.kind == "max" else ">="
            res = "ok" if g.passed else "FAIL"
            if not g.passed and g.measured is not None and g.allowed is not None:
                res += f" ({_excess(g)})"
            lines.append(
                f"{g.scene:10s} {g.method:6s} {g.metric:12s} {format_value(g.measured):>11s} {op} "
                f"{format_value(g.allowed):>11s}  {res}{'  ' + g.note if g.note else ''}"
            )
        if self.baselines:
            lines.append("")
            lines.append(f"baselines (|new - old| <= {BASELINE_ATOL:g} + {BASELINE_RTOL:g} |old| per value):")
            for b in self.baselines:
                lines.append(
                    f"  {b.scene:10s} {b.method:6s} {b.status.upper() if not b.passed else 'ok':9s} {b.summary()}"
                )
        stored = [c for c in (self.run.cases if self.run is not None else []) if c.stored is not None]
        if stored:
            lines.append("")
            lines.append("stored input frames (the baselines above were compared on them):")
            lines += [f"  {c.scene:10s} {c.stored.note}" for c in stored]
        if self.run is not None and any(c.reference_noise for c in self.run.cases):
            lines.append("")
            lines.append("reference noise (second-seed reference against the first; the floor under every score):")
            for c in self.run.cases:
                n = c.reference_noise or {}
                lines.append(
                    f"  {c.scene:10s} relmse {format_value(n.get('relmse'))}, flip_ldr {format_value(n.get('flip_ldr'))}, "
                    f"flip_hdr {format_value(n.get('flip_hdr'))}"
                )
        if self.problems:
            lines.append("")
            lines.append("thresholds file problems:")
            lines += [f"  {p}" for p in self.problems]
        f = self.failures()
        lines.append("")
        n_g, n_b, n_w = len(self.gates), len(self.baselines), len(self.work)
        if self.passed:
            lines.append(f"check: PASSED ({n_g} gates, {n_b} baselines, {n_w} work gates)")
        else:
            lines.append(
                f"check: FAILED ({f['gates']} of {n_g} gates, {f['baselines']} of {n_b} baselines, "
                f"{f['work']} of {n_w} work gates, {f['problems']} thresholds-file problems)"
            )
        return "\n".join(lines)


def _excess(g: Gate) -> str:
    if g.allowed == 0 or math.isinf(float(g.measured)):
        return f"{format_value(g.measured)} vs {format_value(g.allowed)}"
    return f"{(float(g.measured) / g.allowed - 1) * 100:+.1f} %"


def check(
    th: Thresholds,
    run: CIRun,
    *,
    baselines_dir=DEFAULT_BASELINES,
    baselines: bool = True,
    rtol: float = BASELINE_RTOL,
    atol: float = BASELINE_ATOL,
    llvm_target: str | None = None,
) -> Verdict:
    """The verdict of a CI run: every gate, every baseline, every thresholds-file problem.
    ``llvm_target``: the LLVM target the run's kernels were compiled for (a baseline made for
    another is a mismatch); None where the kernels ran on CUDA."""
    gates, problems = evaluate_gates(th, run.measured(), run.intervals())
    checks, work = [], []
    if baselines:
        for case in run.cases:
            for name, r in case.methods.items():
                radiance, coverage, counts, frame = case.outputs(name)
                expect = {
                    "resolution": list(case.resolution),
                    "roughness": case.roughness,
                    "frame": frame,
                    "settings": r.settings,
                    "key": case.key,
                    "llvm_target": llvm_target,
                }
                checks.append(
                    check_baseline(
                        baseline_path(baselines_dir, case.scene, name),
                        radiance,
                        coverage,
                        scene=case.scene,
                        method=name,
                        expect=expect,
                        rtol=rtol,
                        atol=atol,
                    )
                )
                checks[-1].path = display_path(checks[-1].path)
                if case.stored is not None:
                    checks[-1].note = "; ".join(n for n in (checks[-1].note, "compared on the stored input frame") if n)
                if counts is not None and checks[-1].status not in ("missing", "unreadable", "mismatch"):
                    old = load_baseline(baseline_path(baselines_dir, case.scene, name))[2].get("work")
                    work.append(work_gate(case.scene, name, counts, old, th.ci.fetches_tolerance if th.ci else None))
    config = {
        "thresholds": th.path,
        "baselines_dir": str(baselines_dir) if baselines else None,
        "baseline_rtol": rtol,
        "baseline_atol": atol,
        "llvm_target": llvm_target,
        "ci": th.ci.to_json() if th.ci else None,
        "run": run.config,
    }
    return Verdict(gates, checks, problems, run, config, work)
