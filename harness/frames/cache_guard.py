"""What guards the reference cache from outside its checksums: an output folder may not lie in
it (:func:`check_outside_cache`), and an entry's camera must be the one its scene defines
(:func:`check_camera`, :func:`scene_camera`), since meta.json can be re-signed by anyone who edits it,
and an entry holds an environment exactly where its scene has a distant emitter
(:func:`check_environment`: an entry rendered before environments were cached has none)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.frames.gbuffer import camera_of
from ssct.frame import Camera

__all__ = [
    "check_outside_cache",
    "scene_camera",
    "check_camera",
    "DISTANT_EMITTERS",
    "has_environment",
    "check_environment",
]

#: The emitter plugins the Frame carries as its ``environment``.
DISTANT_EMITTERS = ("envmap", "constant")


def check_outside_cache(path, flag: str, cache: str | os.PathLike) -> None:
    """HarnessError unless ``path`` (an output folder) lies outside the reference cache folder
    ``cache``: the cache itself or any folder in it would mix a report with the entries, and a
    later render with ``--force`` (which replaces entries) or a report's own replacement would
    delete the other."""
    root = Path(cache).resolve()
    target = Path(path).resolve()
    if target == root or root in target.parents:
        where = "is the reference cache" if target == root else "lies inside the reference cache"
        raise HarnessError(f"{flag} {str(path)!r} {where} ({root}); write reports outside it")


def scene_camera(scene, width: int, height: int, roughness) -> Camera:
    """The Frame camera the scene defines at this size: what an entry of the scene must hold,
    whatever its meta.json says. The sensor is loaded alone (a scene file's ``sensor()``, a
    built-in scene's dict entry), never the shapes."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    if hasattr(scene, "sensor"):  # a scene file
        return camera_of(scene.sensor(width, height, roughness))
    return camera_of(mi.load_dict(scene.mitsuba_dict(width, height, roughness)["sensor"]))


def check_camera(path: Path, stored: Camera, expected: Camera, error: type = HarnessError) -> None:
    """``error`` (the cache's CorruptEntry) unless an entry's camera is the one its scene defines
    (the key covers the scene, so a camera that differs was edited into the entry, checksums and all)."""
    a, b = stored.to_dict(), expected.to_dict()
    same = all(a[k] == b[k] for k in ("width", "height")) and np.allclose(
        [a["fov_x"], a["near"], a["far"], *np.ravel(a["world_to_view"])],
        [b["fov_x"], b["near"], b["far"], *np.ravel(b["world_to_view"])],
        rtol=1e-9,
        atol=1e-12,
    )
    if not same:
        diff = [
            k for k in a if not np.allclose(np.asarray(a[k], float), np.asarray(b[k], float), rtol=1e-9, atol=1e-12)
        ]
        raise error(f"cache entry {path} is corrupt: its camera ({', '.join(diff)}) is not the one its scene defines")


def has_environment(scene, width: int, height: int, roughness) -> bool:
    """Whether the scene has a distant emitter (:data:`DISTANT_EMITTERS`), read from its XML or
    its dict without loading it."""
    if hasattr(scene, "emitter_types"):  # a scene file
        return any(t in DISTANT_EMITTERS for t in scene.emitter_types())

    def walk(v) -> bool:
        if isinstance(v, dict):
            return v.get("type") in DISTANT_EMITTERS or any(walk(x) for x in v.values())
        return False

    return walk(scene.mitsuba_dict(width, height, roughness))


def check_environment(path: Path, stored: bool, expected: bool, error: type = HarnessError) -> None:
    """``error`` unless the entry holds an environment (`stored`) exactly where its scene has one."""
    if stored != expected:
        what = "has no environment map, but its scene has" if expected else "has an environment map its scene lacks"
        raise error(f"cache entry {path} {what} a distant emitter")
