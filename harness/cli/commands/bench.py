"""ssct-harness bench: the paper's Table 1 on this machine.

Times each method (its defaults) on the scene's Frame at every resolution and
roughness: the effect alone (the Frame is an input), warm (the compiling first
run is reported apart), the median of --repeats runs with min and max, per pass
and in total, the methods interleaved. In the same run Mitsuba casts the same
reflection rays against the real scene (the peer). Writes OUT/bench.json and
OUT/bench.html (our table beside the paper's, ratios, scaling with resolution,
Hi-Z iterations against linear-march steps, the peer).

--scene takes a built-in scene (rendered with Mitsuba: pixel-centre G-buffer and a
low-spp colour buffer) or synthetic:floor_and_wall / synthetic:looking_down (analytic).
On a GPU: --backend cuda (Mitsuba cuda_ad_rgb and the CUDA kernels of ssct).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from harness.cli.args import add_backend, add_methods, add_out, add_roughness
from harness.cli.parse import parse_ray_counts, parse_resolutions, parse_roughness_list
from harness.io.atomic import check_out_dir
from harness.scoring.limits import MAX_REPEATS, check_count
from harness.scoring.plugins import resolve_methods
from harness.suites import bench
from harness.suites.bench import DEFAULT_METHODS, synthetic_scene
from scenes import get_scene

log = logging.getLogger("harness.suites.bench")

DEFAULT_RESOLUTIONS = "640x480,800x600,960x540,1280x768,1920x1080"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="time the methods per resolution and roughness (the paper's Table 1) -> OUT/bench.json, OUT/bench.html",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_out(p, "reports/bench")
    p.add_argument("--scene", default="atrium", help="built-in scene or synthetic:<name> (default: atrium)")
    p.add_argument(
        "--resolutions", default=DEFAULT_RESOLUTIONS, help=f"comma-separated WxH list (default: {DEFAULT_RESOLUTIONS})"
    )
    add_roughness(p, "0,0.1")
    add_methods(
        p,
        ",".join(DEFAULT_METHODS),
        default_help=f"{','.join(DEFAULT_METHODS)}: the corrected defaults and the published presets",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=10,
        help=f"timed rounds (every cell, every method once per round) after the compiling first runs, "
        f"at most {MAX_REPEATS} (default: 10)",
    )
    p.add_argument(
        "--rays-per-pixel",
        default="",
        help="comma-separated SSSR ray counts, e.g. 1,2,4,8,16: each adds a column sssr/<N>rpp "
        "(SSSR's defaults with that many rays per glossy pixel; default: none)",
    )
    p.add_argument("--no-peer", action="store_true", help="leave out the Mitsuba ray-cast peer")
    add_backend(p)
    p.set_defaults(func=run)


def _check_scene(name: str) -> None:
    if name.startswith("synthetic:"):
        synthetic_scene(name.split(":", 1)[1], 2, 2, 0.0)  # raises HarnessError on an unknown name
        return
    get_scene(name)


def run(args) -> int:
    # everything is checked before anything runs or is written
    resolutions = parse_resolutions(args.resolutions)
    roughness = parse_roughness_list(args.roughness, allow_scene=False)
    methods = list(resolve_methods(args.methods))
    check_count(args.repeats, "--repeats", MAX_REPEATS)
    _check_scene(args.scene)
    counts = parse_ray_counts(args.rays_per_pixel)
    out = Path(args.out)
    check_out_dir(out, "--out")
    cfg = bench.BenchConfig(
        scene=args.scene,
        resolutions=resolutions,
        roughness=roughness,
        methods=methods,
        repeats=args.repeats,
        backend=args.backend,
        peer=not args.no_peer,
        rays_per_pixel=counts,
    )
    doc = bench.run_bench(cfg, progress=lambda s: log.info("bench: %s", s))
    from harness.report.bench import write_bench_report  # deferred: start-up time of the CLI

    jp, hp = write_bench_report(doc, out)
    print(format_table(doc))
    print(f"\nbench: {doc['total_s']:.0f} s -> {jp}, {hp}")
    return 0


def format_table(doc: dict) -> str:
    """The Table 1 rows as text: ours (median ms) beside the paper's, and the ratios."""
    rows = doc["rows"]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    head = ["resolution", "alpha"] + [f"{m} ms (paper)" for m in methods] + ["ssct/hzct (paper)", "sslr/hzct (paper)"]
    if doc.get("peer"):
        head.append("mitsuba rays ms")
    lines = [head]
    for q in doc["ratios"]:
        res, a = q["resolution"], q["roughness"]
        by = {r["method"]: r for r in rows if r["resolution"] == res and r["roughness"] == a}
        line = [f"{res[0]}x{res[1]}", f"{a:g}"]
        for m in methods:
            r = by.get(m)
            line.append("-" if r is None else f"{r['median_ms']:.2f} ({_f(r.get('paper_ms'))})")
        line.append(f"{_f(q['ssct_over_hzct'])} ({_f(q['paper_ssct_over_hzct'])})")
        line.append(f"{_f(q['sslr_over_hzct'])} ({_f(q['paper_sslr_over_hzct'])})")
        if doc.get("peer"):
            p = next((p for p in doc["peer"] if p["resolution"] == res and p.get("roughness") == a), None)
            line.append("-" if p is None else f"{p['mitsuba_reflection_rays_ms']:.2f}")
        lines.append(line)
    widths = [max(len(l[i]) for l in lines) for i in range(len(head))]
    out = ["  ".join(v.rjust(w) for v, w in zip(l, widths)) for l in lines]
    out.append("")
    for f in doc.get("scaling", []):
        out.append(
            f"{f['method']} alpha {f['roughness']:g}: slope {_f(f['slope'])}, per pixel "
            f"{f['largest'][0]}x{f['largest'][1]} / {f['smallest'][0]}x{f['smallest'][1]} = "
            f"{_f(f['per_pixel_largest_over_smallest'])}"
        )
    largest = max((tuple(r["resolution"]) for r in rows), key=lambda wh: wh[0] * wh[1], default=None)
    for a in dict.fromkeys(r["roughness"] for r in rows):
        sel = [r for r in rows if tuple(r["resolution"]) == largest and r["roughness"] == a]
        if sel:
            out.append(
                f"time per ray at {largest[0]}x{largest[1]} alpha {a:g}: "
                + ", ".join(f"{r['method']} {_f(r.get('ns_per_ray'))} ns ({r['rays']} rays)" for r in sel)
            )
    for t in doc.get("targets", []):
        met = {True: "met", False: "NOT met", None: "not measured"}[t["met"]]
        # three decimals: a ratio just over its limit must not print as the limit itself
        measured = "-" if t["measured"] is None else f"{float(t['measured']):.3f}"
        per_round = t.get("round_median")
        rounds = "" if per_round is None else f", per round {float(per_round):.3f}"
        out.append(f"target: {t['name']}: {measured} (limit {t['limit']}{rounds}) {met}")
    return "\n".join(out)


def _f(v) -> str:
    return "-" if v is None else f"{float(v):.2f}"
