"""sha256 of every built-in method's outputs on analytic frames: the record that says a change
which should not alter any pixel (a refactor, a move, a faster kernel) really did not.

``python tests/output_digests.py`` prints the digests; ``--write`` records them in
``tests/data/output_digests.json``, which ``tests/test_output_digests.py`` compares against. A
change that alters outputs on purpose records the new digests in the same commit and says why.

The record is kept per generic LLVM target (:data:`harness.frames.backend.LLVM_TARGETS`):
``x86-64-v3`` (AVX2, 8 lanes) and ``x86-64-v4`` (AVX-512, 16 lanes). Dr.Jit compiles for the host by
default, and reciprocals and roundings differ in their last bits between the two vector ISAs (20 of
the 32 digests differ), so each record is computed with the kernels pinned to its target
(:func:`harness.frames.backend.pinned_llvm_target`). The analytic frames are numpy arrays, the same
bits everywhere, so a record holds on every CPU that can run its target: an AVX-512 machine
computes and checks both, an AVX2 machine the first. ``--write`` records every target this CPU runs.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

RECORD = Path(__file__).parent / "data" / "output_digests.json"


def frames():
    """The analytic frames: a floor before a wall and the paper's looking-down box, mirror and glossy."""
    from harness.frames import synthetic

    return {
        "floor_wall_r0": synthetic.floor_and_wall(48, 32, roughness=0.0).frame(),
        "floor_wall_r0.2": synthetic.floor_and_wall(48, 32, roughness=0.2).frame(),
        "looking_down_r0": synthetic.looking_down(48, 36, roughness=0.0).frame(),
        "looking_down_r0.1": synthetic.looking_down(41, 27, roughness=0.1).frame(),
    }


def digest(reflection) -> str:
    h = hashlib.sha256()
    for a in (reflection.radiance, reflection.coverage):
        a = np.ascontiguousarray(a, dtype=np.float32)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def compute(target: str) -> dict[str, dict[str, str]]:
    """{method: {frame: sha256 of radiance and coverage}} for every method in ssct.METHODS, with
    the LLVM kernels compiled for ``target`` (a name of ``LLVM_TARGETS``)."""
    from harness.frames.backend import init_kernels_only, pinned_llvm_target
    from ssct import METHODS

    init_kernels_only("cpu")
    fs = frames()
    with pinned_llvm_target(target):
        return {name: {k: digest(method(f)) for k, f in fs.items()} for name, method in METHODS.items()}


if __name__ == "__main__":
    from harness.frames.backend import runnable_llvm_targets

    record = json.loads(RECORD.read_text()) if RECORD.exists() else {}
    for target in runnable_llvm_targets():
        got = compute(target)
        if "--write" in sys.argv:
            record[target] = got
        print(target, json.dumps(got, indent=1, sort_keys=True))
    if "--write" in sys.argv:
        RECORD.parent.mkdir(exist_ok=True)
        RECORD.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
