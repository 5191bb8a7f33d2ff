"""The digest of a Frame's content: tells whether two results were computed from the same input.

Written into every export's ``camera.json`` (:mod:`harness.io.exchange`) and into every baseline
of the regression gate (:mod:`harness.suites.gate`).
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

__all__ = ["frame_digest"]


def frame_digest(frame) -> str:
    """SHA-256 (first 16 hex digits) of every field of a Frame and its camera, and of its
    environment and probe where it has them: tells whether two baselines were computed from the
    same input (a frame without either digests as it always did)."""
    h = hashlib.sha256()
    h.update(json.dumps(frame.camera.to_dict(), sort_keys=True).encode())
    for name in ("color", "depth", "normal", "roughness", "specular_albedo", "reflective"):
        a = np.ascontiguousarray(getattr(frame, name))
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    for name in ("environment", "probe"):
        env = getattr(frame, name, None)
        if env is not None:
            a = np.ascontiguousarray(env.radiance)
            h.update(f"{name}:{env.source}:{a.dtype}{a.shape}".encode() + a.tobytes())
            if env.position is not None:
                h.update(np.asarray(env.position, np.float64).tobytes())
    return h.hexdigest()[:16]
