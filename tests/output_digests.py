"""sha256 of every built-in method's outputs on analytic frames: the record that says a change
which should not alter any pixel (a refactor, a move, a faster kernel) really did not.

``python tests/output_digests.py`` prints the digests; ``--write`` records them in
``tests/data/output_digests.json``, which ``tests/test_output_digests.py`` compares against. A
change that alters outputs on purpose records the new digests in the same commit and says why.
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
        RECORD.parent.mkdir(exist_ok=True)
        RECORD.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    print(json.dumps(got, indent=1, sort_keys=True))
