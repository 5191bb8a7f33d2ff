"""From lanes to images: a method traces one lane per reflective pixel (or per ray) and
returns full-frame arrays in a :class:`~ssct.frame.Reflection`.

Lane i belongs to the flat pixel index ``idx[i]`` (row-major, ``y * W + x``); every image
is zero where no lane wrote.
"""

from __future__ import annotations

import numpy as np

from . import backend
from .frame import Frame, Reflection
from .timing import PassTimer
from .work import totals


def lanes(frame: Frame):
    """The reflective pixels' flat indices, as numpy (uint32) and as a UInt32 array."""
    T = backend.types()
    idx = np.flatnonzero(frame.reflective.ravel()).astype(np.uint32)
    return idx, T.UInt32(idx)


def empty(frame: Frame, timer: PassTimer, name: str) -> Reflection:
    """The Reflection of a frame with nothing to trace: black, no coverage, no pass ran, no work."""
    H, W = frame.shape
    return Reflection(
        np.zeros((H, W, 3), np.float32),
        np.zeros((H, W), np.float32),
        {},
        {
            "passes": [],
            "path": np.zeros((H, W), np.int8),
            "iterations": np.zeros((H, W), np.uint32),
            "method": name,
            "rays": 0,
            "work": totals({}),
            "work_passes": {},
        },
    )


def scatter(frame: Frame, idx_np, values, channels=1, dtype=np.float32):
    """An (H, W) image (channels 1, `values` one array) or (H, W, channels) image (`values`
    a list of arrays) holding lane i's value at pixel ``idx_np[i]``."""
    H, W = frame.shape
    out = np.zeros((H * W, channels), dtype)
    if channels == 1:
        out[idx_np, 0] = np.asarray(values.numpy(), dtype=dtype)
        return out.reshape(H, W)
    for k, v in enumerate(values):
        out[idx_np, k] = np.asarray(v.numpy(), dtype=dtype)
    return out.reshape(H, W, channels)


def finish(frame, timer, idx_np, radiance, coverage, diag) -> Reflection:
    """The Reflection of the lanes' radiance (3 arrays) and coverage, with the timer's
    passes, compile and wall times and kernel counts added to `diag`."""
    diag["passes"] = list(timer.ran)
    diag["compile_ms"] = dict(timer.compile_ms)
    diag["wall_ms"] = dict(timer.wall_ms)
    diag["kernels"] = dict(timer.kernels)
    return Reflection(scatter(frame, idx_np, radiance, 3), scatter(frame, idx_np, coverage), dict(timer.exec_ms), diag)
