"""CI regression gates: quality thresholds against the Mitsuba references, and per-pixel
baselines of every method's own output.

Two kinds of gate (notes/metrics-reports.md, section 3.1):

(A) **Quality** against the path-traced reference. ``thresholds.toml`` at the repository root
    holds, per scene and method, the allowed maximum (or minimum, for ``ssim``, ``psnr`` and
    ``coverage``) of each metric of :data:`GATED`. A ``[defaults]`` table is merged under a
    ``[scene]`` table's own bounds, which are merged under ``[scene.method]``::

        [ci]                                  # the case set the thresholds were measured on
        scenes = ["cylinder", "window"]
        methods = ["sslr", "hzct", "ssct"]
        resolution = [128, 72]
        roughness = 0.1
        spp = 64                              # reference samples per pixel

        [defaults]
        nonfinite = { max = 0 }

        [cylinder.sslr]
        relmse = { max = 0.05 }               # measured 0.0421; +15 % ...

    Every (scene, method) that runs needs its own ``[scene.method]`` table, and every metric of
    :data:`GATED` a bound after merging; a missing table or bound, or a name the harness does not
    know (scene, method, metric, bound key), fails the check like a regression does.

(B) **Baselines**: each method's ``radiance`` and ``coverage`` on the CI cases, stored as
    compressed ``.npz`` (``references/baselines/<scene>_<method>.npz``) and compared per pixel
    with ``|new - old| <= atol + rtol * |old|`` (``rtol`` 1e-5: Mitsuba LLVM renders are only
    reproducible to about 1e-6, pitfall 9). Any change of a method's output fails the check until
    the baselines are rewritten on purpose (``ssct-harness baseline update``).

Entry points: :func:`load_thresholds`, :func:`bounds_for`, :func:`evaluate_gates`,
:func:`ci_specs` + :func:`run_cases` (the CI run), :func:`check` (the verdict),
:func:`compare_arrays` / :func:`check_baseline` / :func:`save_baseline` / :func:`update_baselines`,
:func:`propose_thresholds` (a draft ``thresholds.toml`` from a run).
"""
from __future__ import annotations

import dataclasses
import datetime
import hashlib
import io
import json
import logging
import math
import re
import time
import tomllib
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from harness.scoring import metrics
from harness.scoring.compare import CaseSpec, compare, jsonable, settings_dict, write_atomically
from harness.errors import HarnessError

log = logging.getLogger(__name__)

__all__ = ["GATED", "ROOT", "DEFAULT_THRESHOLDS", "DEFAULT_BASELINES", "DEFAULT_CACHE", "BASELINE_RTOL",
           "BASELINE_ATOL", "CIConfig", "metric_config_digest", "Bound", "Thresholds", "Gate", "BaselineCheck", "MethodResult",
           "CaseResult", "CIRun", "Verdict", "load_thresholds", "parse_thresholds", "bounds_for",
           "evaluate_gates", "ci_specs", "run_cases", "check", "frame_digest", "baseline_path",
           "save_baseline", "load_baseline", "compare_arrays", "check_baseline", "update_baselines",
           "propose_bound", "propose_thresholds", "parse_override", "apply_overrides", "PinnedMethod"]

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_THRESHOLDS = ROOT / "thresholds.toml"
DEFAULT_BASELINES = ROOT / "references" / "baselines"
#: None: harness.frames.cache' own default ($SSCT_CACHE_DIR, else references/cache).
DEFAULT_CACHE = None

#: Gated metric -> the direction of its bound ("max": lower is better, "min": higher is better).
#: All but ``coverage`` come from :func:`harness.scoring.metrics.score` against the reference;
#: ``coverage`` is the method's mean coverage over the reflective pixels.
GATED: dict[str, str] = {"relmse": "max", "flip_hdr": "max", "flip_ldr": "max", "delta_e_itp": "max",
                         "ssim": "min", "psnr": "min", "coverage": "min", "nonfinite": "max"}

#: Per-pixel baseline tolerance: ``|new - old| <= atol + rtol * |old|``.
BASELINE_RTOL = 1e-5
BASELINE_ATOL = 1e-6

#: Where each bound is meaningful: (lowest, highest) allowed value, both finite. A bound outside
#: its range never bites or always fails (max = inf, coverage min = -5, a negative max), so the
#: thresholds file is refused (exit 2) instead of passing or failing every run.
BOUND_RANGE: dict[str, tuple[float, float]] = {
    "relmse": (0.0, 1e30), "flip_hdr": (0.0, 1.0), "flip_ldr": (0.0, 1.0), "delta_e_itp": (0.0, 1e30),
    "ssim": (-1.0, 1.0), "psnr": (0.0, 1e3), "coverage": (0.0, 1.0), "nonfinite": (0.0, 1e30)}

RESERVED_TABLES = ("ci", "defaults")
BASELINE_FORMAT = "ssct-harness-baseline-1"


# -- the thresholds file ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class CIConfig:
    """The case set of the CI gate (the ``[ci]`` table)."""
    scenes: tuple
    methods: tuple
    resolution: tuple
    roughness: float
    spp: int | None
    metric_config: str | None = None     #: metric_config_digest() the thresholds were measured under

    def to_json(self) -> dict:
        return {"scenes": list(self.scenes), "methods": list(self.methods), "resolution": list(self.resolution),
                "roughness": self.roughness, "spp": self.spp, "metric_config": self.metric_config}


