"""sha256 of every built-in method's outputs on analytic frames: the record that says a change
which should not alter any pixel (a refactor, a move, a faster kernel) really did not.

``python tests/output_digests.py`` prints the digests; ``--write`` records them in
``tests/data/output_digests.json``, which ``tests/test_output_digests.py`` compares against. A
change that alters outputs on purpose records the new digests in the same commit and says why.

The record is kept per CPU vector ISA (:func:`machine_key`): Dr.Jit's LLVM backend compiles for the
host's vector width (8 lanes with AVX2, 16 with AVX-512), and the same Mitsuba scene already renders
to different bits on the two (the CI gate's frame digests showed it), so a record made on one is no
proof on the other. ``--write`` replaces only this machine's entry.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np

RECORD = Path(__file__).parent / "data" / "output_digests.json"


def machine_key() -> str:
    """'<machine>-<widest vector ISA>' of this CPU, e.g. 'x86_64-avx2' or 'x86_64-avx512'."""
    flags = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    isa = next((k for k in ("avx512f", "avx2", "avx", "neon", "asimd") if k in flags), "scalar")
    return f"{platform.machine()}-{isa.removesuffix('f')}"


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


def compute() -> dict[str, dict[str, str]]:
    """{method: {frame: sha256 of radiance and coverage}} for every method in ssct.METHODS."""
    from ssct import METHODS

    out = {}
    fs = frames()
    for name, method in METHODS.items():
        out[name] = {k: digest(method(f)) for k, f in fs.items()}
    return out


if __name__ == "__main__":
    got = compute()
    if "--write" in sys.argv:
        record = json.loads(RECORD.read_text()) if RECORD.exists() else {}
        record[machine_key()] = got
        RECORD.parent.mkdir(exist_ok=True)
        RECORD.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(machine_key(), json.dumps(got, indent=1, sort_keys=True))
