"""The paper's Table 1 on this machine: the effect's run time per method, resolution and roughness.

What is timed
-------------
The effect alone, as in the paper (Hermanns et al., Table 1: "GPU, ms for the
effect alone, scene excluded"): each method turns a Frame that already exists
into a Reflection. The Frame is an input, rendered once per (resolution,
roughness) with Mitsuba (:func:`harness.frames.gbuffer.trace_gbuffer` plus a
low-spp ``direct`` colour buffer; no references are needed) or built
analytically (``synthetic:<name>``, :mod:`harness.frames.synthetic`).

Per run two clocks are kept:

* ``ms`` (the headline, ``median_ms``/``min_ms``/``max_ms``): the sum over the
  method's passes of the kernel execution times Dr.Jit's kernel history
  reports (``Reflection.timings_ms``; every launch inside a pass, JIT kernels
  and Dr.Jit's own memset/compress/reduce launches). It is the nearest thing
  on the CPU to the paper's GPU timer queries;
* ``wall_ms``: the wall clock around the whole call, which adds what a
  real-time engine would not pay per frame (numpy <-> Dr.Jit transfers of the
  G-buffer and the result, Python tracing of the kernels, kernel-cache lookups).

The first run of every method at every resolution compiles its kernels (the
resolution is baked into them); it is reported apart (``first_run``: its wall
time and the compile time from ``diagnostics['compile_ms']``) and never enters
the statistics. Then ``repeats`` rounds are taken; each round visits every
(resolution, roughness) cell and runs every method once there (the orders
rotate from round to round), so a slow spell of a shared machine hits every
method and every resolution alike; medians, minima and maxima are reported.
All Frames are rendered first and stay in memory for the whole run.

The peer
--------
In the same run, Mitsuba casts the same reflection rays against the real
scene: one ray per reflective pixel (mirror direction, 1 spp), intersection
only (``scene.ray_intersect`` with the hit distance, point and normal
evaluated), timed warm from the kernel history in the same way. It is what a
ray tracer pays for the visibility query alone that screen space answers
from the depth buffer.
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import os
import statistics
import time
from collections.abc import Callable

import drjit as dr
import numpy as np

from harness.errors import HarnessError
from harness.frames.backend import init_backend, versions
from harness.frames.gbuffer import frame_from, render_color, trace_gbuffer
from harness.frames.peer import PeerTimer, mitsuba_scene_of
from harness.io.jsonable import jsonable
from harness.io.method_names import family
from harness.scoring.compare import load_average, settings_dict, work_counts
from harness.scoring.plugins import get_methods
from harness.scoring.timing import check_timings, cpu_model
from harness.suites.bench_targets import targets
from scenes import get_scene
from ssct import METHODS
from ssct.output import tile_order

__all__ = [
    "PAPER_CITATION",
    "PAPER_TABLE1",
    "DEFAULT_RESOLUTIONS",
    "DEFAULT_ROUGHNESS",
    "DEFAULT_METHODS",
    "BENCH_COLOR_SPP",
    "BenchConfig",
    "BenchFrame",
    "load_frame",
    "reflected_rays",
    "time_method_runs",
    "MethodTimer",
    "run_bench",
    "paper_ms",
    "scaling_fits",
]

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# The paper's numbers: the one place they live.

PAPER_CITATION = (
    'L. Hermanns, T. Franke, A. Kuijper: "Screen Space Cone Tracing for Glossy Reflections", '
    "Table 1 (GPU, ms for the effect alone, scene excluded; a 2014 GPU)"
)

#: (width, height, roughness) -> {method: ms}, Table 1 of the paper (the one place they live).
PAPER_TABLE1: dict[tuple[int, int, float], dict[str, float]] = {
    (640, 480, 0.0): {"ssct": 0.76, "hzct": 0.69, "sslr": 1.14},
    (640, 480, 0.1): {"ssct": 0.81, "hzct": 0.74, "sslr": 0.68},
    (800, 600, 0.0): {"ssct": 1.12, "hzct": 1.02, "sslr": 1.69},
    (800, 600, 0.1): {"ssct": 1.17, "hzct": 1.10, "sslr": 0.99},
    (960, 540, 0.0): {"ssct": 1.50, "hzct": 1.10, "sslr": 1.86},
    (960, 540, 0.1): {"ssct": 1.54, "hzct": 1.19, "sslr": 1.09},
    (1280, 768, 0.0): {"ssct": 2.45, "hzct": 1.92, "sslr": 3.31},
    (1280, 768, 0.1): {"ssct": 2.66, "hzct": 2.07, "sslr": 1.95},
    (1920, 1080, 0.0): {"ssct": 4.92, "hzct": 4.07, "sslr": 6.09},
    (1920, 1080, 0.1): {"ssct": 5.30, "hzct": 4.49, "sslr": 4.02},
}

DEFAULT_RESOLUTIONS = [(640, 480), (800, 600), (960, 540), (1280, 768), (1920, 1080)]
DEFAULT_ROUGHNESS = [0.0, 0.1]
DEFAULT_METHODS = ["ssct", "hzct", "sslr", "sssr", "ssct@paper", "hzct@paper", "sslr@paper"]
#: Timed rounds. On the shared 2-core machine 5 rounds left medians that flipped between a
#: busy and a quiet state of the machine (one cell's SSLR at 71 ms one run, 128 ms the next);
#: 10 to 15 gave smooth tables (docs/performance.md). A round of the default bench takes ~5 s.
DEFAULT_REPEATS = 10
DEFAULT_SCENE = "atrium"
#: spp of the bench's colour buffer. The colour only feeds the kernels' arithmetic (no loop
#: or branch depends on it), so a noisy colour buffer times exactly like a smooth one.
BENCH_COLOR_SPP = 4
#: Reflected rays start this far (relative to the hit's distance from the origin) off the surface.
RAY_OFFSET = 1e-4


def paper_ms(width: int, height: int, roughness: float, method: str) -> float | None:
    """The paper's Table 1 time of `method` (its published method, for a preset `m@paper` too)."""
    return PAPER_TABLE1.get((int(width), int(height), float(roughness)), {}).get(family(method))


