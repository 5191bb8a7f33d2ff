"""The scene's distant emitter as the Frame's :class:`~ssct.frame.Environment`, and the probe
that Mitsuba renders where a scene has none.

:func:`environment_of` reads ``scene.environment()`` (an ``envmap`` or ``constant`` emitter)
by evaluating it along the nodes of a lat-long map (:mod:`ssct.frame`'s convention, which is
Mitsuba's ``envmap``'s: at the map's own resolution the nodes are its texels, to float rounding;
a rotated map is read at twice the resolution), so the map is in world directions whatever the
emitter's ``to_world`` and ``scale``. Within half a texel of the seam (u = 0) Mitsuba blends
towards the mean of the first and last columns where the map wraps; there the two differ.

:func:`render_probe` renders the radiance arriving at one point from every direction with
Mitsuba's ``path`` integrator: a reflection probe, as an engine bakes one.
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from harness.errors import HarnessError
from ssct.frame import Environment

__all__ = ["CONSTANT_SHAPE", "PROBE_SHAPE", "PROBE_SPP", "PROBE_MAX_DEPTH", "environment_of", "render_probe"]

#: Nodes of the map of a ``constant`` emitter (any size holds a constant).
CONSTANT_SHAPE = (3, 4)
#: Nodes (h, w) of a rendered probe, samples per node and path depth.
PROBE_SHAPE = (65, 128)
PROBE_SPP = 64
PROBE_MAX_DEPTH = 6


def _eval_env(env, d: np.ndarray) -> np.ndarray:
    """The emitter's radiance towards (..., 3) world directions `d` (float32 (..., 3))."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    flat = d.reshape(-1, 3)
    si = dr.zeros(mi.SurfaceInteraction3f, flat.shape[0])
    si.wi = -mi.Vector3f(*(flat[:, k].astype(np.float32) for k in range(3)))
    val = env.eval(si)
    cols = [np.broadcast_to(np.array(val[k], dtype=np.float32), flat.shape[:1]) for k in range(3)]
    return np.stack(cols, axis=-1).reshape(d.shape)  # a constant evaluates to one value


def environment_of(mi_scene) -> Environment | None:
    """The scene's distant emitter as an Environment (None without one). An ``envmap`` is read
    at its own resolution; a ``constant`` at :data:`CONSTANT_SHAPE`. HarnessError naming the
    emitter for any other kind of distant emitter."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    env = mi_scene.environment()
    if env is None:
        return None
    kind = type(env).__name__
    params = mi.traverse(env)
    if "data" in params:  # envmap: rows x (columns + periodic padding) x channels
        h, w_padded = np.array(params["data"]).shape[:2]
        shape, source = (h, w_padded - 2), "envmap"
        if not np.allclose(np.asarray(params["to_world"].matrix, dtype=np.float64).reshape(4, 4), np.eye(4)):
            shape = (2 * h - 1, 2 * shape[1])  # rotated: nodes between the texels too
    elif any(k.startswith("radiance") for k in params.keys()):
        shape, source = CONSTANT_SHAPE, "constant"
    else:
        raise HarnessError(f"the scene's environment emitter {kind} ({env}) is neither an envmap nor a constant")
    radiance = _eval_env(env, Environment.node_directions(*shape))
    return Environment(radiance, source)


def render_probe(
    mi_scene, position, spp: int = PROBE_SPP, seed: int = 0, shape: tuple[int, int] = PROBE_SHAPE
) -> Environment:
    """The radiance arriving at the world point `position` from every node direction of a
    lat-long map of `shape`, path traced (``path``, max_depth :data:`PROBE_MAX_DEPTH`, `spp`
    independent samples per node, the direction jittered inside its node's cell)."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    p = np.asarray(position, dtype=np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise HarnessError(f"the probe position must be three finite numbers x,y,z, got {position!r}")
    h, w = shape
    n = h * w * spp  # one lane per sample: one wavefront, one kernel
    integ = mi.load_dict({"type": "path", "max_depth": PROBE_MAX_DEPTH})
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    node = np.arange(n) // spp
    i, j = node // w, node % w
    jitter = np.array(sampler.next_2d(), dtype=np.float64).reshape(2, n)
    theta = np.pi * np.clip(i + jitter[1] - 0.5, 0, h - 1) / (h - 1)
    phi = 2.0 * np.pi * (j + jitter[0]) / w
    d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], -1)
    o = mi.Point3f(*(np.full(n, v, np.float32) for v in p))
    ray = mi.Ray3f(o, mi.Vector3f(*(d[:, k].astype(np.float32) for k in range(3))))
    L, _valid, _aovs = integ.sample(mi_scene, sampler, ray)
    acc = np.stack([np.array(L[k], dtype=np.float64) for k in range(3)], axis=-1).reshape(h * w, spp, 3).sum(1)
    radiance = (acc / spp).astype(np.float32)  # the Environment refuses a NaN or Inf texel
    return Environment(radiance.reshape(h, w, 3), "probe", p)
