"""ssct-harness export: the G-buffers of the cases, for a method that runs outside the harness.

Writes one folder per case, OUT/<scene>_r<roughness>/, holding color.exr, depth.exr (view-space
z, inf on sky), normal.exr (view space), roughness.exr, specular_albedo.exr, reflective.exr,
camera.json (size, fov, near, far, world-to-view, the OpenGL and Direct3D projections, the
pixel-centre rule) and README.txt (the conventions in words). The frames are those `compare`
scores: the same cached Mitsuba entries (rendered when missing), so results written back for
these frames are scored with `compare --external NAME=DIR` at the same scenes, resolution,
roughness and spp. OUT is written as one set (other files in it are kept); a failed run leaves
it as it was. Exit status 0, 2 on bad arguments or a failed run.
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
    add_force_references,
    add_out,
    add_resolution,
    add_scene_file,
    add_scenes,
    add_spp,
    check_spp,
)
from harness.cli.commands.compare import DEFAULT_SCENES, case_specs, known_scenes, scene_selection
from harness.cli.parse import parse_names, parse_resolution, parse_roughness_list
from harness.errors import HarnessError
from harness.frames.backend import init_backend
from harness.frames.cache import cache_root
from harness.io.atomic import check_dir_path, check_out_dir, write_set
from harness.io.labels import roughness_label

log = logging.getLogger("harness.export")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="write the G-buffers (EXR) and camera of each case, for an external method",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_scenes(p, DEFAULT_SCENES, files_verb="exports")
    add_scene_file(p, "export")
    add_resolution(p, "320x180")
    add_case_roughness(p, "0.1")
    add_spp(p)
    add_force_references(p)
    add_cache_dir(p)
    add_out(p, what="output folder, one subfolder per case")
    add_backend(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from harness.io.exchange import export_files  # deferred: start-up time of the CLI

    t0 = time.perf_counter()
    wanted, files = scene_selection(args, "export")
    resolution = parse_resolution(args.resolution)
    roughness = parse_roughness_list(args.roughness or args.roughness_default)
    if args.spp is not None:
        check_spp(args.spp)
    out = Path(args.out)
    check_out_dir(out, "--out")
    check_dir_path(cache_root(args.cache_dir), "--cache-dir")
    init_backend(args.backend)
    scene_names = [] if wanted is None else parse_names(wanted, known_scenes(), "scene")
    specs = case_specs(args, scene_names, files, resolution, roughness)
    written: dict[str, bytes] = {}
    for spec in specs:
        frame, _ = spec.load()
        case = export_files(frame, scene=spec.scene, roughness=spec.roughness)
        clash = set(case) & set(written)
        if clash:
            raise HarnessError(
                f"two cases export to the same folder {sorted(clash)[0].split('/')[0]!r}: "
                f"give the scene files different names"
            )
        written.update(case)
        log.info("export: %s (roughness %s)", spec.scene, roughness_label(spec.roughness))
    write_set(out, written)
    cases = sorted({k.split("/")[0] for k in written})
    for c in cases:
        print(out / c)
    print(
        f"exported {len(cases)} case(s) at {resolution[0]}x{resolution[1]} to {out} in {time.perf_counter() - t0:.1f} s"
    )
    return 0
