"""Analytic Frames built without Mitsuba: scenes of axis-aligned rectangles,
ray cast exactly in numpy, so the true mirror hit of every pixel is known.

Used by the tests (methods must find the exact hit pixel) and by the stability
suite (stiff cases: grazing views, mirrors facing the camera, sky, huge depth
ranges). All geometry is given in view space (+x right, +y up, +z forward).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ssct.frame import Camera, Frame

__all__ = ["Rect", "AnalyticScene", "look_at", "floor_and_wall", "looking_down", "roughness_halves"]


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World-to-view matrix of a camera at `eye` looking at `target` (+x right, +y up, +z forward)."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(up, f)  # left-handed view space: right = up x forward
    r /= np.linalg.norm(r)
    u = np.cross(f, r)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclasses.dataclass(frozen=True)
class Rect:
    """A rectangle in world space: ``center + a*u + b*v`` with ``|a| <= half[0]``,
    ``|b| <= half[1]`` (inf = unbounded); u and v are orthonormal.

    ``color`` is an RGB radiance or a callable ``(world points (N, 3)) -> (N, 3)``;
    ``roughness`` is GGX alpha; ``albedo`` the directional albedo of its lobe.
    """

    center: tuple
    u: tuple
    v: tuple
    half: tuple = (np.inf, np.inf)
    color: object = (0.5, 0.5, 0.5)
    reflective: bool = False
    roughness: float = 0.0
    albedo: float = 1.0

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.u, self.v)
        return n / np.linalg.norm(n)

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter t of the hit (inf on a miss); o, d are (N, 3).
        o + d*t on the plane  =>  t = n.(c - o) / n.d"""
        n, c = self.normal, np.asarray(self.center, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((c - o) @ n) / (d @ n)
        t_min = 1e-6 * (1.0 + np.linalg.norm(o, axis=1))  # no self hit on the origin's own plane
        t = np.where(np.isfinite(t) & (t > t_min), t, np.inf)
        p = o + d * np.where(np.isfinite(t), t, 0.0)[:, None] - c
        inside = (np.abs(p @ np.asarray(self.u)) <= self.half[0]) & (np.abs(p @ np.asarray(self.v)) <= self.half[1])
        return np.where(inside, t, np.inf)

    def radiance(self, p: np.ndarray) -> np.ndarray:
        if callable(self.color):
            return np.asarray(self.color(p), dtype=np.float64)
        return np.broadcast_to(np.asarray(self.color, dtype=np.float64), p.shape).copy()


@dataclasses.dataclass(frozen=True)
class AnalyticScene:
    camera: Camera
    rects: tuple

    @property
    def view_to_world(self) -> np.ndarray:
        return np.linalg.inv(self.camera.world_to_view)

    def cast(self, o: np.ndarray, d: np.ndarray):
        """Nearest hit of world-space rays (N, 3): (t, index of the rect or -1)."""
        ts = np.stack([r.intersect(o, d) for r in self.rects], axis=0)
        idx = np.argmin(ts, axis=0)
        t = ts[idx, np.arange(len(idx))]
        return t, np.where(np.isfinite(t), idx, -1)

    def frame(self) -> Frame:
        """The exact pixel-centre G-buffer of the scene."""
        cam = self.camera
        H, W = cam.height, cam.width
        M = self.view_to_world
        dv = cam.pixel_view_dirs().reshape(-1, 3)  # z = 1: t along dv is the view depth
        d = dv @ M[:3, :3].T
        o = np.broadcast_to(M[:3, 3], d.shape)
        t, idx = self.cast(o, d)
        hit = idx >= 0
        p = o + d * np.where(hit, t, 0.0)[:, None]
        color, normal = np.zeros((H * W, 3)), np.zeros((H * W, 3))
        rough, albedo, refl = np.zeros(H * W), np.zeros((H * W, 3)), np.zeros(H * W, bool)
        for k, r in enumerate(self.rects):
            m = idx == k
            if not m.any():
                continue
            color[m] = r.radiance(p[m])
            nv = cam.world_to_view[:3, :3] @ r.normal
            normal[m] = np.where((dv[m] @ nv)[:, None] > 0, -nv, nv)  # face the camera
            rough[m] = r.roughness
            albedo[m] = r.albedo if r.reflective else 0.0
            refl[m] = r.reflective
        depth = np.where(hit, t, np.inf)
        return Frame(
            cam,
            color.reshape(H, W, 3),
            depth.reshape(H, W),
            normal.reshape(H, W, 3),
            rough.reshape(H, W),
            albedo.reshape(H, W, 3),
            refl.reshape(H, W),
        )

    def mirror_hits(self, frame: Frame):
        """Where every pixel's mirror ray hits the scene.

        Returns (hit_px (H, W, 2), visible (H, W), hit_z (H, W)): hit_px is NaN
        where the ray hits nothing; visible means the hit lies in front of the
        near plane, inside the image, and is the first surface along its own
        camera ray (not occluded)."""
        cam = self.camera
        H, W = frame.shape
        M = self.view_to_world
        p = frame.view_positions().reshape(-1, 3)
        n = frame.normal.reshape(-1, 3).astype(np.float64)
        geo = np.isfinite(p[:, 2])
        p = np.where(geo[:, None], p, 0.0)
        v = p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-30)
        r = v - 2.0 * (v * n).sum(1, keepdims=True) * n
        t, idx = self.cast(p @ M[:3, :3].T + M[:3, 3], r @ M[:3, :3].T)
        hit = geo & (idx >= 0)
        q = p + r * np.where(hit, t, 0.0)[:, None]  # view space
        px = np.full((H * W, 2), np.nan)
        px[hit] = cam.project(q[hit])
        inside = hit & (q[:, 2] > cam.near) & (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
        vis = np.zeros(H * W, bool)
        if inside.any():
            qd = q[inside] / q[inside, 2:3]
            t2, _ = self.cast(np.broadcast_to(M[:3, 3], qd.shape), qd @ M[:3, :3].T)
            vis[inside] = np.abs(t2 - q[inside, 2]) <= 1e-6 * q[inside, 2] + 1e-9
        return px.reshape(H, W, 2), vis.reshape(H, W), np.where(hit, q[:, 2], np.nan).reshape(H, W)


def _stripes(p: np.ndarray) -> np.ndarray:
    """A wall pattern whose colour identifies the position: red ramps with x, green with y."""
    r = 0.5 + 0.5 * np.sin(3.0 * p[:, 0])
    g = 0.5 + 0.5 * np.cos(2.0 * p[:, 1])
    return np.stack([r, g, np.full_like(r, 0.3)], axis=1)


def _checker(p: np.ndarray) -> np.ndarray:
    c = ((np.floor(p[:, 0] * 2) + np.floor(p[:, 2] * 2)) % 2)[:, None]
    return 0.1 + 0.6 * c * np.ones((1, 3))


X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def floor_and_wall(
    width=64,
    height=48,
    fov_x=60.0,
    roughness=0.0,
    wall_z=6.0,
    eye=(0.0, 1.0, 0.0),
    target=(0.0, 0.6, 4.0),
    near=0.1,
    far=100.0,
) -> AnalyticScene:
    """A mirror floor (y = 0) in front of a patterned wall (z = wall_z facing
    -z); the camera looks along +z, slightly down. Floor rays reflect upwards
    and away from the camera onto the wall."""
    cam = Camera(width, height, fov_x, near, far, look_at(eye, target))
    return AnalyticScene(
        cam,
        (
            Rect((0, 0, wall_z / 2), X, Z, (50, wall_z / 2), color=_checker, reflective=True, roughness=roughness),
            Rect((0, 25, wall_z), X, Y, (50, 25), color=_stripes),
        ),
    )


def looking_down(
    width=64, height=48, fov_x=70.0, roughness=0.0, tilt_deg=40.0, wall_z=3.0, box_z=1.6, near=0.1, far=100.0
) -> AnalyticScene:
    """The paper's Fig. 2 set-up: the camera (2 units high) looks down at a
    mirror floor with a patterned box standing on it (front face at z = box_z)
    in front of a patterned wall. Floor pixels just in front of the box see
    rays that reflect up towards the camera's image plane (camera-facing in
    view space) and hit the box's front face, which is on screen: only a
    method that traces camera-facing rays finds those."""
    eye = np.array([0.0, 2.0, 0.0])
    t = np.radians(tilt_deg)
    cam = Camera(width, height, fov_x, near, far, look_at(eye, eye + [0.0, -np.sin(t), np.cos(t)]))
    return AnalyticScene(
        cam,
        (
            Rect((0, 0, wall_z / 2), X, Z, (50, wall_z / 2 + 10), color=_checker, reflective=True, roughness=roughness),
            Rect((0, 25, wall_z), X, Y, (50, 25), color=_stripes),
            Rect((0, 0.5, box_z), X, Y, (0.5, 0.5), color=_stripes),
            Rect((0, 1.0, box_z + 0.4), X, Z, (0.5, 0.4), color=(0.9, 0.8, 0.2)),
        ),
    )


def roughness_halves(frame: Frame, left: float, right: float, seam: int | None = None) -> Frame:
    """``frame`` with two roughnesses: its reflective pixels get GGX alpha ``left`` in the columns
    before ``seam`` (default W // 2) and ``right`` from it on, everything else as it was. Scored
    beside the uniform frames of ``left`` and ``right`` (same geometry and colour), it shows
    whether a method reads a neighbour's lobe across a roughness seam (tests/test_materials.py,
    the stability suite's ``roughness_seam``)."""
    H, W = frame.shape
    seam = W // 2 if seam is None else int(seam)
    if not 0 < seam < W:
        raise ValueError(f"seam must be a column in (0, {W}), got {seam}")
    rough = np.array(frame.roughness, dtype=np.float32)
    cols = np.broadcast_to(np.arange(W)[None, :] < seam, (H, W))
    rough = np.where(frame.reflective, np.where(cols, left, right), rough).astype(np.float32)
    return Frame(frame.camera, frame.color, frame.depth, frame.normal, rough, frame.specular_albedo, frame.reflective)
