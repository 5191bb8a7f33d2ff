"""The Frame contract: the G-buffer every screen-space method consumes, and the
Reflection every method returns.

Conventions
-----------
* Images are ``(H, W, C)`` or ``(H, W)`` numpy arrays, row 0 = top. Pixel
  ``(i, j)`` (row i, column j) has its centre at ``(x, y) = (j + 0.5, i + 0.5)``
  in pixel units.
* View space: +x right, +y up, +z forward; ``z`` is the linear depth (> 0).
* Projection of a view point ``(x, y, z)``::

      px = W/2 + f*x/z,   py = H/2 - f*y/z,   f = (W/2) / tan(fov_x/2)

* Post-projective depth (what a GPU depth buffer holds; linear in screen
  space): ``d = far/(far-near) * (1 - near/z)``, in [0, 1] between the planes.
* Radiance is linear RGB, float32, HDR.
* Environment maps are latitude-longitude in **world** directions (world +y up), on Mitsuba's
  ``envmap`` angles: node (i, j) of an (h, w) map looks along ``theta = pi i / (h - 1)`` from
  +y, ``phi = 2 pi (j + 1/2) / w`` (periodic), ``d = (sin theta sin phi, cos theta, -sin theta cos
  phi)``, and a direction between nodes reads their bilinear blend.

This module depends on numpy only; it never imports mitsuba.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["Camera", "Environment", "Frame", "FrameError", "Reflection", "UNIT_NORMAL_TOLERANCE"]

#: A normal counts as unit length when | |n| - 1 | <= this.
UNIT_NORMAL_TOLERANCE = 1e-3


class FrameError(ValueError):
    """A Frame or Camera that breaks the contract. The message names the field
    and how many pixels are bad."""


@dataclasses.dataclass(frozen=True)
class Camera:
    """Pinhole camera of a Frame.

    Parameters
    ----------
    width, height : int
        Image size in pixels (W, H), each >= 1.
    fov_x : float
        Full horizontal field of view in degrees, in (0, 180).
    near, far : float
        Clip planes, ``0 < near < far < inf`` (view-space z).
    world_to_view : (4, 4) array
        Maps homogeneous world points to view space (+x right, +y up, +z forward).
    """

    width: int
    height: int
    fov_x: float
    near: float
    far: float
    world_to_view: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise FrameError(f"camera.{name} must be an integer >= 1, got {v!r}")
        for name in ("fov_x", "near", "far"):
            v = getattr(self, name)
            # math.isfinite below raises TypeError on anything but a real number
            if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, (bool, np.bool_)):
                raise FrameError(f"camera.{name} must be a real number, got {v!r}")
        if not (math.isfinite(self.fov_x) and 0.0 < self.fov_x < 180.0):
            raise FrameError(f"camera.fov_x must be in (0, 180) degrees, got {self.fov_x!r}")
        if not (math.isfinite(self.near) and math.isfinite(self.far) and 0.0 < self.near < self.far):
            raise FrameError(f"camera needs 0 < near < far < inf, got near={self.near!r}, far={self.far!r}")
        try:
            m = np.asarray(self.world_to_view, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise FrameError(
                f"camera.world_to_view must be a finite (4, 4) matrix, got {self.world_to_view!r} ({e})"
            ) from None
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise FrameError(f"camera.world_to_view must be a finite (4, 4) matrix, got shape {m.shape}")
        object.__setattr__(self, "world_to_view", m)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "fov_x", float(self.fov_x))
        object.__setattr__(self, "near", float(self.near))
        object.__setattr__(self, "far", float(self.far))

    # -- projection ---------------------------------------------------------
    @property
    def focal_px(self) -> float:
        """f = (W/2) / tan(fov_x/2), the focal length in pixels."""
        return 0.5 * self.width / math.tan(math.radians(self.fov_x) / 2.0)

    def project(self, p_view: np.ndarray) -> np.ndarray:
        """View points (..., 3) -> pixel coordinates (..., 2) as (px, py)."""
        p = np.asarray(p_view, dtype=np.float64)
        f = self.focal_px
        return np.stack(
            [0.5 * self.width + f * p[..., 0] / p[..., 2], 0.5 * self.height - f * p[..., 1] / p[..., 2]], axis=-1
        )

    def unproject(self, px: np.ndarray, py: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Pixel coordinates and view depth z -> view points (..., 3)."""
        f = self.focal_px
        z = np.asarray(z, dtype=np.float64)
        return np.stack(
            [(np.asarray(px) - 0.5 * self.width) * z / f, (0.5 * self.height - np.asarray(py)) * z / f, z], axis=-1
        )

    def pixel_view_dirs(self) -> np.ndarray:
        """(H, W, 3) view-space points at z = 1 through every pixel centre."""
        j, i = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        return self.unproject(j, i, np.ones_like(j))

    def post_projective_depth(self, z: np.ndarray) -> np.ndarray:
        """d = far/(far-near) * (1 - near/z): 0 on the near plane, 1 on the far plane."""
        z = np.asarray(z, dtype=np.float64)
        return self.far / (self.far - self.near) * (1.0 - self.near / z)

    def to_dict(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "fov_x": self.fov_x,
            "near": self.near,
            "far": self.far,
            "world_to_view": self.world_to_view.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Camera:
        return cls(
            int(d["width"]),
            int(d["height"]),
            float(d["fov_x"]),
            float(d["near"]),
            float(d["far"]),
            np.asarray(d["world_to_view"], dtype=np.float64),
        )


def _count(mask: np.ndarray) -> int:
    return int(np.count_nonzero(mask))


def _pixels(mask: np.ndarray) -> np.ndarray:
    """Per-pixel reduction of a (H, W[, C]) mask."""
    return mask.any(axis=-1) if mask.ndim == 3 else mask


#: What an :class:`Environment` holds: a distant emitter of the scene, or a probe rendered at a point.
ENVIRONMENT_SOURCES = ("envmap", "constant", "probe")


@dataclasses.dataclass(frozen=True, eq=False)
class Environment:
    """Radiance arriving at a point from every direction, as a lat-long map (module docstring).

    Parameters
    ----------
    radiance : (h, w, 3) float32
        Linear RGB radiance at the nodes, finite and >= 0; h >= 2 (both poles), w >= 2.
    source : str
        ``'envmap'`` or ``'constant'``: the scene's distant emitter, seen from anywhere;
        ``'probe'``: the scene as seen from `position` (a reflection probe).
    position : (3,) float64 or None
        The probe's world position; None for a distant emitter.

    Raises
    ------
    FrameError
        On a bad shape, a NaN, Inf or negative texel, an unknown source, or a probe without a
        finite position (a distant emitter with one).
    """

    radiance: np.ndarray
    source: str = "envmap"
    position: np.ndarray | None = None

    def __post_init__(self):
        try:
            a = np.asarray(self.radiance)
        except (TypeError, ValueError) as e:
            raise FrameError(f"environment.radiance is not an (h, w, 3) array: {e}") from None
        if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 2 or a.shape[1] < 2:
            raise FrameError(f"environment.radiance has shape {a.shape}, expected (h, w, 3) with h, w >= 2")
        a = np.array(a, dtype=np.float32, order="C", copy=True)
        n = a.shape[0] * a.shape[1]
        bad = _count(_pixels(~np.isfinite(a)))
        if bad:
            raise FrameError(f"environment.radiance: {bad} of {n} texels are NaN or Inf")
        bad = _count(_pixels(a < 0))
        if bad:
            raise FrameError(f"environment.radiance: {bad} of {n} texels are negative")
        a.setflags(write=False)
        object.__setattr__(self, "radiance", a)
        if self.source not in ENVIRONMENT_SOURCES:
            raise FrameError(f"environment.source must be one of {', '.join(ENVIRONMENT_SOURCES)}, got {self.source!r}")
        if (self.source == "probe") != (self.position is not None):
            raise FrameError(
                f"environment.position is given exactly for a 'probe', got {self.position!r} for {self.source!r}"
            )
        if self.position is not None:
            p = np.asarray(self.position, dtype=np.float64)
            if p.shape != (3,) or not np.isfinite(p).all():
                raise FrameError(f"environment.position must be a finite 3-vector, got {self.position!r}")
            p.setflags(write=False)
            object.__setattr__(self, "position", p)

    @property
    def shape(self) -> tuple[int, int]:
        return self.radiance.shape[:2]

    @staticmethod
    def node_directions(h: int, w: int) -> np.ndarray:
        """(h, w, 3) float64: the unit world direction of every node of an (h, w) map."""
        theta = np.pi * np.arange(h) / (h - 1)
        phi = 2.0 * np.pi * (np.arange(w) + 0.5) / w
        st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
        return np.stack(np.broadcast_arrays(st * np.sin(phi), ct, -st * np.cos(phi)), axis=-1)


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """One rasterised frame: what a screen-space reflection method may read.

    Parameters
    ----------
    camera : Camera
    color : (H, W, 3) float32
        Radiance towards the camera as the raster pass has it (emission + direct
        light). Finite and >= 0 everywhere (sky pixels hold what the sky shows).
    depth : (H, W) float32
        Linear view z, > 0; ``+inf`` where the primary ray misses (sky).
    normal : (H, W, 3) float32
        Unit view-space shading normal facing the camera on every finite-depth
        pixel; finite (typically 0) on sky pixels, where it is ignored.
    roughness : (H, W) float32
        GGX alpha exactly as Mitsuba's BSDF has it (0 = perfect mirror), in [0, 1].
    specular_albedo : (H, W, 3) float32
        E(x), the directional albedo of the glossy lobe, finite and >= 0.
    reflective : (H, W) bool
        Pixels with a glossy or specular lobe; never True on a sky pixel.
    environment : Environment or None
        The scene's distant emitter (``envmap``, ``constant``) as a map; None without one.
    probe : Environment or None
        A reflection probe of the scene (source ``'probe'``); None where none was rendered.

    Raises
    ------
    FrameError
        On any broken field, naming the field and the count of bad pixels.
    """

    camera: Camera
    color: np.ndarray
    depth: np.ndarray
    normal: np.ndarray
    roughness: np.ndarray
    specular_albedo: np.ndarray
    reflective: np.ndarray
    environment: Environment | None = None
    probe: Environment | None = None

    def __post_init__(self):
        for name, want in (("environment", ("envmap", "constant")), ("probe", ("probe",))):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, Environment) and v.source in want):
                got = v.source if isinstance(v, Environment) else type(v).__name__
                raise FrameError(f"{name} must be None or an Environment of source {' or '.join(want)}, got {got}")
        if not isinstance(self.camera, Camera):
            raise FrameError(f"camera must be a Camera, got {type(self.camera).__name__}")
        H, W = self.camera.height, self.camera.width
        shapes = {
            "color": (H, W, 3),
            "depth": (H, W),
            "normal": (H, W, 3),
            "roughness": (H, W),
            "specular_albedo": (H, W, 3),
            "reflective": (H, W),
        }
        for name, shape in shapes.items():
            try:
                a = np.asarray(getattr(self, name))
            except (TypeError, ValueError) as e:  # ragged nested lists
                raise FrameError(f"{name} is not an array of shape {shape}: {e}") from None
            if a.shape != shape:
                raise FrameError(
                    f"{name} has shape {a.shape}, expected {shape} (camera is {W}x{H}, arrays are (H, W[, C]))"
                )
            if name == "reflective":
                if a.dtype != np.bool_:
                    raise FrameError(f"reflective must be a bool array, got dtype {a.dtype}")
                a = np.array(a, dtype=np.bool_, order="C", copy=True)
            else:
                if not np.issubdtype(a.dtype, np.floating) and not np.issubdtype(a.dtype, np.integer):
                    raise FrameError(f"{name} must be a float array, got dtype {a.dtype}")
                with np.errstate(over="ignore"):
                    a32 = np.array(a, dtype=np.float32, order="C", copy=True)
                # a finite value beyond float32's range would silently become inf (depth: sky)
                wide = np.issubdtype(a.dtype, np.floating) and a.dtype.itemsize > 4
                over = _count(_pixels(np.isfinite(a) & ~np.isfinite(a32))) if wide else 0
                if over:
                    raise FrameError(f"{name}: {over} of {H * W} pixels overflow float32 (|value| > 3.4e38)")
                a = a32
            # the Frame owns its copy: later edits of the caller's array cannot change it
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        self._validate()

    def _validate(self):
        n_px = self.camera.width * self.camera.height

        def fail(field: str, mask: np.ndarray, what: str):
            bad = _count(_pixels(mask))
            if bad:
                raise FrameError(f"{field}: {bad} of {n_px} pixels {what}")

        fail("color", ~np.isfinite(self.color), "are NaN or Inf")
        fail("color", self.color < 0, "are negative")
        fail("depth", np.isnan(self.depth), "are NaN")
        fail("depth", np.isneginf(self.depth), "are -Inf")
        fail("depth", self.depth <= 0, "are <= 0 (depth is linear view z > 0, +inf = sky)")
        geo = np.isfinite(self.depth)
        fail("normal", ~np.isfinite(self.normal), "are NaN or Inf")
        length = np.linalg.norm(self.normal.astype(np.float64), axis=-1)
        fail("normal", geo & (length == 0), "are zero on geometry (finite depth)")
        fail(
            "normal",
            geo & (length > 0) & (np.abs(length - 1) > UNIT_NORMAL_TOLERANCE),
            f"are not unit length (| |n| - 1 | > {UNIT_NORMAL_TOLERANCE})",
        )
        fail("roughness", ~np.isfinite(self.roughness), "are NaN or Inf")
        fail("roughness", (self.roughness < 0) | (self.roughness > 1), "are outside [0, 1]")
        fail("specular_albedo", ~np.isfinite(self.specular_albedo), "are NaN or Inf")
        fail("specular_albedo", self.specular_albedo < 0, "are negative")
        fail("reflective", self.reflective & ~geo, "are marked reflective on sky (depth = +inf)")

    # -- conveniences -------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (self.camera.height, self.camera.width)

    @property
    def sky(self) -> np.ndarray:
        return ~np.isfinite(self.depth)

    def view_positions(self) -> np.ndarray:
        """(H, W, 3) view-space position of every pixel (inf on sky)."""
        with np.errstate(invalid="ignore"):
            return self.camera.pixel_view_dirs() * self.depth[..., None].astype(np.float64)

    def replace(self, **changes) -> Frame:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def max_radiance(self) -> float:
        """The brightest colour value on screen: no reflection may exceed it."""
        return float(self.color.max()) if self.color.size else 0.0


@dataclasses.dataclass
class Reflection:
    """What a screen-space method returns for one Frame.

    Attributes
    ----------
    radiance : (H, W, 3) float32
        Incident radiance averaged over the glossy lobe, as found on screen
        (0 where nothing was found). Scored as ``specular_albedo * radiance``.
    coverage : (H, W) float32 in [0, 1]
        How much of the lobe was found on screen (0 = miss).
    timings_ms : dict[str, float]
        Execution time per pass (from Dr.Jit's kernel history), milliseconds.
    diagnostics : dict[str, Any]
        Per-pixel arrays (iterations, path taken) and scalars (passes run).
    """

    radiance: np.ndarray
    coverage: np.ndarray
    timings_ms: dict[str, float] = dataclasses.field(default_factory=dict)
    diagnostics: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def total_ms(self) -> float:
        return float(sum(self.timings_ms.values()))
