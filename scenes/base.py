"""The Scene object and the helpers the scene modules build their Mitsuba dicts with.

A :class:`Scene` is a named recipe ``(width, height, roughness) -> dict`` for
``mi.load_dict``. Mitsuba is imported lazily, inside the recipe, so that
importing :mod:`scenes` (e.g. to list the names in ``--help``) costs nothing
and never picks a variant.

Conventions shared by every scene here: world +y is up; the sensor is a
``perspective`` camera with an ``hdrfilm`` whose reconstruction filter is a
box (a pixel's value is the average over its own area, nothing from its
neighbours); glossy surfaces use GGX with ``alpha = roughness`` (a smooth,
delta-lobe BSDF when roughness is 0). Only ``courtyard`` has an environment emitter (its
sky); in the others a ray that leaves the scene sees black.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable

import numpy as np

from harness.errors import HarnessError

__all__ = [
    "Scene",
    "CODE_VERSION",
    "canonical",
    "T",
    "rgb",
    "diffuse",
    "checker",
    "glossy_plastic",
    "glossy_conductor",
    "textured_conductor",
    "perspective",
    "rectangle",
    "box",
    "cylinder",
    "disk",
    "sphere",
    "area_light",
    "directional_light",
    "scene_dict",
]

#: Bump when the meaning of a scene dict changes without the dict itself changing
#: (e.g. how the harness interprets it); part of every content hash.
CODE_VERSION = "scenes-1"


def _check_args(width, height, roughness):
    for n, v in (("width", width), ("height", height)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise HarnessError(f"scene {n} must be an integer >= 1, got {v!r}")
    if roughness is not None and not (isinstance(roughness, (int, float)) and 0.0 <= roughness <= 1.0):
        raise HarnessError(f"roughness must be a GGX alpha in [0, 1], got {roughness!r}")


class Scene:
    """A built-in scene.

    Parameters
    ----------
    name : str
        Registry name (``--scenes``).
    description : str
        One paragraph for reports and ``--help``.
    build : callable ``(width, height, roughness) -> dict``
        Returns the ``mi.load_dict`` dictionary; may import mitsuba.
    default_roughness : float or None
        GGX alpha used when none is given (``--roughness scene``); None for a scene with its own
        materials (e.g. a textured alpha), whose ``build`` then receives None and keeps them.
    version : str
        Bump by hand for changes the dict would not show (rare).
    """

    def __init__(
        self,
        name: str,
        description: str,
        build: Callable[[int, int, float | None], dict],
        *,
        default_roughness: float | None = 0.1,
        version: str = "1",
    ):
        self.name = name
        self.description = description
        self.default_roughness = None if default_roughness is None else float(default_roughness)
        self.version = version
        self._build = build

    def __repr__(self) -> str:
        return f"Scene({self.name!r})"

    def resolve_roughness(self, roughness: float | None) -> float | None:
        return self.default_roughness if roughness is None else float(roughness)

    def mitsuba_dict(self, width: int, height: int, roughness: float | None = None) -> dict:
        """The ``mi.load_dict`` dictionary at this resolution and GGX alpha (None: the default)."""
        _check_args(width, height, roughness)
        return self._build(int(width), int(height), self.resolve_roughness(roughness))

    def load(self, width: int, height: int, roughness: float | None = None):
        """The loaded ``mi.Scene`` (the Mitsuba variant must already be set)."""
        import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

        return mi.load_dict(self.mitsuba_dict(width, height, roughness))

    def content_hash(self, width: int, height: int, roughness: float | None = None) -> str:
        """Hash of everything that defines the rendered scene: the canonicalised dict,
        the description, the scene's version and :data:`CODE_VERSION`."""
        d = self.mitsuba_dict(width, height, roughness)
        blob = json.dumps(
            {
                "code": CODE_VERSION,
                "name": self.name,
                "version": self.version,
                "description": self.description,
                "dict": canonical(d),
            },
            sort_keys=True,
            separators=(",", ":"),
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:20]


