"""The Mitsuba peer of the bench: the same reflection rays the methods trace, cast by Mitsuba's
own ray tracer against the scene the Frame came from (``ssct-harness bench``, docs/performance.md).

The suite (:mod:`harness.suites.bench`) times it beside the methods; only this stage imports Mitsuba.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

__all__ = ["mitsuba_scene_of", "PeerTimer"]


def mitsuba_scene_of(analytic) -> object:
    """The analytic rectangles as a Mitsuba scene (for the peer ray cast of synthetic frames)."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    d = {"type": "scene"}
    for k, r in enumerate(analytic.rects):
        u, v, c = (np.asarray(a, dtype=np.float64) for a in (r.u, r.v, r.center))
        n = np.cross(u, v)
        a, b = (min(float(h), 1e4) for h in r.half)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u * a, v * b, n, c
        d[f"rect{k}"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist())}
    return mi.load_dict(d)


class PeerTimer:
    """Mitsuba's ray cast of the given world-space rays against `mi_scene`, warm.

    Each run: ``scene.ray_intersect`` and ``dr.eval`` of the hit distance, point and normal;
    the kernel history gives the execution time (as for the methods), the wall clock the rest."""

    def __init__(self, mi_scene, origins: np.ndarray, directions: np.ndarray):
        import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
        import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

        self.mi_scene, self.n = mi_scene, int(origins.shape[0])
        self.ms, self.walls, self.first, self.hits = [], [], None, 0
        if self.n:
            o = mi.Point3f(*(mi.Float(np.ascontiguousarray(origins[:, k], dtype=np.float32)) for k in range(3)))
            d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(directions[:, k], dtype=np.float32)) for k in range(3)))
            self.ray = mi.Ray3f(o, d)
            dr.eval(self.ray)

    def _once(self):
        import drjit as dr  # deferred: drjit loads with mitsuba, at the first render

        dr.set_flag(dr.JitFlag.KernelHistory, True)
        dr.sync_thread()
        dr.kernel_history()
        t0 = time.perf_counter()
        si = self.mi_scene.ray_intersect(self.ray)
        valid = si.is_valid()
        dr.eval(si.t, si.p, si.n, valid)
        dr.sync_thread()
        wall = (time.perf_counter() - t0) * 1e3
        hist = dr.kernel_history()
        ex = sum(h.get("execution_time", 0.0) for h in hist)
        comp = sum(h.get("backend_time", 0.0) + h.get("codegen_time", 0.0) for h in hist)
        self.hits = int(dr.count(valid)[0])
        return ex, wall, comp

    def warm(self) -> None:
        if self.n:
            ex, wall, comp = self._once()
            self.first = {"ms": ex, "wall_ms": wall, "compile_ms": comp}

    def repeat(self) -> None:
        if self.n:
            ex, wall, _ = self._once()
            self.ms.append(ex)
            self.walls.append(wall)

    def result(self) -> dict:
        """rays, hits, the first (compiling) run, the timed runs' median, min and max ms (kernel
        execution) and their median wall ms, and every timed run's ms."""
        if not self.n or not self.ms:
            return {
                "rays": self.n,
                "hits": 0,
                "median_ms": 0.0,
                "min_ms": 0.0,
                "max_ms": 0.0,
                "wall_median_ms": 0.0,
                "runs_ms": [],
            }
        return {
            "rays": self.n,
            "hits": self.hits,
            "first_run": self.first,
            "median_ms": float(statistics.median(self.ms)),
            "min_ms": float(min(self.ms)),
            "max_ms": float(max(self.ms)),
            "wall_median_ms": float(statistics.median(self.walls)),
            "runs_ms": self.ms,
        }
