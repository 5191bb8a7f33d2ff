"""SSSR's noise with and without temporal accumulation on a static camera (docs/methods.md, SSSR,
"Temporal accumulation"): relMSE of single frames and of the accumulated last frame against the
mean of 16 other seeds, on a built-in scene's cached reference frame.

    PYTHONPATH=. DRJIT_LIBLLVM_PATH=$(bash scripts/find_llvm.sh) .venv/bin/python \
        scripts/sssr_accumulate_variance.py --scene cylinder --resolution 160x90 --frames 8

Frames k = 0..N-1 run with seed k (the CLI's seed = base + frame index, base 0); the mean uses
seeds 1000..1015. Prints one line per clamp mode.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="cylinder")
    ap.add_argument("--resolution", default="160x90")
    ap.add_argument("--roughness", type=float, default=0.1)
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--blend", type=float, default=0.1)
    args = ap.parse_args()
    from harness.frames.backend import init_backend

    init_backend("cpu")
    import scenes
    from harness.frames import cache as R
    from harness.scoring import metrics
    from harness.suites import accumulate as A
    from ssct import METHODS

    W, H = (int(v) for v in args.resolution.split("x"))
    f, _ = R.get_references(scenes.get_scene(args.scene), W, H, args.roughness, spp=args.spp, progress=False)
    m = METHODS["sssr"]
    base = m.default_settings()
    run = lambda seed: np.asarray(m(f, dataclasses.replace(base, seed=seed)).radiance)
    seq = [run(k) for k in range(args.frames)]
    mean = f.specular_albedo * np.mean([run(1000 + k) for k in range(16)], axis=0)
    mask = f.reflective
    single = np.mean([metrics.relmse(f.specular_albedo * s, mean, mask) for s in seq])
    for clamp in A.CLAMP_MODES:
        st = A.AccumulateSettings(blend=args.blend, clamp=clamp)
        acc, _ = A.accumulate(seq, [f] * args.frames, st, masks=[mask] * args.frames)
        a = metrics.relmse(f.specular_albedo * acc[-1], mean, mask)
        print(
            f"{args.scene} {W}x{H} alpha {args.roughness:g}, clamp {clamp}: relMSE against the 16-seed mean, "
            f"single frame {single:.3g}, accumulated frame {args.frames - 1} {a:.3g} ({single / a:.2f}x lower)"
        )


if __name__ == "__main__":
    main()
