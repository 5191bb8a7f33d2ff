"""From lanes to images: a method traces one lane per reflective pixel (or per ray) and
returns full-frame arrays in a :class:`~ssct.frame.Reflection`.

Lane i belongs to the flat pixel index ``idx[i]`` (row-major, ``y * W + x``); every image
is zero where no lane wrote.

The lanes run in tile order (:func:`tile_order`): the reflective pixels of one
``LANE_TILE`` x ``LANE_TILE`` tile, row by row, then the next tile. Every lane's result is
its own, so the order moves no output bit; it moves where the gathers land. The CPU backend
runs a packet of adjacent lanes through a whole loop, then the next packet: in row order the
next packet starts 8 pixels to the right and its rays read other cache lines, and the row
below, whose rays cross the same texels, comes a screen width later. In tiles the rays
of the packets that follow each other cross the same texels while they are still in cache
(a GPU's thread groups are tiles for the same reason). Measured in docs/performance.md.
"""

from __future__ import annotations

import numpy as np

from . import backend
from .frame import Frame, Reflection
from .timing import PassTimer
from .work import totals

#: Side of the square pixel tiles the lanes run in (:func:`tile_order`). 32 made SSLR's
#: march on atrium at 1080p 0.64x as long as row order; 16 helped less (0.68), 64 no more (0.66).
LANE_TILE = 32


def tile_order(mask: np.ndarray, tile: int | None = None) -> np.ndarray:
    """The flat indices (uint32, row-major ``y * W + x``) of the True pixels of the (H, W)
    `mask`, in tile order: ``tile`` x ``tile`` tiles (None: ``LANE_TILE``) left to right,
    top to bottom, and inside a tile row by row (a partial tile at the right or bottom border
    holds what is there)."""
    tile = LANE_TILE if tile is None else tile
    if mask.ndim != 2:
        raise ValueError(f"tile_order: the mask must be (H, W), got shape {mask.shape}")
    if tile < 1:
        raise ValueError(f"tile_order: the tile side must be at least 1, got {tile}")
    W = mask.shape[1]
    idx = np.flatnonzero(mask.ravel())
    x, y = idx % W, idx // W
    tiles_x = -(-W // tile)
    key = ((y // tile) * tiles_x + x // tile) * (tile * tile) + (y % tile) * tile + x % tile
    return idx[np.argsort(key, kind="stable")].astype(np.uint32)


def lanes(frame: Frame):
    """The reflective pixels' flat indices in tile order (:func:`tile_order`), as numpy
    (uint32) and as a UInt32 array."""
    T = backend.types()
    idx = tile_order(frame.reflective)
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
