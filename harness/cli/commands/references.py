"""``ssct-harness references``: render (or reuse) the Mitsuba Frame + references of scenes.

    ssct-harness references --scenes cylinder,window --resolution 320x180 --spp 512
    ssct-harness references --scenes all --roughness 0.05,0.1,0.3
    ssct-harness references --scene-file my.xml --roughness 0.2 --force
    ssct-harness references --scenes all --workers 2                  # a Dask LocalCluster
    ssct-harness references --scenes all --scheduler tcp://host:8786  # an existing Dask cluster

Prints, per scene and roughness, where the entry is, the render time per image
and the reference noise (two seeds against each other on the reflective pixels).
"""

from __future__ import annotations

import argparse
import time

from harness.cli.args import (
    add_backend,
    add_cache_dir,
    add_cluster_args,
    add_resolution,
    add_roughness,
    add_scene_file,
    add_scenes,
    add_spp,
    check_spp,
    with_cluster,
)
from harness.cli.parse import check_scene_files, parse_names, parse_resolution, parse_roughness_list
from harness.errors import HarnessError
from harness.frames import cluster
from harness.frames.backend import init_backend
from harness.frames.cache import DEFAULT_SPP, cache_root, get_references, get_references_many
from harness.io.atomic import check_dir_path
from harness.io.labels import roughness_alpha, roughness_label
from scenes import SCENES, get_scene


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "references",
        help="render or reuse the Mitsuba G-buffers and references of scenes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_scenes(
        p, None, known=f"built-in scenes ({', '.join(SCENES)})", default_help="all, or none when --scene-file is given"
    )
    add_scene_file(p, "render")
    add_resolution(p, "320x180")
    add_roughness(p, None, default_help="'scene': each scene's own; 0.1 for the built-in ones but materials")
    add_spp(p)
    p.add_argument("--seed", type=int, default=0, help="base seed (the noise render uses seed + 1)")
    p.add_argument("--force", action="store_true", help="render again even when a cache entry exists")
    add_cache_dir(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend(p)
    add_cluster_args(p)
    p.set_defaults(func=with_cluster(run))


def _fmt_seconds(d: dict) -> str:
    keys = ("gbuffer", "color", "specular_albedo", "reflection", "reflection_seed2", "oracle", "visible_weight", "full")
    return ", ".join(f"{k} {d[k]:.1f}s" for k in keys if k in d)


def run(args) -> int:
    from harness.frames.scene_file import load_scene_file  # deferred: start-up time of the CLI

    width, height = parse_resolution(args.resolution)
    roughs = (
        [roughness_alpha(r) for r in parse_roughness_list(args.roughness)] if args.roughness is not None else [None]
    )
    spp = check_spp(DEFAULT_SPP if args.spp is None else args.spp)
    if not 0 <= args.seed < 2**31:
        raise HarnessError(
            f"--seed must be >= 0, got {args.seed}" if args.seed < 0 else f"--seed must be below 2^31, got {args.seed}"
        )
    check_scene_files(args.scene_file)
    check_dir_path(cache_root(args.cache_dir), "--cache-dir")
    if args.scenes is None:
        names = [] if args.scene_file else list(SCENES)
    else:
        names = parse_names(args.scenes, list(SCENES), "scene")
    variant = init_backend(args.backend)
    # every scene (files included) is checked before anything is rendered or written
    jobs = [(get_scene(n), r) for n in names for r in roughs]
    for path in args.scene_file:
        for r in roughs:
            jobs.append((load_scene_file(path, r), None))  # parsed, loaded and checked now
    if not jobs:
        raise HarnessError("no scenes: give --scenes and/or --scene-file")
    print(f"references: {len(jobs)} render set(s) at {width}x{height}, {spp} spp, seed {args.seed}, {variant}")
    t_all = time.perf_counter()
    warned = set()
    kw = dict(spp=spp, seed=args.seed, force=args.force, cache_dir=args.cache_dir, progress=not args.no_progress)
    batch = None
    if cluster.configured():  # every task of every entry at once, under one progress bar
        batch = iter(get_references_many([(s, width, height, r) for s, r in jobs], **kw))
    for s, r in jobs:
        for w in getattr(s, "warnings", []):
            if (s.name, w) not in warned:
                warned.add((s.name, w))
                print(f"  warning ({s.name}): {w}")
        t0 = time.perf_counter()
        frame, refs = next(batch) if batch is not None else get_references(s, width, height, r, **kw)
        m = refs.meta
        n = m["noise"]
        rl = roughness_label(m["roughness"])
        took = m["render_seconds"].get("total", 0.0) if batch is not None else time.perf_counter() - t0
        state = "cached" if m.get("cache_hit") else f"rendered in {took:.1f}s"
        if not m.get("cache_hit") and m.get("distributed"):
            d = m["distributed"]
            state += f" on {d['workers']} Dask worker(s), {d['tiles']} tiles per lobe render"
        print(f"{s.name} r={rl}: {state} -> {m['cache_path']}")
        if not m.get("cache_hit"):
            summed = " (summed over each render's tasks)" if m.get("distributed") else ""
            print(f"  times{summed}: {_fmt_seconds(m['render_seconds'])}")
        print(
            f"  noise (seed {m['seed']} vs {m['seed2']}, {n['reflective_pixels']} reflective px): "
            f"relMSE {n['relmse']:.2e} (one render ~{n['relmse_single']:.2e}), "
            f"mean |diff| {n['mean_abs_diff']:.2e} = {100 * n['rel_mean_abs_diff']:.2f}% of the mean "
            f"reflection {n['mean_reflection']:.3g}; oracle/reference {m['stats']['oracle_over_reflection']:.2f}"
        )
    print(f"done in {time.perf_counter() - t_all:.1f}s")
    return 0