def canonical(v):
    """A JSON-able, order-independent form of a scene dict (transforms as matrices)."""
    if isinstance(v, dict):
        return {str(k): canonical(x) for k, x in sorted(v.items(), key=lambda kv: str(kv[0]))}
    if isinstance(v, (list, tuple)):
        return [canonical(x) for x in v]
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, np.ndarray):
        return {"array": hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest(), "shape": list(v.shape)}
    if type(v).__name__ == "Bitmap":  # mi.Bitmap (an envmap's): its pixels by their hash
        a = np.ascontiguousarray(np.asarray(v), dtype=np.float32)
        return {"bitmap": hashlib.sha256(a.tobytes()).hexdigest(), "shape": list(a.shape)}
    if hasattr(v, "matrix"):  # mi.ScalarTransform4f
        return {"transform": np.asarray(v.matrix, dtype=np.float64).reshape(4, 4).round(10).tolist()}
    try:
        arr = np.asarray(v, dtype=np.float64)  # mi.ScalarPoint3f and friends
        return arr.tolist()
    except Exception:
        return {"object": type(v).__name__, "repr": str(v)}


# ----------------------------------------------------------------------------------------------
# Builders (each imports mitsuba only when called)


def T():
    """A fresh identity ``mi.ScalarTransform4f`` (compose with .translate/.rotate/.scale)."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    return mi.ScalarTransform4f()


def rgb(value) -> dict:
    v = [float(x) for x in (value if np.ndim(value) else (value, value, value))]
    return {"type": "rgb", "value": v}


def checker(color0, color1, scale_u: float, scale_v: float | None = None) -> dict:
    """Mitsuba checkerboard texture with ``scale_u x scale_v`` squares over the uv square."""
    return {
        "type": "checkerboard",
        "color0": rgb(color0),
        "color1": rgb(color1),
        "to_uv": T().scale([float(scale_u), float(scale_v if scale_v is not None else scale_u), 1.0]),
    }


def _tex(c):
    return c if isinstance(c, dict) else rgb(c)


def diffuse(reflectance, twosided: bool = True) -> dict:
    b = {"type": "diffuse", "reflectance": _tex(reflectance)}
    return {"type": "twosided", "bsdf": b} if twosided else b


def glossy_plastic(roughness: float, diffuse_reflectance, ior: float = 1.5) -> dict:
    """Dielectric coating over a diffuse base: GGX ``alpha = roughness`` (smooth ``plastic`` at 0)."""
    if roughness <= 0.0:
        return {"type": "plastic", "int_ior": float(ior), "diffuse_reflectance": _tex(diffuse_reflectance)}
    return {
        "type": "roughplastic",
        "distribution": "ggx",
        "alpha": float(roughness),
        "int_ior": float(ior),
        "diffuse_reflectance": _tex(diffuse_reflectance),
    }


def glossy_conductor(roughness: float, material: str = "Al") -> dict:
    """Metal: GGX ``alpha = roughness`` (smooth ``conductor`` at 0)."""
    if roughness <= 0.0:
        return {"type": "conductor", "material": material}
    return {"type": "roughconductor", "distribution": "ggx", "alpha": float(roughness), "material": material}


def textured_conductor(alpha_texture: dict, material: str = "Al") -> dict:
    """Metal whose GGX alpha varies over the surface: ``alpha_texture`` (e.g. a :func:`checker` of
    two alphas) on roughconductor's ``alpha`` (roughplastic takes a constant alpha only)."""
    return {"type": "roughconductor", "distribution": "ggx", "alpha": alpha_texture, "material": material}


