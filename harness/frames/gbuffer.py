"""Mitsuba -> ssct.Frame: the G-buffer a rasterizer would have produced.

Geometry comes from one ray per **exact pixel centre** (cast here, no film,
no filter, no jitter): view-space depth z, view-space shading normal flipped
to face the camera, GGX alpha and Schlick F0 read from the BSDF at the hit,
``reflective`` where that BSDF has a glossy or delta reflection lobe. Sky
pixels: depth +inf, normal 0, reflective False. The scene's distant emitter, if any, is the
Frame's ``environment`` (:func:`harness.frames.environment.environment_of`).

The colour buffer is Mitsuba's ``direct`` integrator (emission + direct
light) through the scene's film, which must use a box filter so a pixel's
value is the average over its own area. ``specular_albedo`` is the
``ssr_reflection`` integrator in ``white`` mode at the pixel centres.

Camera: ``Camera(W, H, x_fov, near, far, diag(-1, 1, 1, 1) @ inv(camera_to_world))``
(Mitsuba's camera space has +x to the image left; view space has +x right).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import drjit as dr
import numpy as np

from harness.errors import HarnessError
from harness.frames.environment import environment_of
from harness.frames.integrators import film_size, make_integrator, pixel_centre_rays, render_pixel_centres
from ssct.frame import Camera, Environment, Frame

__all__ = [
    "MitsubaGBuffer",
    "camera_of",
    "trace_gbuffer",
    "render_color",
    "render_specular_albedo",
    "render_frame",
    "DEFAULT_COLOR_SPP",
]

log = logging.getLogger(__name__)

#: Bump when the G-buffer's definition changes (part of every cache key).
GBUFFER_VERSION = "gbuffer-1"
#: spp of the colour buffer (``direct``, box filter): soft shadows smooth at 320x180 in every scene here.
DEFAULT_COLOR_SPP = 256


@dataclasses.dataclass(frozen=True, eq=False)
class MitsubaGBuffer:
    """Pixel-centre G-buffer traced by Mitsuba (the Frame's geometry before assembly; not the
    kernels' :class:`ssct.buffers.GBuffer`, the Dr.Jit arrays they read). ``position`` is the world-space hit (NaN on sky), ``shape`` the
    id of the hit shape ('' on sky), ``f0`` the Schlick F0 of the reflection lobe (0 where
    unknown, e.g. principled)."""

    camera: Camera
    depth: np.ndarray
    normal: np.ndarray
    roughness: np.ndarray
    reflective: np.ndarray
    f0: np.ndarray
    position: np.ndarray
    shape: np.ndarray
    environment: Environment | None = None  #: the scene's distant emitter (harness.frames.environment)


def _np3(v) -> np.ndarray:
    return np.stack(
        [
            np.asarray(v.x.numpy(), dtype=np.float64),
            np.asarray(v.y.numpy(), dtype=np.float64),
            np.asarray(v.z.numpy(), dtype=np.float64),
        ],
        axis=1,
    )


def camera_of(sensor) -> Camera:
    """The Frame camera of a Mitsuba perspective sensor."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    if sensor.class_name() != "PerspectiveCamera":
        raise HarnessError(f"the sensor is a {sensor.class_name()}; only 'perspective' sensors are supported")
    params = mi.traverse(sensor)
    for k in ("principal_point_offset_x", "principal_point_offset_y"):
        if k in params and abs(float(np.asarray(params[k]).ravel()[0])) > 0:
            raise HarnessError(f"the sensor has a nonzero {k}; off-centre projections are not supported")
    fov_x = float(np.asarray(params["x_fov"]).ravel()[0])
    W, H = film_size(sensor)
    M = np.asarray(sensor.world_transform().matrix, dtype=np.float64).reshape(4, 4)
    V = np.diag([-1.0, 1.0, 1.0, 1.0]) @ np.linalg.inv(M)
    return Camera(W, H, fov_x, float(sensor.near_clip()), float(sensor.far_clip()), V)


def _attr1(b, name, si, m):
    return b.eval_attribute_1(name, si, m)


def _alpha_of(b, si, m):
    """GGX alpha of the BSDF's reflection lobe as Mitsuba has it (0 for smooth BSDFs)."""
    if b.has_attribute("alpha"):
        return _attr1(b, "alpha", si, m)
    if b.has_attribute("alpha_u") and b.has_attribute("alpha_v"):
        return dr.sqrt(_attr1(b, "alpha_u", si, m) * _attr1(b, "alpha_v", si, m))
    if b.has_attribute("roughness"):  # principled: alpha = roughness^2
        r = _attr1(b, "roughness", si, m)
        return r * r
    return None


def _scalar_param(b, suffix: str):
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    for k, v in mi.traverse(b).items():
        if k == suffix or k.endswith("." + suffix):
            try:
                return float(np.asarray(v).ravel()[0])
            except Exception:
                return None
    return None


def _f0_of(b, si, m):
    """Schlick F0 of the reflection lobe: conductors from (eta, k), dielectric coatings from eta."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    if b.has_attribute("k") and b.has_attribute("eta"):
        eta, k = b.eval_attribute_3("eta", si, m), b.eval_attribute_3("k", si, m)
        f0 = ((eta - 1) ** 2 + k**2) / ((eta + 1) ** 2 + k**2)
    elif b.has_attribute("eta") or _scalar_param(b, "eta") is not None:
        e = _scalar_param(b, "eta")
        e = mi.Float(e) if e is not None and e > 0 else _attr1(b, "eta", si, m)
        f0 = mi.Color3f(((e - 1) / (e + 1)) ** 2)
    else:
        return None
    if b.has_attribute("specular_reflectance"):
        f0 = f0 * b.eval_attribute_3("specular_reflectance", si, m)
    return f0


def trace_gbuffer(mi_scene) -> MitsubaGBuffer:
    """Cast one ray through every pixel centre of the scene's first sensor."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    sensor = mi_scene.sensors()[0]
    cam = camera_of(sensor)
    W, H = cam.width, cam.height
    P = W * H
    ray = pixel_centre_rays(sensor, dr.arange(mi.UInt32, P), W, H)
    si = mi_scene.ray_intersect(ray)
    valid = si.is_valid()
    bsdf = si.bsdf(ray)
    lobes = int(mi.BSDFFlags.GlossyReflection) | int(mi.BSDFFlags.DeltaReflection)
    reflective = valid & ((bsdf.flags() & lobes) != 0)

    alpha = dr.zeros(mi.Float, P)
    f0 = dr.zeros(mi.Color3f, P)
    sid = dr.reinterpret_array(mi.UInt32, si.shape)
    reg = dr.reinterpret_array(mi.UInt32, mi_scene.shapes_dr()).numpy()
    names = {}
    for shape, s in zip(mi_scene.shapes(), reg):
        names[int(s)] = shape.id()
        b = shape.bsdf()
        if b is None:
            continue
        m = valid & (sid == int(s))
        a = _alpha_of(b, si, m)
        if a is not None:
            alpha[m] = a
        f = _f0_of(b, si, m)
        if f is not None:
            f0[m] = f
    dr.eval(si.p, si.sh_frame.n, alpha, f0, reflective, sid)

    hit = np.asarray(valid.numpy(), dtype=bool)
    p_w = _np3(si.p)
    n_w = _np3(si.sh_frame.n)
    V = cam.world_to_view
    p_v = p_w @ V[:3, :3].T + V[:3, 3]
    n_v = n_w @ V[:3, :3].T  # V's 3x3 is orthogonal (a rotation times a mirror)
    n_v = np.where((np.sum(n_v * p_v, axis=1) > 0)[:, None], -n_v, n_v)  # face the camera
    with np.errstate(invalid="ignore", divide="ignore"):
        n_v = n_v / np.linalg.norm(n_v, axis=1, keepdims=True)
    depth = np.where(hit, p_v[:, 2], np.inf)
    normal = np.where(hit[:, None] & np.isfinite(n_v), n_v, 0.0)
    rough = np.clip(np.nan_to_num(np.asarray(alpha.numpy(), dtype=np.float64)), 0.0, 1.0) * hit
    refl = np.asarray(reflective.numpy(), dtype=bool) & hit
    f0n = np.nan_to_num(_np3(f0)) * hit[:, None]
    sids = np.asarray(sid.numpy())
    shape = np.array([names.get(int(s), "") if h else "" for s, h in zip(sids, hit)], dtype=object)
    bad = hit & ~(depth > 0)
    if bad.any():
        raise HarnessError(f"{int(bad.sum())} pixel-centre hits lie behind the camera plane (z <= 0)")
    r = lambda a, *c: a.reshape(H, W, *c)
    return MitsubaGBuffer(
        cam,
        r(depth.astype(np.float32)),
        r(normal.astype(np.float32), 3),
        r(rough.astype(np.float32)),
        r(refl),
        r(f0n.astype(np.float32), 3),
        r(np.where(hit[:, None], p_w, np.nan), 3),
        r(shape),
        environment_of(mi_scene),
    )


def render_color(mi_scene, spp: int = DEFAULT_COLOR_SPP, seed: int = 0, *, sanitize: bool = True) -> np.ndarray:
    """The colour buffer: ``direct`` (emission + direct light) through the film (box filter).
    ``sanitize``: set non-finite or negative values to 0 with a warning (the references pass
    False and refuse such a buffer instead)."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    img = mi.render(mi_scene, integrator=mi.load_dict({"type": "direct"}), spp=int(spp), seed=int(seed))
    a = np.array(img, dtype=np.float32)[..., :3]
    bad = ~np.isfinite(a) | (a < 0)
    if bad.any() and sanitize:
        log.warning("colour buffer: %d non-finite or negative values set to 0", int(bad.sum()))
        a = np.where(bad, 0.0, a).astype(np.float32)
    return a


def render_specular_albedo(mi_scene, spp: int, seed: int = 0, progress=None) -> np.ndarray:
    """E(x) at the pixel centres: the reflection lobe under white, uniform incident radiance."""
    return render_pixel_centres(mi_scene, make_integrator("white"), spp, seed, progress=progress)


def render_frame(
    mi_scene,
    *,
    color_spp: int = DEFAULT_COLOR_SPP,
    albedo_spp: int = 256,
    seed: int = 0,
    timings: dict | None = None,
    gbuffer: MitsubaGBuffer | None = None,
) -> Frame:
    """Render the Frame of a loaded Mitsuba scene (first sensor).

    ``timings`` (optional dict) receives seconds per part: gbuffer, color, specular_albedo.
    ``gbuffer`` may be passed in when it was traced already.
    """
    t = timings if timings is not None else {}
    t0 = time.perf_counter()
    g = gbuffer if gbuffer is not None else trace_gbuffer(mi_scene)
    t["gbuffer"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    color = render_color(mi_scene, color_spp, seed)
    t["color"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    albedo = render_specular_albedo(mi_scene, albedo_spp, seed)
    t["specular_albedo"] = time.perf_counter() - t0
    return frame_from(g, color, albedo)


def frame_from(g: MitsubaGBuffer, color: np.ndarray, specular_albedo: np.ndarray) -> Frame:
    """Assemble a Frame (specular albedo is zeroed off the reflective pixels)."""
    albedo = np.where(g.reflective[..., None], np.maximum(np.nan_to_num(specular_albedo), 0.0), 0.0)
    return Frame(
        g.camera, color, g.depth, g.normal, g.roughness, albedo.astype(np.float32), g.reflective, g.environment
    )
