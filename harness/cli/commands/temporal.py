"""ssct-harness temporal: temporal stability along a short camera path.

Renders (or reuses from references/cache) a reference for every frame of an orbit of a
built-in scene's camera about the vertical axis through the point its centre pixel sees
(frame 0 is the scene's own camera), runs the methods on every frame, and scores, per
transition t-1 -> t, mean |dI - dR| on the display transform (dI: the method's change, dR: the
reference's change; 0 = changes exactly like the reference), plus the per-frame relMSE, LDR-FLIP
and coverage. The oracle and the second-seed reference (the noise floor) are scored the same way.
--synthetic uses the analytic floor-and-wall scene (no Mitsuba) with the camera sliding sideways.

--accumulate also scores every method after temporal accumulation (harness/suites/accumulate.py: each
pixel's surface point reprojected into the previous frame's camera, the history read there unless
the point is off screen or disoccluded, clamped to the current 3x3 neighbourhood and blended with
weight --blend). A method with a seed knob (sssr) is then also run with seed = base + frame index,
and scored before accumulation ("seed per frame") and after ("+ accumulation").

Writes OUT/temporal.json, OUT/temporal.svg and OUT/temporal.html. Exit status 0, or 2 on bad
arguments or a failed run (then nothing is written).
"""

from __future__ import annotations

import argparse
import logging
import re
import time
from pathlib import Path

import scenes
from harness.cli.args import (
    add_backend,
    add_cache_dir,
    add_cluster_args,
    add_force_references,
    add_methods,
    add_out,
    add_resolution,
    add_roughness,
    add_spp,
    check_spp,
    with_cluster,
)
from harness.cli.parse import parse_resolution, parse_roughness_list
from harness.errors import HarnessError
from harness.frames.backend import init_backend, init_kernels_only
from harness.frames.cache import cache_root
from harness.io.atomic import check_dir_path, check_out_dir
from harness.io.labels import SCENE_ROUGHNESS, roughness_alpha, roughness_label
from harness.scoring.plugins import resolve_methods
from harness.suites import temporal
from harness.suites.accumulate import CLAMP_MODES, MOTIONS, AccumulateSettings

log = logging.getLogger("harness.suites.temporal")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "temporal",
        help="temporal stability along a camera path (per-frame references)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scene", default="cylinder", help="built-in scene (default: cylinder)")
    p.add_argument(
        "--synthetic",
        action="store_true",
        help="use the analytic floor-and-wall scene and an exact mirror reference (no Mitsuba)",
    )
    add_resolution(p, "160x90")
    add_roughness(
        p,
        None,
        one=True,
        default_help="0.1 ('scene' for materials); 0 with --synthetic, whose reference is a perfect mirror "
        "(no 'scene' there)",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=temporal.DEFAULT_FRAMES,
        help=f"frames on the path (default: {temporal.DEFAULT_FRAMES})",
    )
    p.add_argument(
        "--step",
        type=float,
        default=None,
        help=f"orbit degrees per frame (default: {temporal.DEFAULT_STEP_DEG}); with --synthetic, "
        "sideways units per frame (default: 0.1); 0 = a static camera",
    )
    add_spp(p, 256)
    add_methods(p, "all")
    add_cache_dir(p)
    add_force_references(p)
    _add_accumulate_args(p)
    add_out(p, "reports/temporal")
    add_backend(p)
    add_cluster_args(p)
    p.set_defaults(func=with_cluster(run))


def _add_accumulate_args(p) -> None:
    """``--accumulate`` and its knobs (harness.suites.accumulate.AccumulateSettings)."""
    d = AccumulateSettings()
    p.add_argument(
        "--accumulate",
        action="store_true",
        help="also score every method with temporal accumulation (reprojected, clamped history)",
    )
    p.add_argument(
        "--blend",
        type=float,
        default=d.blend,
        help=f"accumulation: weight of the current frame, (0, 1] (default: {d.blend})",
    )
    p.add_argument(
        "--depth-tolerance",
        type=float,
        default=d.depth_tolerance,
        help=f"accumulation: disocclusion tolerance, a fraction of the depth (default: {d.depth_tolerance})",
    )
    p.add_argument(
        "--normal-cos",
        type=float,
        default=d.normal_cos,
        help=f"accumulation: history taps need normals within this cosine, [-1, 1] (default: {d.normal_cos})",
    )
    p.add_argument(
        "--motion",
        choices=MOTIONS,
        default=d.motion,
        help="accumulation: read the history where the surface point moved ('surface', default) or where the "
        "reflection's mirror image moved ('reflection', from the method's hit_px)",
    )
    p.add_argument(
        "--clamp",
        choices=CLAMP_MODES,
        default=d.clamp,
        help=f"accumulation: history clamp to the current 3x3 neighbourhood (default: {d.clamp})",
    )
    p.add_argument(
        "--clamp-k",
        type=float,
        default=d.clamp_k,
        help=f"accumulation, --clamp variance: mean +- k sigma (default: {d.clamp_k})",
    )


