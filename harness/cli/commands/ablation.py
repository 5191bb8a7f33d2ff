"""ssct-harness ablation: each correction of each method, measured alone.

    ssct-harness ablation --out reports/ablation
    ssct-harness ablation --scenes atrium,cornell --roughness 0.1 --methods ssct

For sslr, hzct and ssct, runs the corrected default, the published preset (m@paper) and
the default with each knob in turn set back to its published value, on the default
scenes' cached Mitsuba references, and writes ``OUT/ablation.json`` and
``OUT/ablation.md`` (the tables of docs/methods.md; also printed). A cone method also gets
the footprint calibration (``sigma_per_radius`` against the oracle on the glossy cases).
Exit 2 on bad arguments, before anything renders.
"""

from __future__ import annotations

import argparse
import json
import logging

from harness.cli.args import add_backend, add_cache_dir, add_methods, add_out, add_resolution, add_roughness, add_scenes
from harness.cli.parse import parse_names, parse_resolution, parse_roughness_list
from harness.frames.backend import init_backend
from harness.frames.cache import get_references
from harness.io.atomic import check_out_dir, write_set
from harness.scoring.limits import check_resolution
from scenes import SCENES
from ssct import METHODS
from ssct.methods import PAPER

log = logging.getLogger("harness.suites.ablation")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ablation",
        help="each method's corrections one knob at a time, against its "
        "published preset (the tables of docs/methods.md)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_scenes(p, "all")
    add_methods(
        p,
        "sslr,hzct,ssct",
        known="corrected methods to ablate (those with a published preset)",
        plugins=False,
        plugin_timeout=False,
    )
    add_resolution(p, "320x180")
    add_roughness(p, "0,0.1")
    add_cache_dir(p)
    add_out(p, "reports/ablation")
    add_backend(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from harness.suites import ablation  # deferred: start-up time of the CLI

    corrected = [m for m in METHODS if m in PAPER]
    names = parse_names(args.methods, corrected, "method")
    resolution = check_resolution(*parse_resolution(args.resolution))
    roughness = parse_roughness_list(args.roughness, allow_scene=False)
    check_out_dir(args.out)
    init_backend(args.backend)
    scene_names = parse_names(args.scenes, list(SCENES), "scene")
    cases = []
    for s in scene_names:
        for r in roughness:
            frame, refs = get_references(SCENES[s], *resolution, r, cache_dir=args.cache_dir, progress=False)
            cases.append((s, r, frame, refs))
    doc = ablation.ablate(
        cases,
        {n: METHODS[n] for n in names},
        {n: PAPER[n] for n in names},
        progress=lambda msg: log.info("ablation: %s", msg),
    )
    doc["resolution"] = list(resolution)
    md = ablation.markdown(doc)
    write_set(args.out, {"ablation.json": json.dumps(doc, indent=1, default=str), "ablation.md": md + "\n"})
    print(md)
    return 0