def metric_config_digest() -> str:
    """12 hex digits of :func:`harness.scoring.metrics.metric_config` (package versions left out): thresholds
    are only meaningful under the metric definitions, display transform and FLIP settings they were
    measured with, so `check` reports a changed config instead of comparing numbers across it."""
    cfg = metrics.metric_config()
    cfg.pop("versions", None)
    return hashlib.sha256(json.dumps(jsonable(cfg), sort_keys=True).encode()).hexdigest()[:12]


@dataclasses.dataclass(frozen=True)
class Bound:
    """One allowed limit: ``measured <= value`` (kind "max") or ``measured >= value`` ("min")."""
    metric: str
    kind: str
    value: float
    source: str = ""          #: the table it came from: "defaults", "scene" or "scene.method"

    def accepts(self, measured) -> bool:
        if measured is None:
            return False
        v = float(measured)
        if math.isnan(v):
            return False
        return v <= self.value if self.kind == "max" else v >= self.value


@dataclasses.dataclass
class Thresholds:
    """A parsed ``thresholds.toml``. ``problems`` lists unknown or malformed entries (each fails a check)."""
    ci: CIConfig | None
    defaults: dict               #: metric -> Bound
    scene_bounds: dict           #: scene -> {metric -> Bound}
    entries: dict                #: (scene, method) -> {metric -> Bound}
    problems: list
    path: str = ""


