"""The thresholds file (``thresholds.toml`` at the repository root): its parser and the merged
bounds of each (scene, method). The layout of the file is described in :mod:`harness.suites.gate`."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from harness.errors import HarnessError
from harness.frames.render import MAX_SPP
from harness.io.bounded import read_toml
from harness.io.jsonable import jsonable
from harness.io.labels import SCENE_ROUGHNESS
from harness.scoring import metrics
from harness.scoring.limits import check_resolution
from harness.scoring.plugins import is_spec, known_names

#: The repository root (``harness/suites/gate/`` is three folders below it).
ROOT = Path(__file__).resolve().parents[3]
DEFAULT_THRESHOLDS = ROOT / "thresholds.toml"

#: Gated metric -> the direction of its bound ("max": lower is better, "min": higher is better).
#: All but ``coverage`` come from :func:`harness.scoring.metrics.score` against the reference;
#: ``coverage`` is the method's mean coverage over the reflective pixels.
GATED: dict[str, str] = {
    "relmse": "max",
    "flip_hdr": "max",
    "flip_ldr": "max",
    "delta_e_itp": "max",
    "ssim": "min",
    "psnr": "min",
    "coverage": "min",
    "nonfinite": "max",
}

#: Where each bound is meaningful: (lowest, highest) allowed value, both finite. A bound outside
#: its range never bites or always fails (max = inf, coverage min = -5, a negative max), so the
#: thresholds file is refused (exit 2) instead of passing or failing every run.
BOUND_RANGE: dict[str, tuple[float, float]] = {
    "relmse": (0.0, 1e30),
    "flip_hdr": (0.0, 1.0),
    "flip_ldr": (0.0, 1.0),
    "delta_e_itp": (0.0, 1e30),
    "ssim": (-1.0, 1.0),
    "psnr": (0.0, 1e3),
    "coverage": (0.0, 1.0),
    "nonfinite": (0.0, 1e30),
}

RESERVED_TABLES = ("ci", "defaults")


#: The work gate's default tolerance (``[ci] fetches_tolerance``): a method may fetch this fraction more
#: texels than its baseline recorded before the check fails; the counts themselves never move between runs.
FETCHES_TOLERANCE = 0.02
#: The largest ``fetches_tolerance`` the file may set (10 x the baseline's fetches would gate nothing).
MAX_FETCHES_TOLERANCE = 1.0


@dataclasses.dataclass(frozen=True)
class CIConfig:
    """The case set of the CI gate (the ``[ci]`` table)."""

    scenes: tuple
    methods: tuple
    resolution: tuple
    roughness: float | str  #: a GGX alpha or "scene" (the scenes' own materials)
    spp: int | None
    metric_config: str | None = None  #: metric_config_digest() the thresholds were measured under
    fetches_tolerance: float = FETCHES_TOLERANCE  #: the work gate: new fetches <= baseline's x (1 + this)

    def to_json(self) -> dict:
        return {
            "scenes": list(self.scenes),
            "methods": list(self.methods),
            "resolution": list(self.resolution),
            "roughness": self.roughness,
            "spp": self.spp,
            "metric_config": self.metric_config,
            "fetches_tolerance": self.fetches_tolerance,
        }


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
    source: str = ""  #: the table it came from: "defaults", "scene" or "scene.method"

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
    defaults: dict  #: metric -> Bound
    scene_bounds: dict  #: scene -> {metric -> Bound}
    entries: dict  #: (scene, method) -> {metric -> Bound}
    problems: list
    path: str = ""


def load_thresholds(
    path=DEFAULT_THRESHOLDS, *, known_scenes: Sequence[str] | None = None, known_methods: Sequence[str] | None = None
) -> Thresholds:
    """Read and parse a thresholds file: HarnessError naming the file when it is not a regular file
    of at most 1 MiB, not UTF-8, not valid TOML, nests too deep or holds an integer beyond 64 bits
    (:mod:`harness.io.bounded`)."""
    path = Path(path)
    doc = read_toml(path, f"thresholds file {str(path)!r}")  # a regular file, <= 1 MiB, bounded nesting
    try:
        th = parse_thresholds(doc, known_scenes=known_scenes, known_methods=known_methods)
    except HarnessError as e:
        raise HarnessError(f"thresholds file {str(path)!r}: {e}") from None
    th.path = str(path)
    return th


def _known_scenes() -> list[str]:
    try:
        import scenes  # deferred: a scene registry that does not import gives no known scenes (the except below)

        return list(scenes.SCENES)
    except (ImportError, AttributeError):
        return []


def _known_methods() -> list[str]:
    return known_names()


def _parse_bound(metric: str, spec, where: str, problems: list, invalid: list) -> Bound | None:
    if metric not in GATED:
        problems.append(f"[{where}] {metric}: unknown metric (gated metrics: {', '.join(GATED)})")
        return None
    kind = GATED[metric]
    if not isinstance(spec, dict):
        problems.append(f"[{where}] {metric}: expected an inline table {{ {kind} = ... }}, got {spec!r}")
        return None
    other = "min" if kind == "max" else "max"
    if other in spec:  # a bound on the side where it never bites: the file is broken, not incomplete
        side = "above (an upper bound { max = ... })" if kind == "max" else "below (a lower bound { min = ... })"
        invalid.append(f"[{where}] {metric}.{other} = {spec[other]!r}: {metric} is gated from {side} only")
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


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_strings(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


#: The type of each [ci] key: (test, what it must be). A value of another type is refused (exit 2),
#: never converted (spp = true is not 1, spp = 16.5 is not 16).
CI_TYPES = {
    "scenes": (_is_strings, "a list of scene names (strings)"),
    "methods": (_is_strings, "a list of method names (strings)"),
    "resolution": (lambda v: isinstance(v, list) and len(v) == 2 and all(map(_is_int, v)), "[W, H], two integers"),
    "roughness": (lambda v: _is_number(v) or v == SCENE_ROUGHNESS, "a number (GGX alpha) or 'scene'"),
    "spp": (_is_int, "an integer"),
    "metric_config": (lambda v: isinstance(v, str), "a string"),
    "fetches_tolerance": (_is_number, "a number (a fraction of the baseline's fetches)"),
}


def _check_ci_types(t: Mapping) -> None:
    bad = [f"{k} = {t[k]!r} must be {what}" for k, (ok, what) in CI_TYPES.items() if k in t and not ok(t[k])]
    if bad:
        raise HarnessError(f"[ci] has a value of the wrong type: {'; '.join(bad)}")


def _parse_ci(t, problems: list, known_scenes, known_methods) -> CIConfig | None:
    if not isinstance(t, dict):
        problems.append("[ci] must be a table")
        return None
    allowed = {"scenes", "methods", "resolution", "roughness", "spp", "metric_config", "fetches_tolerance"}
    for k in sorted(set(t) - allowed):
        problems.append(f"[ci] {k}: unknown key (known: {', '.join(sorted(allowed))})")
    _check_ci_types(t)
    try:
        scenes = tuple(str(s) for s in t["scenes"])
        methods = tuple(str(m) for m in t.get("methods", known_methods))
        W, H = (int(v) for v in t["resolution"])
        roughness = t["roughness"] if t["roughness"] == SCENE_ROUGHNESS else float(t["roughness"])
        spp = t.get("spp")
        spp = None if spp is None else int(spp)
        mc = t.get("metric_config")
        mc = None if mc is None else str(mc)
        tol = float(t.get("fetches_tolerance", FETCHES_TOLERANCE))
    except (KeyError, TypeError, ValueError) as e:
        raise HarnessError(
            f"[ci] needs scenes = [...], resolution = [W, H], roughness = alpha "
            f"(and optional methods, spp): {type(e).__name__}: {e}"
        ) from None
    bad_alpha = roughness != SCENE_ROUGHNESS and not 0.0 <= roughness <= 1.0
    if W < 1 or H < 1 or bad_alpha or (spp is not None and spp < 1) or not scenes:
        raise HarnessError(
            f"[ci] has an invalid value: resolution {W}x{H}, roughness {roughness}, spp {spp}, scenes {list(scenes)}"
        )
    try:
        check_resolution(W, H)
    except HarnessError as e:
        raise HarnessError(f"[ci] has an invalid value: {e}") from None
    if not 0.0 <= tol <= MAX_FETCHES_TOLERANCE:
        raise HarnessError(
            f"[ci] has an invalid value: fetches_tolerance {tol!r} must be in [0, {MAX_FETCHES_TOLERANCE:g}]"
        )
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
    return CIConfig(scenes, methods, (W, H), roughness, spp, mc, tol)


def parse_thresholds(
    doc: Mapping, *, known_scenes: Sequence[str] | None = None, known_methods: Sequence[str] | None = None
) -> Thresholds:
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
        # a module.path:NAME plugin the [ci] table runs has tables of its own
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
                problems.append(
                    f"[{scene}] {key}: unknown metric or method (metrics: {', '.join(GATED)}; "
                    f"methods: {', '.join(known_methods)})"
                )
    if invalid:
        raise HarnessError(f"invalid bound{'s' if len(invalid) > 1 else ''}: {'; '.join(invalid)}")
    return Thresholds(ci, defaults, scene_bounds, entries, problems)


def bounds_for(th: Thresholds, scene: str, method: str) -> dict[str, Bound]:
    """The merged bounds of one (scene, method): ``[defaults]`` < ``[scene]`` < ``[scene.method]``."""
    out: dict[str, Bound] = dict(th.defaults)
    out.update(th.scene_bounds.get(scene, {}))
    out.update(th.entries.get((scene, method), {}))
    return out


def format_value(v) -> str:
    """A measured value or a bound as the gate prints it: ``-`` for None, ``inf``, a whole number
    as such, else 5 significant digits."""
    if v is None:
        return "-"
    v = float(v)
    if math.isinf(v):
        return "inf"
    if v == int(v) and abs(v) < 1e6:
        return f"{int(v)}"
    return f"{v:.5g}"
