#!/usr/bin/env python3
"""An external SSR method: reads an `ssct-harness export`, traces mirror rays, writes results.

Stands for an engine's own SSR (HLSL, GLSL, Slang...): it uses no part of the harness, only
numpy and OpenEXR's Python bindings (`pip install openexr`), and the conventions of the export's
camera.json and README.txt. For every case folder of EXPORT it writes OUT/<case>/radiance.exr,
coverage.exr and timings.json, which `ssct-harness compare --external NAME=OUT` scores:

    ssct-harness export --scenes cylinder --resolution 128x72 --roughness 0.1 --out /tmp/gbuf
    python examples/external_march.py /tmp/gbuf /tmp/mine
    ssct-harness compare --scenes cylinder --resolution 128x72 --roughness 0.1 --methods sslr \
        --external mine=/tmp/mine --out reports/mine

The march: view positions from depth through the inverse Direct3D projection, mirror directions
about the normal, then a screen-space march of one pixel per step with perspective-correct depth
(1/z linear in screen space) and a thickness test; a hit reads the colour buffer. Mirror rays
only: roughness is ignored (the harness scores it against the glossy reference all the same).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR


def read(path: Path, channels: str) -> np.ndarray:
    """'RGB' -> (H, W, 3); one channel name ('Z', 'Y') -> (H, W). Row 0 is the top row."""
    parts = OpenEXR.File(str(path), separate_channels=True).channels()
    planes = [parts[c].pixels.astype(np.float32) for c in channels]
    return planes[0] if len(planes) == 1 else np.stack(planes, axis=-1)


def write(path: Path, pixels: np.ndarray, name: str) -> None:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {name: np.ascontiguousarray(pixels, dtype=np.float32)}).write(str(path))


def trace(case: Path, max_steps: int, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    cam = json.loads((case / "camera.json").read_text())
    W, H = cam["width"], cam["height"]
    proj = np.array(cam["direct3d"]["projection"])  # column vectors: clip = P @ (x, y, z, 1)
    color, depth = read(case / "color.exr", "RGB"), read(case / "depth.exr", "Z")
    normal, reflective = read(case / "normal.exr", "RGB"), read(case / "reflective.exr", "Y") > 0.5

    # pixel centres (j + 0.5, i + 0.5) -> NDC -> view space at the pixel's depth
    ii, jj = np.nonzero(reflective)
    z = depth[ii, jj].astype(np.float64)
    x_ndc, y_ndc = 2 * (jj + 0.5) / W - 1, 1 - 2 * (ii + 0.5) / H
    origin = np.stack([x_ndc * z / proj[0, 0], y_ndc * z / proj[1, 1], z], axis=-1)
    v = origin / np.linalg.norm(origin, axis=-1, keepdims=True)
    n = normal[ii, jj].astype(np.float64)
    r = v - 2 * np.sum(v * n, axis=-1, keepdims=True) * n

    def to_screen(p):  # view -> pixel coordinates, 1/z
        clip = p @ proj[:3, :3].T + proj[:3, 3]
        w = p[:, 2]
        return (clip[:, 0] / w + 1) * W / 2, (1 - clip[:, 1] / w) * H / 2, 1 / w

    # the ray's end: far enough to leave the screen, clipped in front of the near plane
    t_end = np.full(len(z), 4.0 * z.max())
    toward = r[:, 2] < 0
    t_end[toward] = np.minimum(t_end[toward], (cam["near"] * 1.01 - origin[toward, 2]) / r[toward, 2])
    x0, y0, q0 = to_screen(origin)
    x1, y1, q1 = to_screen(origin + r * t_end[:, None])
    steps = np.clip(np.ceil(np.maximum(np.abs(x1 - x0), np.abs(y1 - y0))), 1, max_steps)
    radiance = np.zeros((H, W, 3), np.float32)
    coverage = np.zeros((H, W), np.float32)
    alive = np.ones(len(z), bool)
    for k in range(1, max_steps + 1):
        s = np.minimum(k / steps, 1.0)
        x, y, q = x0 + s * (x1 - x0), y0 + s * (y1 - y0), q0 + s * (q1 - q0)
        alive &= (k <= steps) & (x >= 0) & (x < W) & (y >= 0) & (y < H)
        xi, yi = np.clip(x, 0, W - 1).astype(int), np.clip(y, 0, H - 1).astype(int)
        zr, zb = 1 / q, depth[yi, xi]
        hit = alive & np.isfinite(zb) & (zr >= zb) & (zr <= zb * (1 + thickness)) & ((xi != jj) | (yi != ii))
        radiance[ii[hit], jj[hit]] = color[yi[hit], xi[hit]]
        coverage[ii[hit], jj[hit]] = 1.0
        alive &= ~hit
    return radiance, coverage


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("export", type=Path, help="the folder `ssct-harness export --out` wrote")
    ap.add_argument("out", type=Path, help="where to write <case>/radiance.exr, coverage.exr, timings.json")
    ap.add_argument("--max-steps", type=int, default=512, help="pixels marched per ray at most (default: 512)")
    ap.add_argument("--thickness", type=float, default=0.03, help="hit if behind the depth by at most this share")
    args = ap.parse_args(argv)
    cases = sorted(p.parent for p in args.export.glob("*/camera.json"))
    if not cases:
        print(f"{args.export}: no case folders (*/camera.json)", file=sys.stderr)
        return 2
    for case in cases:
        t0 = time.perf_counter()
        radiance, coverage = trace(case, args.max_steps, args.thickness)
        ms = (time.perf_counter() - t0) * 1e3
        dst = args.out / case.name
        dst.mkdir(parents=True, exist_ok=True)
        write(dst / "radiance.exr", radiance, "RGB")
        write(dst / "coverage.exr", coverage, "Y")
        (dst / "timings.json").write_text(json.dumps({"total_ms": ms, "passes_ms": {"march": ms}}) + "\n")
        print(f"{dst}: {int(coverage.sum())} of {int((coverage >= 0).sum())} pixels found a hit, {ms:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
