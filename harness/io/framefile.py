"""A Frame as one compressed ``.npz`` file: what a baseline of the regression gate was computed
from, so that the gate can run the methods on that exact input on any machine.

Mitsuba renders the same scene to slightly different bits on different CPUs (Embree and Dr.Jit
pick the host's vector ISA), so a frame rendered anew is not the baseline's input; this file is.
Members: every Frame field as float32 (``reflective`` as uint8) and ``camera``, the camera's JSON
(:meth:`ssct.frame.Camera.to_dict`); a frame with an environment adds ``environment`` (its map,
float32) and ``environment_source``. Nothing here imports Mitsuba.
"""

from __future__ import annotations

import io
import json

import numpy as np

from harness.errors import HarnessError
from harness.io.bounded import load_json, read_npz
from ssct.frame import Camera, Environment, Frame, FrameError

__all__ = ["FRAME_FIELDS", "frame_bytes", "load_frame"]

#: The Frame's per-pixel fields, in the order of :class:`ssct.frame.Frame`.
FRAME_FIELDS = ("color", "depth", "normal", "roughness", "specular_albedo", "reflective")
#: The members of a frame with an environment, both or neither.
ENVIRONMENT_MEMBERS = ("environment", "environment_source")


def frame_bytes(frame: Frame) -> bytes:
    """The compressed npz bytes of ``frame`` (its fields exactly as stored: float32, reflective uint8)."""
    buf = io.BytesIO()
    arrays = {k: np.ascontiguousarray(getattr(frame, k), np.float32) for k in FRAME_FIELDS[:-1]}
    arrays["reflective"] = np.ascontiguousarray(frame.reflective, np.uint8)
    if frame.environment is not None:
        arrays["environment"] = np.ascontiguousarray(frame.environment.radiance, np.float32)
        arrays["environment_source"] = np.array(frame.environment.source)
    np.savez_compressed(buf, camera=np.array(json.dumps(frame.camera.to_dict(), sort_keys=True)), **arrays)
    return buf.getvalue()


def load_frame(path) -> Frame:
    """The Frame stored at ``path`` by :func:`frame_bytes`. HarnessError naming the file when it is
    not a regular npz of at most 1 GiB (members unpacked too), lacks a field, or holds a frame
    that breaks the contract (the Frame's own validation, e.g. non-unit normals)."""
    label = f"stored frame {str(path)!r}"
    arrays = read_npz(path, ("camera", *FRAME_FIELDS), label, optional=ENVIRONMENT_MEMBERS)
    cam = arrays.pop("camera")
    env = _environment(arrays, label)
    if cam.dtype.kind != "U" or cam.ndim != 0:
        raise HarnessError(f"{label}: camera is not one JSON string (dtype {cam.dtype})")
    for k, a in arrays.items():
        if a.dtype != (np.uint8 if k == "reflective" else np.float32):
            raise HarnessError(f"{label}: {k} has dtype {a.dtype}")
    try:
        camera = Camera.from_dict(load_json(str(cam), f"{label} camera"))
        fields = (arrays[k] if k != "reflective" else arrays[k] > 0 for k in FRAME_FIELDS)
        return Frame(camera, *fields, environment=None if env is None else Environment(*env))
    except (FrameError, TypeError, KeyError) as e:
        raise HarnessError(f"{label} holds no valid frame: {e}") from None


def _environment(arrays: dict, label: str):
    """(map, source) of the stored environment (popped from `arrays`), or None without one."""
    got = [k for k in ENVIRONMENT_MEMBERS if k in arrays]
    if not got:
        return None
    if len(got) != len(ENVIRONMENT_MEMBERS):
        raise HarnessError(f"{label}: has {got[0]} but not {[k for k in ENVIRONMENT_MEMBERS if k not in got][0]}")
    env, source = arrays.pop("environment"), arrays.pop("environment_source")
    if env.dtype != np.float32 or source.dtype.kind != "U" or source.ndim != 0:
        raise HarnessError(f"{label}: environment has dtype {env.dtype}, its source {source.dtype}")
    return env, str(source)