# ---------------------------------------------------------------------------------------------
# Configuration and frames


@dataclasses.dataclass
class BenchConfig:
    scene: str = DEFAULT_SCENE
    resolutions: list = dataclasses.field(default_factory=lambda: list(DEFAULT_RESOLUTIONS))
    roughness: list = dataclasses.field(default_factory=lambda: list(DEFAULT_ROUGHNESS))
    methods: list = dataclasses.field(default_factory=lambda: list(DEFAULT_METHODS))
    repeats: int = DEFAULT_REPEATS
    backend: str = "cpu"
    peer: bool = True
    #: SSSR ray counts: each adds a column ``sssr/<N>rpp`` (SSSR's defaults with rays_per_pixel N)
    rays_per_pixel: list = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class BenchFrame:
    """A Frame to time, the Mitsuba scene it came from (for the peer) and what making it cost."""

    frame: object
    mi_scene: object | None
    source: str
    render_s: float
    reflective: int


def synthetic_scene(name: str, width: int, height: int, roughness: float):
    """The analytic scene ``synthetic:<name>`` (:mod:`harness.frames.synthetic`) at that size and
    roughness; HarnessError naming the known ones for an unknown `name`."""
    from harness.frames import synthetic  # deferred: start-up time of the CLI

    builders = {"floor_and_wall": synthetic.floor_and_wall, "looking_down": synthetic.looking_down}
    if name not in builders:
        raise HarnessError(f"unknown synthetic scene {name!r}; known: {', '.join('synthetic:' + k for k in builders)}")
    return builders[name](width, height, roughness=roughness)


