"""Test helpers: read a pyramid level back as a numpy image, build pyramids from numpy
depth or a Frame (what the tests compare the kernels' buffers with), and a Frame's reflected
rays as the pipeline sets them up."""

from __future__ import annotations

import drjit as dr
import numpy as np

from ssct import backend, pyramid, raysetup
from ssct.buffers import GBuffer


def channel(pyr: pyramid.Pyramid, name: str):
    """The flat buffer of quantity `name`, taken out of its packet where it is packed
    (``Pyramid.packs``)."""
    if name not in pyr.packs:
        return pyr.data[name]
    key, comp, width = pyr.packs[name]
    T = backend.types()
    n = dr.width(pyr.data[key]) // width
    return dr.gather(T.Float, pyr.data[key], dr.arange(T.UInt32, n) * width + comp)


def level_numpy(pyr: pyramid.Pyramid, name: str, level: int) -> np.ndarray:
    """Level `level` of buffer `name` as an (h, w) numpy array (row stride honoured)."""
    off, w, h = pyr.levels[level]
    stride = pyr.row_stride or w
    a = np.asarray(channel(pyr, name).numpy()[off : off + (h - 1) * stride + w])
    return np.lib.stride_tricks.as_strided(a, (h, w), (stride * a.itemsize, a.itemsize)).copy()


def build(depth: np.ndarray) -> pyramid.Pyramid:
    """Hi-Z pyramids from a numpy depth map."""
    T = backend.types()
    H, W = depth.shape
    return pyramid.build_hiz(T.Float(np.ascontiguousarray(depth, dtype=np.float32).ravel()), W, H)


def build_for_frame(frame, visibility_model: str | None = None) -> pyramid.Pyramid:
    """Hi-Z pyramids of a Frame and, with a model, its visibility pyramid."""
    gb = GBuffer.from_frame(frame)
    pyr = pyramid.build_hiz(gb.depth, gb.width, gb.height)
    if visibility_model is not None:
        pyramid.build_visibility(pyr, visibility_model, gb, frame.camera.far)
    return pyr


def rays_for_frame(frame):
    """The G-buffer, camera constants and evaluated reflected rays of `frame`'s reflective
    pixels, in flat pixel order (as ``ssct.pipeline`` sets them up)."""
    T = backend.types()
    gb = GBuffer.from_frame(frame)
    cam = gb.camera_constants(frame)
    idx = np.flatnonzero(frame.reflective.ravel()).astype(np.uint32)
    rays = raysetup.setup(gb, T.UInt32(idx), cam)
    raysetup.eval_rays(rays)
    return gb, cam, rays
