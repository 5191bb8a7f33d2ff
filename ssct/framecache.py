"""What a method derives from a Frame alone, built once per frame and backend.

A :class:`~ssct.frame.Frame` is immutable (a frozen dataclass over read-only arrays), so the
lane order of its reflective pixels (:func:`ssct.output.tile_order`), their roughness, and its
G-buffer on the device (:meth:`ssct.buffers.GBuffer.from_frame`) are the same for every method and every
setting run on it. An engine uploads its G-buffer once per frame; so does the harness: the
first method call on a frame builds them, the next calls reuse them. Neither is timed
(:mod:`ssct.timing` times the passes), so caching them moves no pass time and no output bit.

The cache holds a frame weakly: it lets go of a frame's arrays when the frame is dropped (a
reduced frame of ``resolution_scale`` lives for one call). Nothing a method writes goes
into a cached value: a :class:`~ssct.buffers.GBuffer` is complete once ``from_frame``
returns.
"""

from __future__ import annotations

import weakref

import numpy as np

from . import backend
from .buffers import GBuffer
from .frame import Frame
from .output import tile_order

__all__ = ["derived", "lanes", "lane_alpha", "gbuffer", "cached"]

#: frame -> {(backend, what): value}
_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def derived(frame: Frame, what, build):
    """``build()``'s value for `frame` on the active backend, built on the first call with this
    `what` (a hashable key naming the value and whatever settings it depends on) and kept for
    the frame's lifetime. The value must depend on nothing but the frame and `what`."""
    per_frame = _CACHE.setdefault(frame, {})
    key = (backend.active(), what)
    if key not in per_frame:
        per_frame[key] = build()
    return per_frame[key]


def lanes(frame: Frame):
    """The reflective pixels' flat indices in tile order (:func:`ssct.output.tile_order`), as
    numpy (uint32, read-only) and as a UInt32 array on the active backend."""

    def build():
        idx = tile_order(frame.reflective)
        idx.setflags(write=False)
        return idx, backend.types().UInt32(idx)

    return derived(frame, "lanes", build)


def lane_alpha(frame: Frame):
    """Each lane's GGX alpha (the frame's roughness in :func:`lanes` order), as numpy (float32,
    read-only) and as a Float array on the active backend."""

    def build():
        a = frame.roughness.ravel()[lanes(frame)[0]].astype(np.float32)
        a.setflags(write=False)
        return a, backend.types().Float(a)

    return derived(frame, "lane alpha", build)


def gbuffer(frame: Frame) -> GBuffer:
    """The frame's :class:`~ssct.buffers.GBuffer` on the active backend."""
    return derived(frame, "gbuffer", lambda: GBuffer.from_frame(frame))


def cached(frame: Frame) -> int:
    """How many values the cache holds for `frame` (for tests)."""
    return len(_CACHE.get(frame, {}))
