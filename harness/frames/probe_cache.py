"""A scene's reflection probe, rendered once at a point and cached beside its references.

``get_probe(scene, W, H, roughness, position)`` returns the :class:`~ssct.frame.Environment` that
:func:`harness.frames.environment.render_probe` renders at `position` (world coordinates, or
``"camera"``: the scene's camera position), read from the cache when an entry of the same scene
content, size, roughness, position and probe settings is there. An entry is
``<root>/probes/<scene>_<key[:12]>/`` holding ``probe.exr`` and ``meta.json`` (the sha256 of
``probe.exr`` and of its own canonical JSON), written to a temporary folder and renamed into place
as a reference entry is (:mod:`harness.frames.cache`): a failed render leaves no entry and never
replaces one; an entry that fails its checks is rendered again, with a warning.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import uuid
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.frames.cache import cache_root
from harness.frames.cache_guard import scene_camera
from harness.frames.entry import CorruptEntry, meta_digest, read_meta, read_verified, sha256
from harness.frames.environment import PROBE_MAX_DEPTH, PROBE_SHAPE, PROBE_SPP, render_probe
from harness.io import atomic
from harness.io.exr import decode_exr, exr_bytes, rgb, rgb_image
from harness.io.labels import roughness_label
from ssct.frame import Environment

__all__ = ["PROBE_VERSION", "camera_position", "probe_key", "get_probe"]

log = logging.getLogger(__name__)

#: Bump when what a probe entry holds changes.
PROBE_VERSION = "probe-1"


def camera_position(scene, width: int, height: int, roughness) -> tuple[float, float, float]:
    """The world position of the scene's camera (where ``--probe camera`` renders)."""
    m = np.linalg.inv(scene_camera(scene, width, height, roughness).world_to_view)
    return tuple(float(v) for v in m[:3, 3])


def probe_key(scene, width: int, height: int, roughness, position) -> str:
    """Content address of a probe entry (hex): the scene's content, size and roughness, the
    position, the probe's shape, spp and depth, and the versions."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    r = scene.resolve_roughness(roughness)
    blob = {
        "scene": scene.content_hash(width, height, r),
        "size": [int(width), int(height)],
        "roughness": None if r is None else float(r),
        "position": [float(v) for v in position],
        "shape": list(PROBE_SHAPE),
        "spp": PROBE_SPP,
        "max_depth": PROBE_MAX_DEPTH,
        "probe": PROBE_VERSION,
        "mitsuba": mi.__version__,
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:24]


def get_probe(scene, width: int, height: int, roughness, position, *, cache_dir=None, force=False) -> Environment:
    """The probe of `scene` at `position` (3 numbers, or ``"camera"``), rendered or cached."""
    if isinstance(position, str):
        if position != "camera":
            raise HarnessError(f"a probe position is x,y,z or 'camera', got {position!r}")
        position = camera_position(scene, width, height, roughness)
    key = probe_key(scene, width, height, roughness, position)
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", scene.name)[:48] or "scene"
    folder = cache_root(cache_dir) / "probes"
    final = folder / f"{name}_{width}x{height}_r{roughness_label(scene.resolve_roughness(roughness))}_{key[:12]}"
    if final.is_dir() and not force:
        try:
            return _load(final, key)
        except HarnessError as e:
            log.warning("%s; rendering the probe again", e)
    mi_scene = scene.load(width, height, scene.resolve_roughness(roughness))
    env = render_probe(mi_scene, position)
    _write(folder, final, key, env)
    return env


def _load(path: Path, key: str) -> Environment:
    meta = read_meta(path, PROBE_VERSION)
    if meta.get("key") != key:
        raise CorruptEntry(f"probe entry {path} is corrupt: its key is not the one asked for")
    ch = decode_exr(read_verified(path, meta, "probe.exr"))
    try:
        return Environment(rgb_image(ch), "probe", np.asarray(meta["position"], float))
    except (ValueError, KeyError) as e:
        raise CorruptEntry(f"probe entry {path} is unreadable ({e})") from None


def _write(folder: Path, final: Path, key: str, env: Environment) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}-{final.name}"
    try:
        tmp.mkdir()
        data = exr_bytes(rgb(env.radiance))
        atomic.write_file(tmp / "probe.exr", data)
        meta = {
            "key": key,
            "references_version": PROBE_VERSION,
            "position": [float(v) for v in env.position],
            "shape": list(env.shape),
            "files": {"probe.exr": sha256(data)},
        }
        meta["meta_sha256"] = meta_digest(meta)
        atomic.write_file(tmp / "meta.json", json.dumps(meta, indent=2, sort_keys=True))
        if os.path.lexists(final):
            atomic.exchange(tmp, final)
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            os.rename(tmp, final)
        tmp = None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