def load_frame(scene: str, width: int, height: int, roughness: float, *, peer: bool = True) -> BenchFrame:
    """The Frame the methods are timed on.

    ``scene`` is a built-in scene name (rendered with Mitsuba: pixel-centre G-buffer and a
    BENCH_COLOR_SPP ``direct`` colour buffer) or ``synthetic:<name>`` (analytic; its
    rectangles are loaded into Mitsuba for the peer when ``peer``)."""
    t0 = time.perf_counter()
    if scene.startswith("synthetic:"):
        analytic = synthetic_scene(scene.split(":", 1)[1], width, height, roughness)
        frame = analytic.frame()
        mi_scene = mitsuba_scene_of(analytic) if peer else None
        source = "analytic (harness.frames.synthetic)"
    else:
        sc = get_scene(scene)
        mi_scene = sc.load(width, height, roughness)
        g = trace_gbuffer(mi_scene)
        color = render_color(mi_scene, BENCH_COLOR_SPP)
        frame = frame_from(g, color, np.zeros(g.depth.shape + (3,), np.float32))
        source = f"Mitsuba (pixel-centre G-buffer, direct colour at {BENCH_COLOR_SPP} spp)"
    return BenchFrame(frame, mi_scene, source, time.perf_counter() - t0, int(frame.reflective.sum()))


def reflected_rays(frame) -> tuple[np.ndarray, np.ndarray]:
    """World-space mirror rays (origins, unit directions; (N, 3) each) of the reflective pixels,
    in the kernels' lane order (``ssct.output.tile_order``: the peer's ray cast gets the same
    coherence); the origin is offset off the surface along the normal."""
    idx = tile_order(frame.reflective)
    p = frame.view_positions().reshape(-1, 3)[idx].astype(np.float64)
    n = frame.normal.reshape(-1, 3)[idx].astype(np.float64)
    dist = np.linalg.norm(p, axis=1, keepdims=True)
    v = p / np.maximum(dist, 1e-30)
    r = v - 2.0 * np.sum(v * n, axis=1, keepdims=True) * n
    r /= np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-30)
    to_world = np.linalg.inv(frame.camera.world_to_view)
    o = (p + n * (RAY_OFFSET * np.maximum(dist, 1.0))) @ to_world[:3, :3].T + to_world[:3, 3]
    d = r @ to_world[:3, :3].T
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-30)
    return o, d


# ---------------------------------------------------------------------------------------------
# Timing


def sssr_variant_name(n: int) -> str:
    """Column name of SSSR with `n` rays per pixel in the bench."""
    return f"sssr/{n}rpp"


def with_ray_counts(methods: dict, counts) -> dict:
    """`methods` plus one SSSR per ray count (``sssr/<N>rpp``: its defaults, rays_per_pixel N)."""
    if not counts:
        return dict(methods)
    base = METHODS["sssr"]
    out = dict(methods)
    for n in counts:
        name = sssr_variant_name(n)
        out[name] = dataclasses.replace(
            base,
            name=name,
            title=f"SSSR, {n} rays per pixel",
            defaults=dataclasses.replace(base.default_settings(), rays_per_pixel=n),
        )
    return out


def _stats(values: list[float]) -> dict:
    return {"median_ms": float(statistics.median(values)), "min_ms": float(min(values)), "max_ms": float(max(values))}


def _iteration_stats(refl, frame) -> dict:
    """Mean iterations per traced ray, overall and per path (Hi-Z, fallback, linear)."""
    from ssct import pipeline as P  # deferred: ssct.pipeline loads the kernels (about 0.1 s)

    mask = frame.reflective
    if "iterations" not in refl.diagnostics or "path" not in refl.diagnostics:
        return {"iterations_mean": None, "iterations_by_path": {}}  # a plugin that does not report them
    it = refl.diagnostics["iterations"][mask].astype(np.float64)
    path = refl.diagnostics["path"][mask]
    out = {"iterations_mean": float(it.mean()) if it.size else 0.0, "iterations_by_path": {}}
    for name, code in (("hiz", P.PATH_HIZ), ("fallback", P.PATH_FALLBACK), ("linear", P.PATH_LINEAR)):
        sel = path == code
        if sel.any():
            out["iterations_by_path"][name] = {
                "rays": int(sel.sum()),
                "mean": float(it[sel].mean()),
                "max": int(it[sel].max()),
            }
    return out


