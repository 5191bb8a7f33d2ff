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

import functools

import drjit as dr
import numpy as np

from . import backend
from .diagnostics import Diagnostics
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


def images(frame: Frame, idx, planes: dict) -> dict:
    """Full-frame numpy images of lane values, scattered on the device and read back after one
    evaluation of them all.

    Parameters
    ----------
    frame : Frame
    idx : UInt32
        Lane i's flat pixel index (``ssct.framecache.lanes``).
    planes : dict
        name -> (values, dtype): one array (an (H, W) image) or a list of C arrays (an
        (H, W, C) image) of per-lane values; float32 images take Float values, integer ones
        UInt32 values (converted to `dtype` on the host).

    Returns
    -------
    dict
        name -> image (its own host memory), holding lane i's value at pixel ``idx[i]`` and 0
        where no lane wrote.
    """
    T = backend.types()
    H, W = frame.shape
    n = H * W
    dev = {}
    for name, (values, dtype) in planes.items():
        parts = values if isinstance(values, (list, tuple)) else [values]
        kind = T.Float if np.dtype(dtype).kind == "f" else T.UInt32
        out = dr.zeros(kind, n * len(parts))
        for k, v in enumerate(parts):
            dr.scatter(out, kind(v), idx * len(parts) + k)
        dev[name] = (out, len(parts), dtype, isinstance(values, (list, tuple)))
    dr.eval(*(d[0] for d in dev.values()))
    host = {}
    for name, (out, c, dtype, stacked) in dev.items():
        # a copy: a view would keep the device buffer out of Dr.Jit's allocator for as long as
        # the image lives, and a later pass would page-fault in fresh memory instead
        a = np.array(out.numpy(), dtype=dtype)
        host[name] = a.reshape(H, W, c) if stacked else a.reshape(H, W)
    return host


def finish(frame, timer, idx, radiance, coverage, diag, maps: dict | None = None) -> Reflection:
    """The Reflection of the lanes' radiance (3 arrays) and coverage (read back now), with
    `diag` as its :class:`~ssct.diagnostics.Diagnostics`: the `maps` ({name: (values, dtype)},
    values as :func:`images` takes them, or a function returning them) deferred until read,
    and the timer's passes, compile and wall times and kernel counts added."""
    host = images(frame, idx, {"radiance": (list(radiance), np.float32), "coverage": (coverage, np.float32)})
    out = Diagnostics(diag)
    for name, (values, dtype) in (maps or {}).items():
        out.defer(name, functools.partial(_map, frame, idx, name, values, dtype))
    out["passes"] = list(timer.ran)
    out["compile_ms"] = dict(timer.compile_ms)
    out["wall_ms"] = dict(timer.wall_ms)
    out["kernels"] = dict(timer.kernels)
    return Reflection(host["radiance"], host["coverage"], dict(timer.exec_ms), out)


def _map(frame, idx, name, values, dtype):
    return images(frame, idx, {name: (values() if callable(values) else values, dtype)})[name]
