"""A scene moved along a camera path: the same Mitsuba scene with its sensor at another pose
(``ssct-harness temporal``, :mod:`harness.suites.temporal`). Only this stage imports Mitsuba.
"""

from __future__ import annotations

import numpy as np

from harness.errors import HarnessError
from scenes.base import Scene

__all__ = ["posed_scene"]


def posed_scene(base, camera_to_world, label: str):
    """A Scene like ``base`` whose sensor sits at ``camera_to_world`` (Mitsuba's convention:
    columns = image-left, up, forward, origin). Its name and content hash include the pose, so
    every pose is its own reference cache entry."""
    M = np.asarray(camera_to_world, dtype=np.float64).reshape(4, 4)

    def build(width, height, roughness):
        import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

        d = dict(base.mitsuba_dict(width, height, roughness))
        if "sensor" not in d or "to_world" not in d["sensor"]:
            raise HarnessError(f"scene {base.name!r} has no sensor.to_world to move")
        sensor = dict(d["sensor"])
        sensor["to_world"] = mi.ScalarTransform4f(M.tolist())
        d["sensor"] = sensor
        return d

    return Scene(
        f"{base.name}-{label}",
        f"{base.description} (camera pose {label} of a temporal path)",
        build,
        default_roughness=base.default_roughness,
        version=base.version,
    )