def _checked_args(args):
    """Every argument checked before anything renders: (methods, (W, H), roughness, the
    accumulation settings or None, the --out path)."""
    methods = resolve_methods(args.methods)
    W, H = parse_resolution(args.resolution)
    if args.roughness is None:
        roughness = 0.0 if args.synthetic else 0.1
    else:
        rs = parse_roughness_list(args.roughness, allow_scene=not args.synthetic)
        if len(rs) != 1:
            raise HarnessError(f"--roughness takes one GGX alpha or 'scene', got {args.roughness!r}")
        roughness = rs[0]  # a float, or "scene": the scene's own materials
    if args.frames < 2 or args.frames > 64:
        raise HarnessError(f"--frames must be in [2, 64], got {args.frames}")
    check_spp(args.spp)
    if args.step is not None and not abs(args.step) < 90:
        raise HarnessError(f"--step must be a finite number below 90, got {args.step}")
    acc = None
    if args.accumulate:
        try:
            acc = AccumulateSettings(
                blend=args.blend,
                depth_tolerance=args.depth_tolerance,
                normal_cos=args.normal_cos,
                motion=args.motion,
                clamp=args.clamp,
                clamp_k=args.clamp_k,
            )
        except ValueError as e:
            knob = re.search(r"AccumulateSettings\.(\w+)", str(e))
            flag = f"--{knob.group(1).replace('_', '-')}: " if knob else ""
            raise HarnessError(f"{flag}{e}") from None
    if min(W, H) < 8:
        raise HarnessError(f"resolution {W}x{H} is too small for a temporal run (LDR-FLIP and SSIM need >= 8 px)")
    out = Path(args.out)
    check_out_dir(out, "--out")
    if not args.synthetic:
        check_dir_path(cache_root(args.cache_dir), "--cache-dir")
        if args.scene not in scenes.SCENES:
            raise HarnessError(f"unknown scene {args.scene!r}; known: {', '.join(scenes.SCENES)}")
        if args.roughness is None and scenes.SCENES[args.scene].default_roughness is None:
            roughness = SCENE_ROUGHNESS  # materials: its own materials by default
    return methods, (W, H), roughness, acc, out


def _path(args, size, roughness, step_note):
    """The camera path's frames with their references: analytic (--synthetic) or Mitsuba-rendered."""
    W, H = size
    if args.synthetic:
        init_kernels_only(args.backend)
        frames, path = temporal.synthetic_path(
            W, H, frames=args.frames, roughness=roughness, step=0.1 if args.step is None else args.step
        )
    else:
        init_backend(args.backend)
        log.info(
            "temporal: %s, %d frames at %dx%d, roughness %s, reference spp %d (cached in %s)",
            args.scene,
            args.frames,
            W,
            H,
            roughness_label(roughness),
            args.spp,
            cache_root(args.cache_dir),
        )
        frames, path = temporal.mitsuba_path(
            args.scene,
            W,
            H,
            roughness_alpha(roughness),
            frames=args.frames,
            step_deg=temporal.DEFAULT_STEP_DEG if args.step is None else args.step,
            spp=args.spp,
            cache_dir=args.cache_dir,
            force=args.force_references,
            progress=step_note,
        )
    return frames, path


def _print_summary(series) -> None:
    """One line per method (and accumulated variant): temporal error, change ratio, per-frame errors."""
    rows = [(name, s) for name, s, _ in series]
    w = max(16, *(len(name) for name, _ in rows))
    print(
        f"{'method':{w}s} {'temporal err':>12s} {'(max)':>8s} {'|dI|/|dR|':>9s} {'relMSE':>9s} {'± std':>8s} "
        f"{'HDR-FLIP':>9s} {'LDR-FLIP':>9s} {'± std':>8s}"
    )
    for name, s in rows:
        sm = s["summary"]
        f = lambda v, d=4: "-" if v is None else f"{v:.{d}g}"
        print(
            f"{name:{w}s} {f(sm['temporal_error']['mean']):>12s} {f(sm['temporal_error']['max']):>8s} "
            f"{f(sm['change_ratio'], 3):>9s} {f(sm['relmse']['mean']):>9s} {f(sm['relmse']['std'], 2):>8s} "
            f"{f(sm['flip_hdr']['mean']):>9s} {f(sm['flip_ldr']['mean']):>9s} {f(sm['flip_ldr']['std'], 2):>8s}"
        )


def run(args) -> int:
    methods, (W, H), roughness, acc, out = _checked_args(args)
    t0 = time.perf_counter()
    step_note = lambda s: log.debug("temporal: %s", s)
    frames, path = _path(args, (W, H), roughness, step_note)
    t_refs = time.perf_counter() - t0
    images = {}
    doc = temporal.evaluate(
        frames,
        methods,
        path=path,
        progress=step_note,
        images=images,
        accumulate=acc,
        extra_config={
            "roughness": roughness,
            "spp": None if args.synthetic else args.spp,
            "backend": args.backend,
            "references_s": t_refs,
        },
    )
    from harness.report.temporal import write_temporal_report  # deferred: start-up time of the CLI

    jp, hp = write_temporal_report(doc, out, images)
    _print_summary(temporal.series_rows(doc))
    print(f"\nwrote {jp}, {hp} in {time.perf_counter() - t0:.1f} s")
    return 0