def work_fields(refl, pass_ms: dict, median_ms: float, n_px: int) -> dict:
    """The work of a bench row (``ssct.work``): its counters (``work``, ``work_passes``; None for a
    plugin without them), ``fetches_per_reflective_pixel``, ``ns_per_fetch`` (the median time
    over all fetches) and ``ns_per_fetch_passes`` (per pass: its median ms over its fetches, for
    the passes that fetch)."""
    wc = work_counts(refl)
    work, passes = wc["work"], wc["work_passes"] or {}
    fetches = work["fetches"] if work else 0
    return {
        **wc,
        "fetches_per_reflective_pixel": fetches / n_px if work and n_px else None,
        "ns_per_fetch": median_ms * 1e6 / fetches if fetches else None,
        "ns_per_fetch_passes": {
            k: pass_ms[k] * 1e6 / row["fetches"] for k, row in passes.items() if row.get("fetches") and k in pass_ms
        },
    }


class MethodTimer:
    """Runs of the methods on one Frame: a compiling first run of each, then timed runs
    (:meth:`repeat`, one run of every method, the order rotating each time)."""

    def __init__(self, frame, methods: dict[str, Callable]):
        self.frame, self.methods, self.names = frame, methods, list(methods)
        self.first: dict[str, dict] = {}
        self.ms = {m: [] for m in methods}
        self.wall = {m: [] for m in methods}
        self.passes = {m: [] for m in methods}
        self.compile = {m: [] for m in methods}
        self.last: dict = {}
        self.n = 0

    def _run(self, name):
        t0 = time.perf_counter()
        r = self.methods[name](self.frame)
        wall = (time.perf_counter() - t0) * 1e3
        check_timings(r, name)  # finite and >= 0, or the bench fails naming the method
        return r, wall

    def warm(self) -> None:
        for name in self.names:
            r, wall = self._run(name)
            self.first[name] = {
                "wall_ms": wall,
                "ms": float(sum(r.timings_ms.values())),
                "compile_ms": float(sum(r.diagnostics.get("compile_ms", {}).values())),
            }
            self.last[name] = r

    def repeat(self) -> None:
        k = self.n % len(self.names)
        for name in self.names[k:] + self.names[:k]:
            r, wall = self._run(name)
            self.ms[name].append(float(sum(r.timings_ms.values())))
            self.wall[name].append(wall)
            self.passes[name].append(dict(r.timings_ms))
            self.compile[name].append(float(sum(r.diagnostics.get("compile_ms", {}).values())))
            self.last[name] = r
        self.n += 1

    def rows(self) -> dict[str, dict]:
        out = {}
        for name in self.names:
            ms, passes = self.ms[name], self.passes[name]
            rec = {"first_run": self.first[name], **_stats(ms)}
            w = _stats(self.wall[name])
            rec.update({"wall_median_ms": w["median_ms"], "wall_min_ms": w["min_ms"], "wall_max_ms": w["max_ms"]})
            # what a call costs beyond its kernels: uploads, downloads, Python tracing (1 = none)
            rec["wall_over_kernel"] = _ratio(w["median_ms"], rec["median_ms"])
            keys = list(dict.fromkeys(k for p in passes for k in p))
            rec["passes"] = {k: float(statistics.median(p.get(k, 0.0) for p in passes)) for k in keys}
            rec["runs_ms"] = ms
            rec["warm_compile_ms"] = float(max(self.compile[name])) if self.compile[name] else 0.0
            r = self.last[name]
            rec.update(_iteration_stats(r, self.frame))
            rec["rays"] = int(r.diagnostics.get("rays", 0))
            rec["hits"] = int(r.diagnostics.get("hits", 0))
            # rays traced (SSSR: rays_per_pixel per glossy pixel; SSCT's re-marched rays count once)
            rec["ns_per_ray"] = rec["median_ms"] * 1e6 / rec["rays"] if rec["rays"] else None
            n_px = int(self.frame.reflective.sum())
            rec["rays_per_reflective_pixel"] = rec["rays"] / n_px if n_px else None
            rec["kernels"] = int(sum(r.diagnostics.get("kernels", {}).values()))
            rec.update(work_fields(r, rec["passes"], rec["median_ms"], n_px))
            out[name] = rec
        return out


