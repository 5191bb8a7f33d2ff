"""Reference cost on this machine: N Dask workers against each other, and per-pixel costs.

    DRJIT_LIBLLVM_PATH=$(bash scripts/find_llvm.sh) .venv/bin/python scripts/scale_bench.py workers \
        --scene cylinder --resolution 320x180 --workers 1,2
    DRJIT_LIBLLVM_PATH=$(bash scripts/find_llvm.sh) .venv/bin/python scripts/scale_bench.py pixels \
        --scenes cylinder,window,atrium,cornell --resolutions 160x90,320x180 --target 1920x1080

``workers``: one run per worker count, each into a fresh temporary cache (wall time of the whole
call, cluster start included), then the ratio of each to the first; the entries are checked to be
byte-identical. ``pixels``: single-process renders at each resolution, a fit cost = a + b * pixels
per scene (a: scene load and kernel compilation, b: seconds per pixel) and its extrapolation to
``--target``. Prints JSON lines; nothing is cached outside the temporary folders.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _res(t):
    w, h = t.lower().split("x")
    return int(w), int(h)


def workers(args) -> None:
    from harness.frames import cache as R
    from harness.frames import distributed
    from harness.frames.backend import init_backend
    from scenes import get_scene

    init_backend("cpu")
    sc = get_scene(args.scene)
    W, H = _res(args.resolution)
    runs, entries = [], []
    for n in [int(x) for x in args.workers.split(",")]:
        root = Path(tempfile.mkdtemp(prefix=f"scale-w{n}-"))
        t0 = time.perf_counter()
        if n > 0:
            distributed.configure(workers=n)
        try:
            _, refs = R.get_references(sc, W, H, None, spp=args.spp, cache_dir=root, progress=False)
        finally:
            distributed.shutdown()
        wall = time.perf_counter() - t0
        e = Path(refs.meta["cache_path"])
        entries.append({k: (e / k).read_bytes() for k in R.ENTRY_FILES})
        runs.append(
            {
                "workers": n or "in-process",
                "wall_s": round(wall, 2),
                "entry_total_s": refs.meta["render_seconds"].get("total"),
            }
        )
        print(json.dumps(runs[-1]), flush=True)
        shutil.rmtree(root, ignore_errors=True)
    same = all(x == entries[0] for x in entries[1:])
    print(
        json.dumps(
            {
                "scene": args.scene,
                "resolution": args.resolution,
                "spp": args.spp,
                "ratios_to_first": [round(r["wall_s"] / runs[0]["wall_s"], 3) for r in runs],
                "identical_entries": same,
            }
        ),
        flush=True,
    )


def pixels(args) -> None:
    import numpy as np

    from harness.frames import cache as R
    from harness.frames.backend import init_backend
    from scenes import get_scene

    init_backend("cpu")
    TW, TH = _res(args.target)
    for name in args.scenes.split(","):
        sc = get_scene(name)
        pts = []
        for r in args.resolutions.split(","):
            W, H = _res(r)
            root = Path(tempfile.mkdtemp(prefix="scale-px-"))
            t0 = time.perf_counter()
            _, refs = R.get_references(sc, W, H, None, spp=args.spp, cache_dir=root, progress=False)
            wall = time.perf_counter() - t0
            shutil.rmtree(root, ignore_errors=True)
            pts.append((W * H, wall, refs.meta["render_seconds"]))
            print(
                json.dumps(
                    {"scene": name, "resolution": r, "wall_s": round(wall, 2), "stages": refs.meta["render_seconds"]}
                ),
                flush=True,
            )
        P = np.array([p[0] for p in pts], dtype=float)
        T = np.array([p[1] for p in pts])
        b, a = np.polyfit(P, T, 1) if len(pts) > 1 else (T[0] / P[0], 0.0)
        print(
            json.dumps(
                {
                    "scene": name,
                    "fixed_s": round(float(a), 2),
                    "us_per_pixel": round(float(b) * 1e6, 3),
                    "target": args.target,
                    "extrapolated_s": round(float(a + b * TW * TH), 1),
                    "per_pixel_only_s": round(float(T[-1] / P[-1] * TW * TH), 1),
                }
            ),
            flush=True,
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("workers")
    w.add_argument("--scene", default="cylinder")
    w.add_argument("--resolution", default="320x180")
    w.add_argument("--spp", type=int, default=512)
    w.add_argument("--workers", default="1,2", help="comma list; 0 = in this process, no Dask")
    w.set_defaults(func=workers)
    x = sub.add_parser("pixels")
    x.add_argument("--scenes", default="cylinder,window,atrium,cornell")
    x.add_argument("--resolutions", default="160x90,320x180")
    x.add_argument("--target", default="1920x1080")
    x.add_argument("--spp", type=int, default=512)
    x.set_defaults(func=pixels)
    a = p.parse_args()
    a.func(a)


if __name__ == "__main__":
    main()
