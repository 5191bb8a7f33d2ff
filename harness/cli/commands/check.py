"""ssct-harness check: the CI regression gate.

Runs the CI case set of thresholds.toml ([ci]: scenes, resolution, roughness, reference spp)
through the methods at their default settings, and checks

* every gated metric against its bound in thresholds.toml ([defaults] < [scene] < [scene.method]);
* every method's radiance and coverage against its baseline in references/baselines/, per pixel
  (|new - old| <= atol + rtol |old|, rtol 1e-5), computed on the input frame stored with the
  baselines (another CPU renders the scene to other bits), with the CPU kernels compiled for the
  AVX2 level (x86-64-v3) on every machine, so that the verdict depends on the code, not the CPU.

References are rendered once and cached (references/cache/); later runs take seconds.
Prints measured against allowed for every gate. Exit status 0 when everything passes, 1 on any
regression, baseline difference, or missing or unknown entry in thresholds.toml, and only then; 2 on
bad arguments, a broken thresholds file (unreadable, a bound that is not finite or on the
wrong side, a [ci] value of the wrong type), a --baselines path that cannot be a folder or a
baseline that cannot be read or is not float radiance/coverage (checked before anything renders),
a plugin method that exits, raises a BaseException or hangs (--plugin-timeout), a corrupt cache
entry that cannot be rendered again, any I/O failure, or a failed run; 130 when interrupted. --json PATH writes the verdict (also on failure; its folder is checked
for writing before anything runs).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

from harness.cli.args import (
    add_backend,
    add_cache_dir,
    add_cluster_args,
    add_force_references,
    add_methods,
    add_scenes,
    with_cluster,
)
from harness.cli.parse import parse_names
from harness.errors import HarnessError
from harness.frames.backend import init_backend, pinned_llvm_target
from harness.frames.cache import cache_root
from harness.io.atomic import check_dir_path, check_out_file, describe_oserror, write_atomically
from harness.io.labels import roughness_label
from harness.scoring.plugins import is_spec, known_names, resolve_methods
from harness.suites import gate
from ssct import backend as ssct_backend

log = logging.getLogger("harness.check")


def add_ci_args(p: argparse.ArgumentParser) -> None:
    """Arguments shared by `check` and `baseline`."""
    p.add_argument(
        "--thresholds",
        default=str(gate.DEFAULT_THRESHOLDS),
        help="thresholds file; its [ci] table defines the case set (default: thresholds.toml)",
    )
    p.add_argument(
        "--baselines",
        default=str(gate.DEFAULT_BASELINES),
        help="folder of the per-method .npz baselines (default: references/baselines)",
    )
    add_scenes(p, "all", known="CI scenes ([ci] scenes of --thresholds)")
    add_methods(p, "all", known="CI methods ([ci] methods of --thresholds, plugins included)", plugins=False)
    add_cache_dir(p)
    add_force_references(p)
    add_backend(p)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "check",
        help="CI gate: metrics against thresholds.toml, outputs against baselines",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_ci_args(p)
    p.add_argument("--json", default=None, metavar="PATH", help="write the verdict as JSON")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="METHOD.FIELD=VALUE",
        help="run a method with one setting changed, e.g. hzct.max_iterations=4 (repeatable)",
    )
    p.add_argument("--no-baselines", action="store_true", help="check the thresholds only")
    p.add_argument("--rtol", type=float, default=None, help="baseline relative tolerance (default: 1e-5)")
    p.add_argument("--atol", type=float, default=None, help="baseline absolute tolerance (default: 1e-6)")
    add_cluster_args(p)
    p.set_defaults(func=with_cluster(run))


def plan(args, *, baselines: bool = False):
    """Validate the arguments before anything runs: (thresholds, scenes, methods dict); with
    ``baselines``, also the --baselines folder and every baseline the check will read."""
    th = gate.load_thresholds(args.thresholds)
    if th.ci is None:
        raise HarnessError(f"{args.thresholds}: no [ci] table (scenes, resolution, roughness, spp)")
    scenes = parse_names(args.scenes, list(th.ci.scenes), "CI scene")
    registered = known_names()  # an unknown name in [ci] is a problem of the thresholds file (exit 1)
    methods = resolve_methods(
        args.methods, known=[m for m in th.ci.methods if m in registered or is_spec(m)], what="CI method"
    )
    overrides = [gate.parse_override(o, methods) for o in getattr(args, "overrides", [])]
    for m, _, _ in overrides:
        if m not in methods:
            raise HarnessError(f"--set for {m!r}, which this check does not run (methods: {', '.join(methods)})")
    check_dir_path(cache_root(args.cache_dir), "--cache-dir")
    if baselines:
        gate.preflight_baselines(args.baselines, [(s, m) for s in scenes for m in methods])
    return th, scenes, gate.apply_overrides(methods, overrides)


def execute(args, *, seed2: bool = False, baselines: bool = False):
    """Plan (``baselines``: the check's baselines too), then run the CI set with the CPU kernels
    compiled for :data:`~harness.suites.gate.BASELINE_LLVM_TARGET` (where they run on the CPU);
    returns (thresholds, CIRun, the LLVM target or None on CUDA). With ``baselines``, the methods
    also run on every stored baseline frame that differs from the one rendered here."""
    th, scenes, methods = plan(args, baselines=baselines)
    init_backend(args.backend)
    if ssct_backend.active() != "llvm":
        return (*_execute(args, th, scenes, methods, seed2, baselines), None)
    with pinned_llvm_target(gate.BASELINE_LLVM_TARGET) as target:
        return (*_execute(args, th, scenes, methods, seed2, baselines), target)


def _execute(args, th, scenes, methods, seed2, baselines):
    specs = gate.ci_specs(th.ci, scenes=scenes, cache_dir=args.cache_dir, force=args.force_references, progress=None)
    W, H = th.ci.resolution
    log.info(
        "%s: %d scene(s) x %d method(s) at %dx%d, roughness %s, reference spp %s",
        args.command,
        len(specs),
        len(methods),
        W,
        H,
        roughness_label(th.ci.roughness),
        th.ci.spp,
    )
    stored = args.baselines if baselines else None
    return th, gate.run_cases(specs, methods, seed2=seed2, backend=args.backend, progress=None, baselines_dir=stored)


def _write_error_verdict(path: Path, e: Exception) -> Exception:
    """{"passed": false, "error": ...} at --json; returns the error to report: ``e``, or, where the
    verdict cannot be written either, one HarnessError that names both (one line, exit 2)."""
    msg = describe_oserror(e) if isinstance(e, OSError) else str(e)
    try:
        write_atomically(path, json.dumps({"passed": False, "error": msg, "exit_status": 2}, indent=1) + "\n")
    except OSError as e2:
        return HarnessError(f"{msg}; the verdict was not written either: {describe_oserror(e2)}")
    return e


def run(args) -> int:
    t0 = time.perf_counter()
    if args.json:  # first: every later failure writes its verdict there
        check_out_file(Path(args.json), "--json")
    try:
        for v, name in ((args.rtol, "--rtol"), (args.atol, "--atol")):
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise HarnessError(f"{name} must be a finite number >= 0, got {v}")
        th, ci_run, target = execute(args, baselines=not args.no_baselines)
        verdict = gate.check(
            th,
            ci_run,
            baselines_dir=args.baselines,
            baselines=not args.no_baselines,
            rtol=gate.BASELINE_RTOL if args.rtol is None else args.rtol,
            atol=gate.BASELINE_ATOL if args.atol is None else args.atol,
            llvm_target=target,
        )
    except (HarnessError, OSError) as e:
        if args.json:
            reported = _write_error_verdict(Path(args.json), e)
            if reported is not e:
                raise reported from None
        raise
    if args.overrides:
        verdict.config["overrides"] = list(args.overrides)
    print(verdict.format())
    if args.json:
        verdict.write_json(args.json)
        print(f"wrote {args.json}")
    print(f"check took {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0 if verdict.passed else 1
