"""``courtyard``: an open courtyard under a sky, seen across its glossy paving.

A square of glossy paving (roughplastic, GGX alpha = roughness, a checker of two dark stones)
is closed on two sides by low glossy walls (roughplastic), with two tall pillars and a bench on
it; the other two sides and the sky are open. An envmap emitter lights it: a sky made in code
(blue at the zenith, a bright haze at the horizon, three soft clouds, a dark ground below the
horizon; no file, no licence), with a sun (directional light). The camera stands at eye height,
looking down across the paving towards the walls' corner: the paving reflects the walls and
pillars on screen and the sky, off screen or behind them, so most glossy pixels have part of
their lobe leave the scene.
"""

from __future__ import annotations

import numpy as np

from .base import Scene, box, checker, diffuse, directional_light, glossy_plastic, perspective, rectangle, scene_dict

#: Nodes (rows, columns) of the sky map.
SKY_SHAPE = (64, 128)
HALF = 4.0  # the paving spans x, z in [-4, 4]
WALL_H = 1.2


def sky(h: int = SKY_SHAPE[0], w: int = SKY_SHAPE[1]) -> np.ndarray:
    """(h, w, 3) float32 radiance of the sky on Mitsuba's envmap nodes (row i at theta = pi i /
    (h - 1) from +y, column j at phi = 2 pi (j + 1/2) / w): a zenith-to-horizon gradient, a haze
    band at the horizon, three soft clouds and a dark ground below the horizon. Smooth (no
    feature smaller than a few nodes), so every lobe sees it converge quickly."""
    theta = np.pi * np.arange(h) / (h - 1)
    phi = 2.0 * np.pi * (np.arange(w) + 0.5) / w
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.sin(phi), ct, -st * np.cos(phi)), axis=-1)
    up = np.clip(d[..., 1], 0.0, 1.0)[..., None]
    zenith, horizon = np.array([0.20, 0.38, 0.85]), np.array([1.10, 1.05, 0.98])
    out = horizon + (zenith - horizon) * up**0.6
    out = out + 0.8 * np.exp(-((d[..., 1] / 0.08) ** 2))[..., None] * np.array([1.0, 0.92, 0.8])
    for c, width, gain in (
        ((0.5, 0.45, 0.74), 0.06, 1.6),
        ((-0.6, 0.5, 0.62), 0.04, 1.2),
        ((0.1, 0.8, -0.59), 0.08, 1.0),
    ):
        c = np.asarray(c) / np.linalg.norm(c)
        out = out + gain * np.exp(-np.sum((d - c) ** 2, axis=-1) / width)[..., None]
    ground = np.array([0.16, 0.14, 0.12])
    below = (d[..., 1] < 0)[..., None]
    blend = np.clip(-d[..., 1] / 0.05, 0.0, 1.0)[..., None]
    out = np.where(below, out * (1 - blend) + ground * blend, out)
    return out.astype(np.float32)


def build(width: int, height: int, roughness: float) -> dict:
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    wall = glossy_plastic(roughness, [0.70, 0.62, 0.52])
    pave = glossy_plastic(roughness, checker([0.16, 0.15, 0.14], [0.05, 0.05, 0.06], 8, 8))
    objs = {
        "paving": rectangle([0, 0, 0], "+y", [2 * HALF, 2 * HALF], pave),
        "back_wall": box([0, WALL_H / 2, HALF + 0.15], [2 * HALF + 0.3, WALL_H, 0.3], wall),
        "left_wall": box([HALF + 0.15, WALL_H / 2, HALF / 2], [0.3, WALL_H, HALF], wall),
        "pillar_a": box([-1.2, 1.5, 1.6], [0.4, 3.0, 0.4], diffuse([0.75, 0.74, 0.7])),
        "pillar_b": box([1.6, 1.5, 0.4], [0.4, 3.0, 0.4], diffuse([0.55, 0.3, 0.22])),
        "bench": box([0.2, 0.25, 2.6], [1.8, 0.5, 0.5], diffuse([0.3, 0.45, 0.6]), rotate_y=8),
        "sky": {"type": "envmap", "bitmap": mi.Bitmap(sky())},
        "sun": directional_light([-0.35, -0.8, 0.48], [2.6, 2.45, 2.2]),
    }
    eye, target = [-1.0, 1.6, -4.6], [0.6, 0.5, 2.0]
    return scene_dict(width, height, perspective(width, height, eye, target, fov=70, far=100), objs)


SCENE = Scene("courtyard", __doc__.split("\n\n", 1)[1].strip().replace("\n", " "), build)
