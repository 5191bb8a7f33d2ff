"""ssct-harness compare: run the methods on scenes, score them against Mitsuba references,
and write OUT/index.html (the report) and OUT/results.json.

References are rendered once and cached (references/cache/, or --cache-dir); later runs reuse them.
Every timed point of a case (each method's default, and its sweep and cone-step settings) is
run once to compile its kernels, then timed over --runs interleaved rounds, each running every
point once (median, min and quartiles kept). Nothing is written unless the whole run succeeds:
an existing report is only replaced by a complete new one. Exit status 0 on success, 2 on
bad arguments or a failed run (a method raising, or any NaN, Inf or negative
pixel, which is never scored).
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from harness.cli.args import (
    add_backend,
    add_cache_dir,
    add_case_roughness,
    add_cluster_args,
    add_force_references,
    add_methods,
    add_out,
    add_probe,
    add_resolution,
    add_scene_file,
    add_scenes,
    add_spp,
    add_wide,
    check_spp,
    with_cluster,
)
from harness.cli.parse import check_scene_files, parse_names, parse_probe, parse_resolution, parse_roughness_list
from harness.errors import HarnessError
from harness.frames import cases
from harness.frames.backend import init_backend
from harness.frames.cache import cache_root
from harness.io.atomic import check_dir_path, check_out_dir
from harness.io.labels import SCENE_ROUGHNESS
from harness.scoring import compare
from harness.scoring.limits import MAX_RUNS, check_count
from harness.scoring.metrics import MIN_SIDE
from harness.scoring.plugins import PluginError, resolve_methods
from harness.scoring.timing import DEFAULT_RUNS

log = logging.getLogger("harness.scoring.compare")

DEFAULT_SCENES = "cylinder,window,atrium,cornell,materials,courtyard"


def add_common(p: argparse.ArgumentParser, *, scenes: str, resolution: str, roughness: str, out: str) -> None:
    """The arguments `compare` and `report` share."""
    add_scenes(p, scenes, files_verb="scores")
    add_scene_file(p, "compare")
    add_probe(p)
    add_methods(
        p,
        "all",
        default_help="all eight built-ins, each method as corrected (sslr) and as published "
        "(sslr@paper), and the installed plugins; 'none' with --external",
    )
    p.add_argument(
        "--external",
        action="append",
        default=[],
        metavar="NAME=DIR",
        help="also score the results another program wrote for each case: DIR/<scene>_r<roughness>/"
        "radiance.exr (+ optional coverage.exr, timings.json), see `ssct-harness export` "
        "(repeatable; with --methods none, only these)",
    )
    add_resolution(p, resolution)
    add_case_roughness(p, roughness)
    add_spp(p)
    p.add_argument(
        "--runs",
        type=int,
        default=DEFAULT_RUNS,
        help="timed rounds per case after one compile run of every point; each round runs every setting "
        f"of every method once, interleaved; median, min and quartiles are kept (1 to {MAX_RUNS}; "
        f"default: {DEFAULT_RUNS})",
    )
    p.add_argument("--no-sweep", action="store_true", help="only the default settings (no error-against-time sweep)")
    add_force_references(p)
    add_cache_dir(p)
    add_out(p, out)
    add_backend(p)
    add_wide(p)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "compare",
        help="score methods against Mitsuba references; write an HTML report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_common(p, scenes=DEFAULT_SCENES, resolution="320x180", roughness="0.1", out="reports/compare")
    add_cluster_args(p)
    p.set_defaults(func=with_cluster(run))


def scene_selection(args, verb: str) -> tuple[str | None, list[str]]:
    """``--scenes`` (None for 'none') and the checked ``--scene-file`` list; at least one of them."""
    wanted = None if args.scenes.strip() == "none" else args.scenes
    files = []
    for f in args.scene_file:
        if not Path(f).is_file():
            raise HarnessError(f"--scene-file {f!r} does not exist")
        files.append(f)
    check_scene_files(files)
    if wanted is None and not files:
        raise HarnessError(f"nothing to {verb}: --scenes none and no --scene-file")
    return wanted, files


def plan(args):
    """Validate every argument, then select the backend (the scene registry builds Mitsuba
    objects, so it needs the variant); returns (scene names, files, resolution, roughness, methods).
    Nothing is rendered or written here."""
    methods = resolve_methods(args.methods, allow_none=bool(args.external))
    from harness.io.exchange import parse_external  # deferred: start-up time of the CLI

    externals = parse_external(args.external, methods)
    if not methods and not externals:
        raise HarnessError("nothing to score: --methods none and no --external")
    wanted, files = scene_selection(args, "compare")
    resolution = parse_resolution(args.resolution)
    roughness = parse_roughness_list(args.roughness or args.roughness_default)
    parse_probe(getattr(args, "probe", None))
    check_count(args.runs, "--runs", MAX_RUNS)
    if args.spp is not None:
        check_spp(args.spp)
    check_out_dir(Path(args.out), "--out")  # a folder, writable, before anything renders
    check_dir_path(cache_root(args.cache_dir), "--cache-dir")
    init_backend(args.backend)
    scene_names = [] if wanted is None else parse_names(wanted, known_scenes(), "scene")
    return scene_names, files, resolution, roughness, methods, externals


def case_specs(args, scene_names, files, resolution, roughness) -> list:
    """The CaseSpecs of a run (``harness.frames.cases.mitsuba_cases``): every scene and file at every roughness of
    ``--roughness``; with it left out, a built-in scene with its own materials (``default_roughness``
    None: ``materials``) at 'scene' only and the others at the command's default list."""
    kw = {
        "spp": args.spp,
        "force": args.force_references,
        "cache_dir": args.cache_dir,
        "progress": None,
        "probe": parse_probe(getattr(args, "probe", None)),
    }
    if args.roughness is not None:
        return cases.mitsuba_cases(scene_names, resolution, roughness, scene_files=files, **kw)
    import scenes  # deferred: a scene registry that does not import is known_scenes' error, not this module's

    specs = []
    for n in scene_names:
        own = scenes.get_scene(n).default_roughness is None
        specs += cases.mitsuba_cases([n], resolution, [SCENE_ROUGHNESS] if own else roughness, **kw)
    return specs + cases.mitsuba_cases([], resolution, roughness, scene_files=files, **kw)