def perspective(
    width: int,
    height: int,
    origin,
    target,
    up=(0.0, 1.0, 0.0),
    fov: float = 60.0,
    fov_axis: str = "x",
    near: float = 0.05,
    far: float = 200.0,
) -> dict:
    """Pinhole sensor with a box-filtered HDR film (the sampler is only used by ``mi.render``)."""
    return {
        "type": "perspective",
        "fov": float(fov),
        "fov_axis": fov_axis,
        "near_clip": float(near),
        "far_clip": float(far),
        "to_world": T().look_at(
            origin=[float(x) for x in origin], target=[float(x) for x in target], up=[float(x) for x in up]
        ),
        "sampler": {"type": "independent", "sample_count": 16},
        "film": {
            "type": "hdrfilm",
            "width": int(width),
            "height": int(height),
            "pixel_format": "rgb",
            "rfilter": {"type": "box"},
        },
    }


def _facing(normal_axis: str):
    """The rotation that turns a shape facing +z (rectangle, disk) to face ``normal_axis``."""
    return {
        "+z": T(),
        "-z": T().rotate([0, 1, 0], 180),
        "+y": T().rotate([1, 0, 0], -90),
        "-y": T().rotate([1, 0, 0], 90),
        "+x": T().rotate([0, 1, 0], 90),
        "-x": T().rotate([0, 1, 0], -90),
    }[normal_axis]


def rectangle(center, normal_axis: str, size, bsdf: dict, **extra) -> dict:
    """Axis-aligned rectangle of ``size = (a, b)`` (full extents) centred at ``center``.

    ``normal_axis`` is one of '+x', '-x', '+y', '-y', '+z', '-z': the side the
    rectangle faces (its shading normal). Extents: for a y-facing rectangle
    (a, b) span (x, z); for x-facing (z, y); for z-facing (x, y).
    """
    a, b = float(size[0]) / 2, float(size[1]) / 2
    rot = _facing(normal_axis)
    sc = [a, b, 1.0]  # local x/y extents, before rotating into place
    d = {"type": "rectangle", "to_world": T().translate([float(c) for c in center]) @ rot @ T().scale(sc), "bsdf": bsdf}
    d.update(extra)
    return d


def box(center, size, bsdf: dict, rotate_y: float = 0.0) -> dict:
    """Axis-aligned box of full extents ``size`` (optionally turned about +y), centred at ``center``."""
    return {
        "type": "cube",
        "bsdf": bsdf,
        "to_world": T()
        .translate([float(c) for c in center])
        .rotate([0, 1, 0], float(rotate_y))
        .scale([float(s) / 2 for s in size]),
    }


def cylinder(p0, p1, radius: float, bsdf: dict) -> dict:
    """Open cylinder from p0 to p1 (add a :func:`disk` for a cap)."""
    return {
        "type": "cylinder",
        "p0": [float(x) for x in p0],
        "p1": [float(x) for x in p1],
        "radius": float(radius),
        "bsdf": bsdf,
    }


def disk(center, normal_axis: str, radius: float, bsdf: dict) -> dict:
    return {
        "type": "disk",
        "bsdf": bsdf,
        "to_world": T().translate([float(c) for c in center]) @ _facing(normal_axis) @ T().scale(float(radius)),
    }


def sphere(center, radius: float, bsdf: dict) -> dict:
    return {"type": "sphere", "center": [float(x) for x in center], "radius": float(radius), "bsdf": bsdf}


def area_light(center, normal_axis: str, size, radiance) -> dict:
    """A one-sided rectangular area light facing ``normal_axis`` (black diffuse behind)."""
    return rectangle(
        center,
        normal_axis,
        size,
        {"type": "diffuse", "reflectance": rgb(0.0)},
        emitter={"type": "area", "radiance": rgb(radiance)},
    )


def directional_light(direction, irradiance) -> dict:
    """A sun: ``direction`` is where the light travels."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    return {"type": "directional", "direction": d.tolist(), "irradiance": rgb(irradiance)}


def scene_dict(width: int, height: int, sensor: dict, objects: dict) -> dict:
    """Wrap objects into a scene dict with the sensor and a default ``direct`` integrator."""
    d = {"type": "scene", "integrator": {"type": "direct"}, "sensor": sensor}
    for k, v in objects.items():
        if k in d:
            raise ValueError(f"scene object id {k!r} is reserved")
        d[k] = v
    return d