def time_method_runs(frame, methods: dict[str, Callable], repeats: int) -> dict[str, dict]:
    """Warm (compiling) run of each method, then `repeats` interleaved timed runs of one Frame.

    ``methods``: name -> callable(frame) -> Reflection. Returns name -> row fields."""
    t = MethodTimer(frame, methods)
    t.warm()
    for _ in range(repeats):
        t.repeat()
    return t.rows()


# ---------------------------------------------------------------------------------------------
# Derived numbers


def _ratio(a, b):
    return float(a) / float(b) if a is not None and b not in (None, 0) else None


def scaling_fits(rows: list[dict]) -> list[dict]:
    """Per (method, roughness): least-squares slope of log(ms) against log(pixels), and the time
    per pixel at the largest resolution over that at the smallest."""
    out = []
    keys = list(dict.fromkeys((r["method"], r["roughness"]) for r in rows))
    for method, rough in keys:
        rs = sorted(
            (r for r in rows if r["method"] == method and r["roughness"] == rough),
            key=lambda r: r["resolution"][0] * r["resolution"][1],
        )
        px = np.array([r["resolution"][0] * r["resolution"][1] for r in rs], dtype=np.float64)
        ms = np.array([r["median_ms"] for r in rs], dtype=np.float64)
        ok = (ms > 0) & np.isfinite(ms)
        slope = (
            float(np.polyfit(np.log(px[ok]), np.log(ms[ok]), 1)[0]) if ok.sum() >= 2 and len(set(px[ok])) >= 2 else None
        )
        per_px = ms / px
        out.append(
            {
                "method": method,
                "roughness": rough,
                "slope": slope,
                "resolutions": [r["resolution"] for r in rs],
                "ns_per_pixel": [float(v * 1e6) for v in per_px],
                "per_pixel_largest_over_smallest": _ratio(per_px[-1], per_px[0]) if len(rs) >= 2 else None,
                "largest": rs[-1]["resolution"],
                "smallest": rs[0]["resolution"],
            }
        )
    return out


# ---------------------------------------------------------------------------------------------
# The run


def _machine() -> dict:
    try:
        threads = int(dr.thread_count())
    except Exception:
        threads = None
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "drjit_threads": threads, "load_before": load_average()}


def cell_ratios(rows: list[dict], resolutions, roughness) -> list[dict]:
    """Per (resolution, roughness): SSCT and SSLR over HZCT (medians and minima), the paper's
    Table 1 ratios, and the same ratios between the published presets."""
    ratios = []
    for W, H in resolutions:
        for rough in roughness:
            by = {r["method"]: r for r in rows if r["resolution"] == [W, H] and r["roughness"] == rough}
            med = {m: by[m]["median_ms"] for m in by}
            pap = PAPER_TABLE1.get((W, H, float(rough)), {})
            mins = {m: by[m]["min_ms"] for m in by}
            ratios.append(
                {
                    "resolution": [W, H],
                    "roughness": rough,
                    "ssct_over_hzct": _ratio(med.get("ssct"), med.get("hzct")),
                    "sslr_over_hzct": _ratio(med.get("sslr"), med.get("hzct")),
                    "ssct_over_hzct_of_minima": _ratio(mins.get("ssct"), mins.get("hzct")),
                    "sslr_over_hzct_of_minima": _ratio(mins.get("sslr"), mins.get("hzct")),
                    "paper_ssct_over_hzct": _ratio(pap.get("ssct"), pap.get("hzct")),
                    "paper_sslr_over_hzct": _ratio(pap.get("sslr"), pap.get("hzct")),
                    # the same ratios between the published presets (hzct@paper, ...)
                    "preset_paper_ssct_over_hzct": _ratio(med.get("ssct@paper"), med.get("hzct@paper")),
                    "preset_paper_sslr_over_hzct": _ratio(med.get("sslr@paper"), med.get("hzct@paper")),
                }
            )
    return ratios