def known_scenes() -> list[str]:
    """The built-in scene names (scenes.SCENES); HarnessError when the registry does not import."""
    try:
        import scenes  # deferred: a scene registry that does not import is the HarnessError below

        return list(scenes.SCENES)
    except Exception as e:  # a registry that does not import is a broken install, said plainly
        raise HarnessError(f"cannot load the scene registry (scenes.SCENES): {type(e).__name__}: {e}") from None


def execute(args, *, title: str | None = None, hub: bool | None = None):
    """Plan, run and write; returns (Comparison, path of index.html, seconds)."""
    from harness import report  # deferred: start-up time of the CLI

    t0 = time.perf_counter()
    scene_names, files, resolution, roughness, methods, externals = plan(args)
    specs = case_specs(args, scene_names, files, resolution, roughness)
    # every external result is read and checked before anything renders (a bad one: exit 2, nothing written)
    from harness.io.exchange import load_external  # deferred: start-up time of the CLI

    for name, folder in externals:
        methods[name] = load_external(name, folder, [(s.scene, s.roughness) for s in specs], resolution)
    # after the scene files have loaded (their errors come first), before anything renders
    if min(resolution) < MIN_SIDE:
        raise HarnessError(
            f"resolution {resolution[0]}x{resolution[1]} is too small to score: SSIM's window needs "
            f"at least {MIN_SIDE} pixels a side"
        )
    log.info(
        "%s: %d case(s) x %d method(s) at %dx%d%s",
        args.command,
        len(specs),
        len(methods),
        *resolution,
        "" if args.no_sweep else ", with sweeps",
    )
    extra = {
        "command": args.command,
        "resolution": list(resolution),
        "roughness": list(dict.fromkeys(s.roughness for s in specs)) or roughness,  # as the cases have it
        "scenes": scene_names + [str(f) for f in files],
        "spp": args.spp,
        "external": {name: str(folder) for name, folder in externals},
    }
    result = compare.compare(
        specs, methods, sweep=not args.no_sweep, runs=args.runs, backend=args.backend, progress=None, extra_config=extra
    )
    path = report.write_compare_report(result, args.out, title=title, hub=hub)
    return result, path, time.perf_counter() - t0


def run(args) -> int:
    from harness.report import format_summary  # deferred: start-up time of the CLI

    result, path, secs = execute(args)
    print(format_summary(result, wide=args.wide))
    print(f"\nwrote in {secs:.1f} s: {path}\n  and {Path(path).with_name('results.json')}")
    raise_failed(result.data, path)
    return 0


def raise_failed(data: dict, path) -> None:
    """PluginError for the first plugin method that failed (its results left out of the report at ``path``)."""
    failed = data.get("failed")
    if failed:
        others = ", ".join(data["config"]["methods"])
        raise PluginError(f"{failed[0]['error']}; the other methods' results ({others}) were written to {path}")