def load_thresholds(path=DEFAULT_THRESHOLDS, *, known_scenes: Sequence[str] | None = None,
                    known_methods: Sequence[str] | None = None) -> Thresholds:
    """Read and parse a thresholds file (TOML syntax errors raise HarnessError naming the file)."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise HarnessError(f"thresholds file {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise HarnessError(f"thresholds file {str(path)!r} is a folder") from None
    except UnicodeDecodeError as e:
        raise HarnessError(f"thresholds file {str(path)!r} is not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        from harness.io.atomic import describe_oserror, with_path
        raise HarnessError(f"thresholds file cannot be read: {describe_oserror(with_path(e, path))}") from None
    except tomllib.TOMLDecodeError as e:
        raise HarnessError(f"thresholds file {str(path)!r} is not valid TOML: {e}") from None
    try:
        th = parse_thresholds(doc, known_scenes=known_scenes, known_methods=known_methods)
    except HarnessError as e:
        raise HarnessError(f"thresholds file {str(path)!r}: {e}") from None
    th.path = str(path)
    return th


def _known_scenes() -> list[str]:
    try:
        import scenes
        return list(scenes.SCENES)
    except (ImportError, AttributeError):
        return []


def _known_methods() -> list[str]:
    from harness.scoring.plugins import known_names
    return known_names()


def _parse_bound(metric: str, spec, where: str, problems: list, invalid: list) -> Bound | None:
    if metric not in GATED:
        problems.append(f"[{where}] {metric}: unknown metric (gated metrics: {', '.join(GATED)})")
        return None
    kind = GATED[metric]
    if not isinstance(spec, dict):
        problems.append(f"[{where}] {metric}: expected an inline table {{ {kind} = ... }}, got {spec!r}")
        return None
    extra = set(spec) - {kind}
    if extra or kind not in spec:
        want = "an upper bound { max = ... }" if kind == "max" else "a lower bound { min = ... }"
        problems.append(f"[{where}] {metric}: needs {want}, got keys {sorted(spec)}")
        return None
    v = spec[kind]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        invalid.append(f"[{where}] {metric}.{kind} = {v!r} is not a number")
        return None
    lo, hi = BOUND_RANGE[metric]
    if not (math.isfinite(float(v)) and lo <= float(v) <= hi):
        invalid.append(f"[{where}] {metric}.{kind} = {v!r} must be a finite number in [{lo:g}, {hi:g}]")
        return None
    return Bound(metric, kind, float(v), where)


def _parse_ci(t, problems: list, known_scenes, known_methods) -> CIConfig | None:
    if not isinstance(t, dict):
        problems.append("[ci] must be a table")
        return None
    allowed = {"scenes", "methods", "resolution", "roughness", "spp", "metric_config"}
    for k in sorted(set(t) - allowed):
        problems.append(f"[ci] {k}: unknown key (known: {', '.join(sorted(allowed))})")
    try:
        scenes = tuple(str(s) for s in t["scenes"])
        methods = tuple(str(m) for m in t.get("methods", known_methods))
        W, H = (int(v) for v in t["resolution"])
        roughness = float(t["roughness"])
        spp = t.get("spp")
        spp = None if spp is None else int(spp)
        mc = t.get("metric_config")
        mc = None if mc is None else str(mc)
    except (KeyError, TypeError, ValueError) as e:
        raise HarnessError(f"[ci] needs scenes = [...], resolution = [W, H], roughness = alpha "
                           f"(and optional methods, spp): {type(e).__name__}: {e}") from None
    from harness.cli.args import MAX_SPP, check_resolution
    if W < 1 or H < 1 or not 0.0 <= roughness <= 1.0 or (spp is not None and spp < 1) or not scenes:
        raise HarnessError(f"[ci] has an invalid value: resolution {W}x{H}, roughness {roughness}, spp {spp}, "
                           f"scenes {list(scenes)}")
    try:
        check_resolution(W, H)
    except HarnessError as e:
        raise HarnessError(f"[ci] has an invalid value: {e}") from None
    if spp is not None and spp > MAX_SPP:
        raise HarnessError(f"[ci] has an invalid value: spp {spp} is above the limit {MAX_SPP}")
    for what, items in (("scenes", scenes), ("methods", methods)):
        dup = sorted({x for x in items if items.count(x) > 1})
        if dup:
            raise HarnessError(f"[ci] has an invalid value: {what} lists {', '.join(map(repr, dup))} more than once")
        if any(not x.strip() for x in items):
            raise HarnessError(f"[ci] has an invalid value: {what} has an empty name")
    for s in scenes:
        if known_scenes and s not in known_scenes:
            problems.append(f"[ci] scenes: unknown scene {s!r} (known: {', '.join(known_scenes)})")
    for m in methods:
        if m not in known_methods:
            problems.append(f"[ci] methods: unknown method {m!r} (known: {', '.join(known_methods)})")
    return CIConfig(scenes, methods, (W, H), roughness, spp, mc)


def parse_thresholds(doc: Mapping, *, known_scenes: Sequence[str] | None = None,
                     known_methods: Sequence[str] | None = None) -> Thresholds:
    """Parse a thresholds document (the dict ``tomllib`` returns).

    Top-level tables: ``[ci]`` (optional here, required by :func:`check` when no case set is
    given), ``[defaults]`` (metric bounds) and one table per scene, holding metric bounds and one
    sub-table per method. Unknown scenes, methods, metrics and bound keys are collected in
    ``Thresholds.problems`` rather than raised, so that a check reports all of them at once.
    A bound value that is not a finite number within :data:`BOUND_RANGE`, and an invalid ``[ci]``
    table, raise HarnessError (a broken file, never a regression), listing every bad value.
    """
    known_scenes = list(_known_scenes() if known_scenes is None else known_scenes)
    known_methods = list(_known_methods() if known_methods is None else known_methods)
    if isinstance(doc.get("ci"), dict) and isinstance(doc["ci"].get("methods"), list):
        from harness.scoring.plugins import is_spec     # a module.path:NAME plugin the [ci] table runs has tables of its own
        known_methods += [str(m) for m in doc["ci"]["methods"] if is_spec(str(m)) and str(m) not in known_methods]
    problems: list[str] = []
    invalid: list[str] = []
    ci = _parse_ci(doc["ci"], problems, known_scenes, known_methods) if "ci" in doc else None
    defaults: dict = {}
    d = doc.get("defaults", {})
    if not isinstance(d, dict):
        problems.append("[defaults] must be a table")
        d = {}
    for metric, spec in d.items():
        b = _parse_bound(metric, spec, "defaults", problems, invalid)
        if b:
            defaults[metric] = b
    scene_bounds: dict = {}
    entries: dict = {}
    for scene, table in doc.items():
        if scene in RESERVED_TABLES:
            continue
        if not isinstance(table, dict):
            problems.append(f"{scene} = {table!r}: top-level keys must be tables ([ci], [defaults], [scene.method])")
            continue
        if known_scenes and scene not in known_scenes:
            problems.append(f"[{scene}]: unknown scene (known: {', '.join(known_scenes)})")
            continue
        own = scene_bounds.setdefault(scene, {})
        for key, spec in table.items():
            if key in known_methods:
                if not isinstance(spec, dict):
                    problems.append(f"[{scene}.{key}] must be a table of metric bounds")
                    continue
                e = entries.setdefault((scene, key), {})
                for metric, mspec in spec.items():
                    b = _parse_bound(metric, mspec, f"{scene}.{key}", problems, invalid)
                    if b:
                        e[metric] = b
            elif key in GATED:
                b = _parse_bound(key, spec, scene, problems, invalid)
                if b:
                    own[key] = b
            elif isinstance(spec, dict) and not (set(spec) <= {"max", "min"}):
                problems.append(f"[{scene}.{key}]: unknown method (known: {', '.join(known_methods)})")
            else:
                problems.append(f"[{scene}] {key}: unknown metric or method (metrics: {', '.join(GATED)}; "
                                f"methods: {', '.join(known_methods)})")
    if invalid:
        raise HarnessError(f"invalid bound{'s' if len(invalid) > 1 else ''}: {'; '.join(invalid)}")
    return Thresholds(ci, defaults, scene_bounds, entries, problems)


def bounds_for(th: Thresholds, scene: str, method: str) -> dict[str, Bound]:
    """The merged bounds of one (scene, method): ``[defaults]`` < ``[scene]`` < ``[scene.method]``."""
    out: dict[str, Bound] = dict(th.defaults)
    out.update(th.scene_bounds.get(scene, {}))
    out.update(th.entries.get((scene, method), {}))
    return out


# -- gates ------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Gate:
    scene: str
    method: str
    metric: str
    kind: str
    allowed: float | None
    measured: float | None
    passed: bool
    source: str = ""
    note: str = ""

    def to_json(self) -> dict:
        return jsonable(dataclasses.asdict(self))


def evaluate_gates(th: Thresholds, measured: Mapping[tuple, Mapping[str, Any]]) -> tuple[list, list]:
    """Compare measured metrics with the merged bounds.

    Parameters
    ----------
    th : Thresholds
    measured : {(scene, method): {metric: value}}

    Returns
    -------
    gates, problems : list of Gate, list of str
        One Gate per (scene, method, gated metric); problems are the thresholds file's own plus
        every (scene, method) without a ``[scene.method]`` table and every gated metric left
        without a bound after merging.
    """
    gates, problems = [], list(th.problems)
    if th.ci is not None and th.ci.metric_config and th.ci.metric_config != metric_config_digest():
        problems.append(f"[ci] metric_config = {th.ci.metric_config!r}, but harness.scoring.metrics now has "
                        f"{metric_config_digest()!r}: the metric definitions, display transform or FLIP settings "
                        f"changed since the thresholds were measured; re-measure them "
                        f"(`ssct-harness baseline thresholds`) in a reviewed commit")
    for (scene, method), values in measured.items():
        if (scene, method) not in th.entries:
            problems.append(f"[{scene}.{method}]: missing entry in the thresholds file ({th.path or 'thresholds'})")
        bounds = bounds_for(th, scene, method)
        for metric, kind in GATED.items():
            b = bounds.get(metric)
            value = values.get(metric)
            if b is None:
                problems.append(f"[{scene}.{method}] {metric}: no bound (not in [{scene}.{method}], [{scene}] "
                                f"nor [defaults])")
                gates.append(Gate(scene, method, metric, kind, None, value, False, "", "no bound"))
                continue
            ok = b.accepts(value)
            note = "" if value is not None else "not measured"
            gates.append(Gate(scene, method, metric, kind, b.value, value, ok, b.source, note))
    return gates, problems


# -- baselines --------------------------------------------------------------------------------------

def baseline_path(directory, scene: str, method: str) -> Path:
    return Path(directory) / f"{scene}_{method}.npz"


def frame_digest(frame) -> str:
    """SHA-256 (first 16 hex digits) of every field of a Frame and its camera: tells whether
    two baselines were computed from the same input."""
    h = hashlib.sha256()
    h.update(json.dumps(frame.camera.to_dict(), sort_keys=True).encode())
    for name in ("color", "depth", "normal", "roughness", "specular_albedo", "reflective"):
        a = np.ascontiguousarray(getattr(frame, name))
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def save_baseline(path, radiance, coverage, meta: Mapping) -> None:
    """Write one baseline (compressed npz: radiance float32 (H, W, 3), coverage float32 (H, W),
    meta as JSON) through a temporary file and a rename."""
    buf = io.BytesIO()
    np.savez_compressed(buf, radiance=np.asarray(radiance, np.float32), coverage=np.asarray(coverage, np.float32),
                        meta=np.array(json.dumps(jsonable(dict(meta, format=BASELINE_FORMAT)), sort_keys=True)))
    write_atomically(Path(path), buf.getvalue())


def load_baseline(path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(radiance, coverage, meta) of a baseline file; HarnessError if it is unreadable."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            return (np.asarray(z["radiance"]), np.asarray(z["coverage"]), json.loads(str(z["meta"])))
    except FileNotFoundError:
        raise
    except Exception as e:
        raise HarnessError(f"baseline {str(path)!r} is unreadable: {type(e).__name__}: {e}") from None


def compare_arrays(new, old, *, rtol: float = BASELINE_RTOL, atol: float = BASELINE_ATOL) -> dict:
    """Per-pixel comparison ``|new - old| <= atol + rtol * |old|``.

    Returns ``{"equal_shape", "max_abs", "max_rel", "bad", "size", "worst"}``: the largest
    absolute and relative (``|new - old| / |old|``, over pixels where old != 0) differences, the
    number of elements outside the tolerance, and the index of the worst one (largest excess
    over the tolerance), or None. Non-finite values count as outside unless equal on both sides.
    """
    new = np.asarray(new, dtype=np.float64)
    old = np.asarray(old, dtype=np.float64)
    if new.shape != old.shape:
        return {"equal_shape": False, "shape_new": list(new.shape), "shape_old": list(old.shape),
                "max_abs": None, "max_rel": None, "bad": int(max(new.size, old.size)), "size": int(new.size),
                "worst": None}
    with np.errstate(invalid="ignore", over="ignore"):
        diff = np.abs(new - old)
        same_nonfinite = ~np.isfinite(new) & (new == old)
        diff = np.where(same_nonfinite, 0.0, np.where(np.isnan(diff), np.inf, diff))
        excess = diff - (atol + rtol * np.abs(np.where(np.isfinite(old), old, 0.0)))
        nz = old != 0
        rel = np.where(nz, diff / np.where(nz, np.abs(old), 1.0), np.where(diff > 0, np.inf, 0.0))
    bad = excess > 0
    worst = None
    if bad.any():
        worst = [int(i) for i in np.unravel_index(int(np.argmax(np.where(bad, excess, -np.inf))), new.shape)]
    return {"equal_shape": True, "max_abs": float(diff.max()) if diff.size else 0.0,
            "max_rel": float(rel.max()) if rel.size else 0.0, "bad": int(np.count_nonzero(bad)),
            "size": int(new.size), "worst": worst}


@dataclasses.dataclass
class BaselineCheck:
    scene: str
    method: str
    path: str
    status: str                 #: "match" | "differs" | "missing" | "mismatch" (case or shape) | "unreadable"
    passed: bool
    radiance: dict | None = None
    coverage: dict | None = None
    note: str = ""

    def to_json(self) -> dict:
        return jsonable(dataclasses.asdict(self))

    def summary(self) -> str:
        if self.status in ("match", "differs"):
            r, c = self.radiance, self.coverage
            s = (f"radiance max |d| {_g(r['max_abs'])} (rel {_g(r['max_rel'])}), {r['bad']} of {r['size']} "
                 f"values outside; coverage max |d| {_g(c['max_abs'])}, {c['bad']} outside")
            if r.get("worst") is not None:
                s += f"; worst radiance at (row, col, ch) = {tuple(r['worst'])}"
            return s + (f"; {self.note}" if self.note else "")
        return self.note


def _g(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def check_baseline(path, radiance, coverage, *, scene: str = "", method: str = "", expect: Mapping | None = None,
                   rtol: float = BASELINE_RTOL, atol: float = BASELINE_ATOL) -> BaselineCheck:
    """Compare a method's output with its stored baseline.

    ``expect`` holds the case keys the baseline must have been made for (resolution, roughness);
    a different case is a ``mismatch``. When the output differs and the baseline recorded the
    input frame's digest (``expect["frame"]``), the note says whether the input changed too.
    """
    path = Path(path)
    if not path.is_file():
        return BaselineCheck(scene, method, str(path), "missing", False,
                             note="no baseline; create it with `ssct-harness baseline update`")
    try:
        old_r, old_c, meta = load_baseline(path)
    except HarnessError as e:
        return BaselineCheck(scene, method, str(path), "unreadable", False, note=str(e))
    expect = dict(expect or {})
    for key in ("resolution", "roughness"):
        if key in expect and key in meta and jsonable(expect[key]) != meta[key]:
            return BaselineCheck(scene, method, str(path), "mismatch", False,
                                 note=f"baseline was made for {key} {meta[key]}, this run uses {jsonable(expect[key])}; "
                                      f"run `ssct-harness baseline update`")
    r = compare_arrays(radiance, old_r, rtol=rtol, atol=atol)
    c = compare_arrays(coverage, old_c, rtol=rtol, atol=atol)
    if not (r["equal_shape"] and c["equal_shape"]):
        return BaselineCheck(scene, method, str(path), "mismatch", False, r, c,
                             note=f"shape differs: radiance {r.get('shape_new')} vs baseline {r.get('shape_old')}")
    ok = r["bad"] == 0 and c["bad"] == 0
    note = ""
    if not ok:
        notes = []
        if "frame" in expect and meta.get("frame") and expect["frame"] != meta["frame"]:
            notes.append(f"the input frame differs from the baseline's (digest {expect['frame']} vs {meta['frame']}): "
                         "the references were rendered differently (scene change, Mitsuba/LLVM version, or a "
                         "non-reproducible render)")
        elif "frame" in expect and meta.get("frame"):
            notes.append("same input frame as the baseline: the method's output changed")
        if "settings" in expect and meta.get("settings") is not None and jsonable(expect["settings"]) != meta["settings"]:
            notes.append("settings differ from the baseline's")
        note = "; ".join(notes)
    return BaselineCheck(scene, method, str(path), "match" if ok else "differs", ok, r, c, note)


# -- running the CI set -----------------------------------------------------------------------------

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
        method, field = lhs.strip().rsplit(".", 1)     # a plugin's name may hold dots (module.path:NAME)
    except ValueError:
        raise HarnessError(f"malformed setting {text!r}: expected METHOD.FIELD=VALUE, e.g. hzct.max_iterations=8") from None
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


def ci_specs(ci: CIConfig, *, scenes: Sequence[str] | None = None, cache_dir=DEFAULT_CACHE, force: bool = False,
             progress: bool | None = None) -> list[CaseSpec]:
    """CaseSpecs of the CI set (Mitsuba references, rendered once and cached in ``cache_dir``)."""
    from harness.scoring.compare import mitsuba_cases
    return mitsuba_cases(list(scenes or ci.scenes), tuple(ci.resolution), [ci.roughness], spp=ci.spp, force=force,
                         cache_dir=cache_dir, progress=progress)


@dataclasses.dataclass
class MethodResult:
    method: str
    settings: dict
    metrics: dict                  #: metrics.score against the reference, plus "coverage"
    metrics_seed2: dict | None     #: the same against the second-seed reference (calibration only)
    radiance: np.ndarray
    coverage: np.ndarray
    time_ms: dict


@dataclasses.dataclass
class CaseResult:
    scene: str
    resolution: tuple
    roughness: float
    frame: str                     #: frame_digest of the input
    reference_noise: dict          #: second-seed reference against the first
    reference_meta: dict
    methods: dict                  #: name -> MethodResult


@dataclasses.dataclass
class CIRun:
    cases: list
    wall_s: float
    config: dict

    def measured(self) -> dict:
        return {(c.scene, name): r.metrics for c in self.cases for name, r in c.methods.items()}


def _mean_coverage(coverage, mask) -> float:
    return float(np.asarray(coverage, np.float64)[mask].mean())


def run_cases(specs: Sequence[CaseSpec], methods: Mapping, *, seed2: bool = False, progress: bool | None = None,
              backend: str = "cpu") -> CIRun:
    """Run every method (at its default, or pinned, settings) on every case and score it.

    Uses :func:`harness.scoring.compare.compare` without sweeps and with one timed run after the compile
    run (times are recorded but never gated). ``seed2`` also scores each method against the
    second-seed reference (how far a metric moves with the reference's noise; used to size margins).
    """
    t0 = time.perf_counter()
    comp = compare(specs, dict(methods), sweep=False, runs=1, backend=backend, progress=progress,
                   extra_config={"command": "check"})
    cases = []
    for case in comp.cases:
        mask = case.frame.reflective
        noise = next((n["metrics"] for n in comp.data["reference_noise"] if n["scene"] == case.scene
                      and n["roughness"] == case.roughness), {})
        out = {}
        for name, run in case.runs.items():
            m = dict(run.metrics)
            m["coverage"] = _mean_coverage(run.reflection.coverage, mask)
            m2 = None
            if seed2:
                m2 = metrics.score(run.test, np.asarray(case.references.reflection_seed2, np.float32), mask,
                                   label=f"{name} on {case.scene} vs the second-seed reference")
                m2["coverage"] = m["coverage"]
            out[name] = MethodResult(name, settings_dict(run.settings), m, m2,
                                     np.asarray(run.reflection.radiance, np.float32),
                                     np.asarray(run.reflection.coverage, np.float32), run.time_ms)
        meta = getattr(case.references, "meta", {}) or {}
        cases.append(CaseResult(case.scene, tuple(case.resolution), case.roughness, frame_digest(case.frame),
                                noise, dict(meta) if isinstance(meta, Mapping) else {}, out))
    return CIRun(cases, time.perf_counter() - t0, comp.data["config"])


def _baseline_meta(case: CaseResult, r: MethodResult) -> dict:
    return {"scene": case.scene, "method": r.method, "resolution": list(case.resolution),
            "roughness": case.roughness, "settings": r.settings, "frame": case.frame,
            "reference_spp": case.reference_meta.get("spp"),
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


# -- the verdict ------------------------------------------------------------------------------------

@dataclasses.dataclass
class Verdict:
    gates: list
    baselines: list
    problems: list
    run: CIRun | None = None
    config: dict = dataclasses.field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return (not self.problems and all(g.passed for g in self.gates)
                and all(b.passed for b in self.baselines))

    def failures(self) -> dict:
        return {"gates": sum(not g.passed for g in self.gates),
                "baselines": sum(not b.passed for b in self.baselines), "problems": len(self.problems)}

    def to_json(self) -> dict:
        doc = {"passed": self.passed, "failures": self.failures(), "config": self.config,
               "gates": [g.to_json() for g in self.gates], "baselines": [b.to_json() for b in self.baselines],
               "problems": list(self.problems)}
        if self.run is not None:
            doc["wall_s"] = self.run.wall_s
            doc["reference_noise"] = [{"scene": c.scene, "metrics": c.reference_noise} for c in self.run.cases]
            doc["time_ms"] = [{"scene": c.scene, "method": n, "total": r.time_ms.get("total")}
                              for c in self.run.cases for n, r in c.methods.items()]
        return jsonable(doc)

    def write_json(self, path) -> None:
        write_atomically(Path(path), json.dumps(self.to_json(), indent=1, allow_nan=False) + "\n")

    def format(self) -> str:
        lines = [f"{'scene':10s} {'method':6s} {'metric':12s} {'measured':>11s}    {'allowed':>11s}  result"]
        for g in self.gates:
            op = "<=" if g.kind == "max" else ">="
            res = "ok" if g.passed else "FAIL"
            if not g.passed and g.measured is not None and g.allowed is not None:
                res += f" ({_excess(g)})"
            lines.append(f"{g.scene:10s} {g.method:6s} {g.metric:12s} {_fmt(g.measured):>11s} {op} "
                         f"{_fmt(g.allowed):>11s}  {res}{'  ' + g.note if g.note else ''}")
        if self.baselines:
            lines.append("")
            lines.append(f"baselines (|new - old| <= {BASELINE_ATOL:g} + {BASELINE_RTOL:g} |old| per value):")
            for b in self.baselines:
                lines.append(f"  {b.scene:10s} {b.method:6s} {b.status.upper() if not b.passed else 'ok':9s} "
                             f"{b.summary()}")
        if self.run is not None and any(c.reference_noise for c in self.run.cases):
            lines.append("")
            lines.append("reference noise (second-seed reference against the first; the floor under every score):")
            for c in self.run.cases:
                n = c.reference_noise or {}
                lines.append(f"  {c.scene:10s} relmse {_fmt(n.get('relmse'))}, flip_ldr {_fmt(n.get('flip_ldr'))}, "
                             f"flip_hdr {_fmt(n.get('flip_hdr'))}")
        if self.problems:
            lines.append("")
            lines.append("thresholds file problems:")
            lines += [f"  {p}" for p in self.problems]
        f = self.failures()
        lines.append("")
        n_g, n_b = len(self.gates), len(self.baselines)
        if self.passed:
            lines.append(f"check: PASSED ({n_g} gates, {n_b} baselines)")
        else:
            lines.append(f"check: FAILED ({f['gates']} of {n_g} gates, {f['baselines']} of {n_b} baselines, "
                         f"{f['problems']} thresholds-file problems)")
        return "\n".join(lines)


def _fmt(v) -> str:
    if v is None:
        return "-"
    v = float(v)
    if math.isinf(v):
        return "inf"
    if v == int(v) and abs(v) < 1e6:
        return f"{int(v)}"
    return f"{v:.5g}"


def _excess(g: Gate) -> str:
    if g.allowed == 0 or math.isinf(float(g.measured)):
        return f"{_fmt(g.measured)} vs {_fmt(g.allowed)}"
    return f"{(float(g.measured) / g.allowed - 1) * 100:+.1f} %"


def check(th: Thresholds, run: CIRun, *, baselines_dir=DEFAULT_BASELINES, baselines: bool = True,
          rtol: float = BASELINE_RTOL, atol: float = BASELINE_ATOL) -> Verdict:
    """The verdict of a CI run: every gate, every baseline, every thresholds-file problem."""
    gates, problems = evaluate_gates(th, run.measured())
    checks = []
    if baselines:
        for case in run.cases:
            for name, r in case.methods.items():
                expect = {"resolution": list(case.resolution), "roughness": case.roughness, "frame": case.frame,
                          "settings": r.settings}
                checks.append(check_baseline(baseline_path(baselines_dir, case.scene, name), r.radiance, r.coverage,
                                             scene=case.scene, method=name, expect=expect, rtol=rtol, atol=atol))
                checks[-1].path = _display_path(checks[-1].path)
    config = {"thresholds": th.path, "baselines_dir": str(baselines_dir) if baselines else None,
              "baseline_rtol": rtol, "baseline_atol": atol, "ci": th.ci.to_json() if th.ci else None,
              "run": run.config}
    return Verdict(gates, checks, problems, run, config)


def update_baselines(run: CIRun, directory=DEFAULT_BASELINES) -> list[tuple[str, str]]:
    """Rewrite the baselines of every (case, method) of a finished run.

    Every file goes through a temporary file and a rename; call this only after the whole run
    succeeded, so a failed run leaves every baseline as it was. Returns ``[(path, change)]``, where
    change is "new", "unchanged" or the largest differences against the old file.
    """
    out = []
    for case in run.cases:
        for name, r in case.methods.items():
            path = baseline_path(directory, case.scene, name)
            if not path.is_file():
                change = "new"
            else:
                try:
                    old_r, old_c, meta = load_baseline(path)
                    dr, dc = compare_arrays(r.radiance, old_r, rtol=0, atol=0), compare_arrays(r.coverage, old_c,
                                                                                               rtol=0, atol=0)
                    if not (dr["equal_shape"] and dc["equal_shape"]):
                        change = f"shape changed: {list(old_r.shape)} -> {list(r.radiance.shape)}"
                    elif dr["bad"] == 0 and dc["bad"] == 0:
                        change = "unchanged"
                    else:
                        change = (f"radiance max |d| {_g(dr['max_abs'])} (max rel {_g(dr['max_rel'])}, "
                                  f"{dr['bad']} of {dr['size']} values changed); coverage max |d| "
                                  f"{_g(dc['max_abs'])} ({dc['bad']} changed)")
                        if meta.get("frame") and meta["frame"] != case.frame:
                            change += "; input frame changed"
                except HarnessError as e:
                    change = f"replaced an unreadable file ({e})"
            save_baseline(path, r.radiance, r.coverage, _baseline_meta(case, r))
            out.append((_display_path(path), change))
    return out


def _display_path(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


# -- proposing thresholds ---------------------------------------------------------------------------

#: Margins of :func:`propose_bound`: relative (of the measured value; for ssim of 1 - ssim), an
#: absolute floor, and the multiple of the second-seed spread that the margin must at least cover.
MARGINS = {"relmse": (0.15, 1e-4), "flip_hdr": (0.05, 0.003), "flip_ldr": (0.05, 0.003),
           "delta_e_itp": (0.10, 0.05), "ssim": (0.10, 0.003), "psnr": (0.0, 0.5), "coverage": (0.03, 0.01)}
SEED_SPREAD_K = 3.0


def propose_bound(metric: str, measured: float, seed2: float | None = None) -> tuple[float, str]:
    """A threshold for one metric from its measured value (and the second-seed value).

    Margin = max(relative share of the value, absolute floor, 3 x |measured - seed2|): the
    methods are deterministic, so what moves a metric between runs is the reference's noise (a
    reference rendered with another seed, or on another backend) plus harmless method changes.
    Returns (bound, reason for the comment).
    """
    kind = GATED[metric]
    if metric == "nonfinite":
        return 0.0, "no NaN/Inf/negative pixel is ever allowed"
    rel, floor = MARGINS[metric]
    spread = abs(measured - seed2) if seed2 is not None and math.isfinite(seed2) and math.isfinite(measured) else 0.0
    base = (1.0 - measured) if metric == "ssim" else abs(measured)
    parts = {f"{rel * 100:g} %": rel * base, f"floor {floor:g}": floor, f"{SEED_SPREAD_K:g} x seed spread": SEED_SPREAD_K * spread}
    why, margin = max(parts.items(), key=lambda kv: kv[1])
    if not math.isfinite(measured):
        return (measured, "infinite (identical images)")
    bound = measured + margin if kind == "max" else measured - margin
    if metric == "coverage":
        bound = max(0.0, bound)
    if metric == "ssim":
        bound = min(bound, 1.0)
    return bound, f"margin {why} = {margin:.3g}" + (f" (seed spread {spread:.2g})" if seed2 is not None else "")


def _round_bound(v: float, kind: str) -> float:
    """Round a bound to 3 significant digits, outwards (up for max, down for min)."""
    if v == 0 or not math.isfinite(v):
        return v
    e = math.floor(math.log10(abs(v))) - 2
    q = 10.0 ** e
    r = (math.ceil(v / q) if kind == "max" else math.floor(v / q)) * q
    return float(f"{r:.6g}")


def _toml_key(name: str) -> str:
    """A TOML key for a method name: bare where TOML allows it, else quoted (``"hzct@paper"``)."""
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else '"' + name.replace('"', '\\"') + '"'


def propose_thresholds(run: CIRun, ci: CIConfig, *, command: str = "") -> str:
    """A draft ``thresholds.toml`` from a CI run (with ``seed2=True``): every bound with the
    measured value and the margin's reason in its comment. Review before committing."""
    date = datetime.date.today().isoformat()
    out = ["# CI regression thresholds for `ssct-harness check` (harness/gate.py).",
           "#",
           "# Per scene and method: the allowed maximum of each error metric (minimum for ssim, psnr and",
           "# coverage) against the Mitsuba reference, on the [ci] case set. [defaults] is merged under",
           "# [scene], which is merged under [scene.method]; a (scene, method) that runs without its own",
           "# table, or a name the harness does not know, fails the check.",
           "#",
           "# The methods are deterministic: what moves a metric between machines is the reference's",
           "# Monte-Carlo noise (a re-render with another seed or backend) and harmless method changes.",
           "# Each bound = measured value + margin, margin = max(relative share, absolute floor,",
           f"# {SEED_SPREAD_K:g} x |value against reference seed 1 - value against seed 2|); relative shares: "
           + ", ".join(f"{k} {v[0] * 100:g} %" for k, v in MARGINS.items() if v[0]) + ";",
           "# psnr uses a 0.5 dB floor, ssim's share is of (1 - ssim). Bounds are rounded outwards to 3 digits.",
           "# Tighten or loosen only in a reviewed commit whose message states the new measurement.",
           f"# Measured {date}" + (f" with `{command}`" if command else "") + ".",
           "",
           "[ci]",
           f"scenes = [{', '.join(json.dumps(s) for s in ci.scenes)}]",
           f"methods = [{', '.join(json.dumps(m) for m in ci.methods)}]",
           f"resolution = [{ci.resolution[0]}, {ci.resolution[1]}]",
           f"roughness = {ci.roughness!r}",
           ]
    if ci.spp is not None:
        out.append(f"spp = {ci.spp}    # reference samples per pixel")
    d = metrics.metric_config()
    out.append(f'metric_config = "{metric_config_digest()}"    # harness.scoring.metrics config digest: display '
               f'{d["display"]["exposure_ev"]:+g} EV, FLIP {d["flip_ldr"]["ppd"]:g} ppd, HDR-FLIP '
               f'{d["flip_hdr"]["start_exposure"]:+g}..{d["flip_hdr"]["stop_exposure"]:+g} EV')
    out += ["", "[defaults]", "nonfinite = { max = 0 }    # a NaN, Inf or negative pixel fails the run anyway"]
    for case in run.cases:
        n = case.reference_noise or {}
        out += ["", f"# {case.scene}: reference noise (second seed against the first): "
                    f"relmse {_fmt(n.get('relmse'))}, flip_ldr {_fmt(n.get('flip_ldr'))}, "
                    f"flip_hdr {_fmt(n.get('flip_hdr'))}"]
        for name, r in case.methods.items():
            out.append(f"[{case.scene}.{_toml_key(name)}]")
            for metric, kind in GATED.items():
                if metric == "nonfinite":
                    continue
                v = r.metrics.get(metric)
                if v is None:
                    continue
                s2 = (r.metrics_seed2 or {}).get(metric)
                bound, why = propose_bound(metric, float(v), None if s2 is None else float(s2))
                if not math.isfinite(bound):
                    continue
                bound = _round_bound(bound, kind)
                cmt = f"measured {_fmt(v)}" + (f" (seed 2: {_fmt(s2)})" if s2 is not None and metric != "coverage" else "")
                cmt += f"; {why}"
                out.append(f"{metric + ' =':14s} {{ {kind} = {bound!r} }}".ljust(40) + f"# {cmt}")
    return "\n".join(out) + "\n"
