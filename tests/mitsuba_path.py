"""Stock Mitsuba ``path`` as the check of the reflection references.

On a pixel whose whole BSDF is its glossy lobe (a conductor), ``path`` max_depth 3 minus max_depth 1
is the lobe integral of what each reflected ray finds: the emission and direct light of the surface
it hits, or the environment where it leaves the scene. That is the ``reflection`` reference.
"""

from __future__ import annotations

import numpy as np


def path_minus_emission(sc, spp: int, seed: int, pixels=None) -> np.ndarray:
    """``path`` max_depth 3 minus max_depth 1 at the exact pixel centres (the same renderer as the
    references, so no film filter to tell apart at a few dozen pixels)."""
    import mitsuba as mi

    from harness.frames.integrators import render_pixel_centres

    p = [
        render_pixel_centres(sc, mi.load_dict({"type": "path", "max_depth": d}), spp, seed, pixels=pixels)
        for d in (1, 3)
    ]
    return p[1].astype(np.float64) - p[0]