def _warm_cells(cfg, methods, say):
    """Every (resolution, roughness) cell's Frame, its method timer and the Mitsuba peer, warmed
    (the first runs compile); returns (cells, the frames' records for bench.json)."""
    frames, cells = [], []
    for W, H in cfg.resolutions:
        for rough in cfg.roughness:
            say(f"{W}x{H} roughness {rough:g}: frame, compiling first runs")
            bf = load_frame(cfg.scene, W, H, rough, peer=cfg.peer)
            frames.append(
                {
                    "resolution": [W, H],
                    "roughness": rough,
                    "source": bf.source,
                    "render_s": bf.render_s,
                    "reflective_pixels": bf.reflective,
                    "load": load_average(),
                }
            )
            mt = MethodTimer(bf.frame, methods)
            mt.warm()
            pt = None
            if cfg.peer and bf.mi_scene is not None:
                pt = PeerTimer(bf.mi_scene, *reflected_rays(bf.frame))
                pt.warm()
            cells.append(((W, H), rough, mt, pt))
    return cells, frames


def run_bench(cfg: BenchConfig, progress: Callable[[str], None] | None = None) -> dict:
    """Run the whole bench; returns the bench.json document (strict JSON values), which
    :func:`harness.report.bench.write_bench_report` writes with its page."""
    say = progress or (lambda s: None)
    variant = init_backend(cfg.backend)
    t_start = time.perf_counter()
    methods = with_ray_counts(get_methods(cfg.methods), cfg.rays_per_pixel)
    names = list(methods)
    config = {
        "scene": cfg.scene,
        "resolutions": [list(r) for r in cfg.resolutions],
        "roughness": list(cfg.roughness),
        "methods": names,
        "rays_per_pixel": list(cfg.rays_per_pixel),
        "repeats": cfg.repeats,
        "backend": cfg.backend,
        "variant": variant,
        "versions": versions(),
        "machine": _machine(),
        "settings": {m: settings_dict(methods[m].default_settings()) for m in names},
        "clock": "sum over passes of Dr.Jit kernel execution time (kernel history); wall clock apart",
        "paper": PAPER_CITATION,
        "color_spp": BENCH_COLOR_SPP,
        "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    rows, peers = [], []
    cells, frames = _warm_cells(cfg, methods, say)
    # every cell, method and the peer once per repeat: a busy spell of a shared machine
    # slows every resolution alike, so the growth with resolution stays measurable
    for rep in range(cfg.repeats):
        say(f"repeat {rep + 1}/{cfg.repeats} over {len(cells)} cells")
        k = rep % len(cells)
        for _, _, mt, pt in cells[k:] + cells[:k]:
            mt.repeat()
            if pt is not None:
                pt.repeat()
    for (W, H), rough, mt, pt in cells:
        res = mt.rows()
        for m in names:
            rows.append(
                {"resolution": [W, H], "roughness": rough, "method": m, "paper_ms": paper_ms(W, H, rough, m), **res[m]}
            )
        if pt is not None:
            p = pt.result()
            peers.append({"resolution": [W, H], "roughness": rough, "mitsuba_reflection_rays_ms": p["median_ms"], **p})
    ratios = cell_ratios(rows, cfg.resolutions, cfg.roughness)
    fits = scaling_fits(rows)
    config["machine"]["load_after"] = load_average()
    loads = [l[0] for l in (config["machine"]["load_before"], config["machine"]["load_after"]) if l]
    config["machine"]["busy"] = bool(loads and config["machine"]["cores"] and max(loads) > config["machine"]["cores"])
    doc = {
        "config": config,
        "rows": rows,
        "ratios": ratios,
        "peer": peers,
        "frames": frames,
        "scaling": fits,
        "targets": targets(rows, peers),
        "total_s": time.perf_counter() - t_start,
    }
    return jsonable(doc)
