"""CI regression gates: quality thresholds against the Mitsuba references, and per-pixel
baselines of every method's own output.

Two kinds of gate:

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
    reproducible to about 1e-6). Any change of a method's output fails the check until
    the baselines are rewritten on purpose (``ssct-harness baseline update``). Each CI case's
    input frame is stored beside them (``<scene>_frame.npz``), and the check runs the methods on
    it where this machine renders another frame; kernels are compiled for the AVX2 level
    (:data:`BASELINE_LLVM_TARGET`) on every CPU, so the comparison depends on the code alone.

(C) **Work**: each built-in method's texel fetches (``ssct.work``) against the count its baseline
    recorded, times ``1 + [ci] fetches_tolerance`` (:func:`work_gate`). The counts are exact, so
    this gate never flakes; a plugin without counters has none.

The package, one job per module:

* :mod:`.thresholds`: the thresholds file: :func:`load_thresholds`, :func:`parse_thresholds`,
  :func:`bounds_for`;
* :mod:`.gates`: :func:`evaluate_gates` (a run's metrics against the bounds), :func:`work_gate`;
* :mod:`.baselines`: :func:`compare_arrays`, :func:`preflight_baselines`, :func:`check_baseline`, :func:`save_baseline`,
  :func:`update_baselines`;
* :mod:`.run`: :func:`ci_specs` + :func:`run_cases` (the CI run), :func:`check` (the verdict);
* :mod:`.propose`: :func:`propose_thresholds` (a draft ``thresholds.toml`` from a run).
"""

from __future__ import annotations

from harness.io.digest import frame_digest
from harness.suites.gate.baselines import (
    BASELINE_ATOL,
    BASELINE_FORMAT,
    BASELINE_LLVM_TARGET,
    BASELINE_RTOL,
    DEFAULT_BASELINES,
    BaselineCheck,
    baseline_path,
    check_baseline,
    compare_arrays,
    frame_path,
    load_baseline,
    load_stored_frame,
    preflight_baselines,
    save_baseline,
    update_baselines,
)
from harness.suites.gate.gates import Gate, evaluate_gates, work_gate
from harness.suites.gate.propose import MARGINS, SEED_SPREAD_K, propose_bound, propose_thresholds
from harness.suites.gate.run import (
    CICaseResult,
    CIRun,
    MethodResult,
    PinnedMethod,
    StoredRun,
    Verdict,
    apply_overrides,
    check,
    ci_specs,
    parse_override,
    run_cases,
)
from harness.suites.gate.thresholds import (
    BOUND_RANGE,
    DEFAULT_THRESHOLDS,
    GATED,
    RESERVED_TABLES,
    ROOT,
    Bound,
    CIConfig,
    Thresholds,
    bounds_for,
    format_value,
    load_thresholds,
    metric_config_digest,
    parse_thresholds,
)

__all__ = [
    "GATED",
    "ROOT",
    "DEFAULT_THRESHOLDS",
    "DEFAULT_BASELINES",
    "BASELINE_RTOL",
    "BASELINE_ATOL",
    "BASELINE_FORMAT",
    "BASELINE_LLVM_TARGET",
    "frame_path",
    "load_stored_frame",
    "BOUND_RANGE",
    "RESERVED_TABLES",
    "MARGINS",
    "SEED_SPREAD_K",
    "CIConfig",
    "metric_config_digest",
    "Bound",
    "Thresholds",
    "Gate",
    "BaselineCheck",
    "MethodResult",
    "CICaseResult",
    "StoredRun",
    "CIRun",
    "Verdict",
    "load_thresholds",
    "parse_thresholds",
    "bounds_for",
    "evaluate_gates",
    "work_gate",
    "ci_specs",
    "run_cases",
    "check",
    "frame_digest",
    "baseline_path",
    "save_baseline",
    "load_baseline",
    "preflight_baselines",
    "compare_arrays",
    "check_baseline",
    "update_baselines",
    "propose_bound",
    "propose_thresholds",
    "parse_override",
    "apply_overrides",
    "PinnedMethod",
    "format_value",
]
