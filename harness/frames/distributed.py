"""References on a Dask cluster: ``--workers N`` (a LocalCluster here) or ``--scheduler ADDRESS``.

The work units are the renders of each cache entry (:func:`harness.frames.render.stages`): the
G-buffer, the colour buffer (``direct`` through the film), the ``full`` context image (``path``
through the film), and the five lobe renders (specular albedo, reflection, reflection with
seed + 1, oracle, the oracle's visible lobe weight), each of which is split into tiles of row-major pixel ranges
(:func:`harness.frames.integrators.render_pixel_centres` with ``pixels=``). A tile draws the random
numbers its lanes have in the whole image, so the stitched image is bit for bit the one a single
process renders, for any count of tiles and workers (tests/test_distributed.py).

The film renders (colour, full) are not tiled: Mitsuba's ``mi.render`` seeds its sampler by the
lane index inside the film's crop window, so a crop-window tile draws other random numbers than
the whole film. Each of them is one task, the whole film, on one worker, which keeps them
identical too; they run beside the lobe tiles.

A task gets the scene as a recipe (a built-in :class:`scenes.base.Scene`, a
:class:`harness.frames.scene_file.FileScene` holding its XML, a temporal pose), never a Mitsuba object:
each worker imports Mitsuba, selects the variant of the client's backend (``--backend cuda``
renders with ``cuda_ad_rgb`` on workers that have a GPU) and loads the scene itself (the last
two loads are kept per worker process). Workers need this package installed, at the same
version as the client.

Results return to the client, which validates them (:func:`harness.frames.render.masked`) and
hands each entry to :mod:`harness.frames.cache`, which writes it (atomically) once all its renders
are back: no worker touches the cache, and no partial entry is ever visible. This module imports
:mod:`harness.frames.render`, never the cache (the cache calls :func:`render_entries`).

A task whose worker dies is rescheduled by Dask (up to
``distributed.scheduler.allowed-failures`` deaths, then the run fails with a clear message);
a task that raises is retried :data:`TASK_RETRIES` times. One progress bar covers every task of
every entry of a call.

The client submits the module attribute :data:`render_task`, looked up at each submit: a test
may replace it by a function of its own (pickled by value to the workers) that calls the real
one, e.g. to kill a worker (tests/test_distributed.py).

The cluster itself (``--workers``/``--scheduler``, its session, the bounded connect) is
:mod:`harness.frames.cluster`'s. Every wait is bounded: a cluster that has had no worker for
:func:`harness.frames.cluster.connect_timeout` seconds while tasks wait fails with exit 2.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
import uuid

import drjit as dr
import numpy as np

from harness.errors import HarnessError
from harness.frames import cluster, render
from harness.frames import gbuffer as gb
from harness.frames.backend import init_backend
from harness.frames.cache_guard import has_environment
from harness.frames.integrators import make_integrator, render_pixel_centres

__all__ = [
    "render_entries",
    "render_task",
    "tile_ranges",
    "TASK_RETRIES",
    "TILE_PIXELS",
    "REQUEST_KEYS",
]

log = logging.getLogger(__name__)

#: Retries of a task that raises (a worker that dies is Dask's allowed-failures).
TASK_RETRIES = 2
#: Pixels per lobe tile at most (1920x1080: 16 tiles per lobe render); at least 2 tiles per worker.
TILE_PIXELS = 1 << 17
#: The lobe renders and their integrator modes and seed offsets.
LOBES = {
    "specular_albedo": ("white", 0),
    "reflection": ("reflection", 0),
    "reflection_seed2": ("reflection", 1),
    "oracle": ("oracle", 0),
    "visible_weight": ("visible", 0),
    "environment_weight": ("escape", 0),  # only for a scene with a distant emitter
}
#: The lobe renders that read the Frame's screen: submitted once the frame is known.
SCREEN_KINDS = ("oracle", "visible_weight")
#: The fields of a request of :func:`render_entries` (besides ``index``).
REQUEST_KEYS = ("scene", "width", "height", "roughness", "spp", "seed")
#: The renders submitted at once; the oracle and its visible weight follow when the frame is known.
FIRST_KINDS = ("gbuffer", "color", "specular_albedo", "reflection", "reflection_seed2", "full")

# ---------------------------------------------------------------------------------------------
# the worker side

_worker_state: dict = {"backend": None, "threads": None, "scenes": []}
#: Mitsuba scenes kept loaded per worker process.
SCENES_KEPT = 2


def _worker_init(backend: str, threads: int | None) -> None:
    """Select the backend (once per worker process) and the Dr.Jit thread count: the LocalCluster's
    share of the cores, else $SSCT_WORKER_THREADS where a worker sets it, else all of them."""
    if not threads:
        with contextlib.suppress(ValueError):
            threads = int(os.environ.get("SSCT_WORKER_THREADS", "0")) or None
    if _worker_state["backend"] != backend:
        init_backend(backend)
        _worker_state["backend"] = backend
    if threads and _worker_state["threads"] != threads:
        dr.set_thread_count(int(threads))
        _worker_state["threads"] = threads


def _worker_scene(scene, width: int, height: int, roughness):
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    key = (
        type(scene).__name__,
        scene.name,
        scene.content_hash(width, height, roughness),
        width,
        height,
        roughness,
        mi.variant(),
    )
    for k, m in _worker_state["scenes"]:
        if k == key:
            return m
    m = scene.load(width, height, roughness)
    _worker_state["scenes"] = ([(key, m)] + _worker_state["scenes"])[:SCENES_KEPT]
    return m


def _keep(x):
    return x


def render_task(job: dict, frame=None):
    """One work unit, run on a worker: returns (result, seconds). ``job``: kind (gbuffer, color,
    full, or a lobe of :data:`LOBES`), scene, width, height, roughness, spp, seed, pixels (lobe
    tiles), backend, threads; ``frame`` (the oracle's screen) for the :data:`SCREEN_KINDS`."""
    t0 = time.perf_counter()
    _worker_init(job["backend"], job.get("threads"))
    m = _worker_scene(job["scene"], job["width"], job["height"], job["roughness"])
    kind = job["kind"]
    if kind == "gbuffer":
        out = gb.trace_gbuffer(m)
    elif kind == "color":
        out = gb.render_color(m, render.COLOR_SPP, job["seed"], sanitize=False)
    elif kind == "full":
        out = render.render_full(m, job["seed"])
    elif kind in LOBES:
        mode, dseed = LOBES[kind]
        integ = make_integrator(mode, frame=frame) if kind in SCREEN_KINDS else make_integrator(mode)
        out = render_pixel_centres(m, integ, job["spp"], job["seed"] + dseed, pixels=job["pixels"])
    else:
        raise ValueError(f"unknown render task {kind!r}")
    return out, time.perf_counter() - t0


# ---------------------------------------------------------------------------------------------
# the client side


def tile_ranges(P: int, n_tiles: int) -> list[tuple[int, int]]:
    """``n_tiles`` (at most P) contiguous pixel ranges covering 0 .. P - 1, sizes differing by <= 1."""
    n = max(1, min(int(n_tiles), int(P)))
    cuts = [P * i // n for i in range(n + 1)]
    return [(a, b) for a, b in zip(cuts, cuts[1:])]


def _n_tiles(P: int, workers: int) -> int:
    return max(2 * max(1, workers), math.ceil(P / TILE_PIXELS))


def _backend_name() -> str:
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    return "cuda" if (mi.variant() or "").startswith("cuda") else "cpu"


def render_entries(reqs: list[dict], *, progress: bool = True):
    """Render the cache entries ``reqs`` on the cluster: each a dict of :data:`REQUEST_KEYS` (scene,
    width, height, resolved roughness, spp, seed) plus ``index``. Yields (index, (frame, images, f0,
    meta parts)) per entry as soon as all its renders are back, images validated and masked like
    the single-process render (:func:`harness.frames.render.render_entry`). Closing the generator
    cancels the tasks still running."""
    run = _Run(cluster.get_session(), reqs, progress)
    try:
        for e in run.entries:
            for kind in FIRST_KINDS:
                run.submit(e, kind)
        yield from run.results()
    finally:
        run.close()


def _new_entry(q: dict, workers: int) -> dict:
    """The bookkeeping of one requested entry: its tiles, results, seconds and pending tasks."""
    P = q["width"] * q["height"]
    return {
        "req": q,
        "tiles": tile_ranges(P, _n_tiles(P, workers)),
        "results": {},
        "seconds": {},
        "pending": 0,
        "frame": None,
        "t0": time.perf_counter(),
        "stages": dict(render.stages(q["spp"], has_environment(q["scene"], q["width"], q["height"], q["roughness"]))),
        "oracle_sent": False,
    }


class _Run:
    """The tasks of one :func:`render_entries` call: submitted, collected and assembled per entry."""

    def __init__(self, session: cluster.Session, reqs: list[dict], progress: bool):
        from tqdm import tqdm  # deferred: tqdm loads only when a progress bar is shown

        self.session = session
        self.client = session.client
        self.workers = max(1, session.n_workers())
        self.backend = _backend_name()
        self.entries = [_new_entry(q, self.workers) for q in reqs]
        self.futures: dict = {}  # future -> (entry, kind, tile index, weight)
        self.timeout = cluster.connect_timeout()
        total = 0.0
        for e in self.entries:
            total += sum(e["stages"].values())
        n = len(reqs)
        self.bar = tqdm(
            total=total,
            disable=None if progress else True,
            unit="u",
            desc=f"references: {n} entr{'y' if n == 1 else 'ies'} on {self.workers} Dask worker(s)",
            bar_format="{l_bar}{bar}| {elapsed}<{remaining} {postfix}",
        )

    def _job(self, e: dict, kind: str) -> dict:
        q = e["req"]
        return {
            "kind": kind,
            "scene": q["scene"],
            "width": q["width"],
            "height": q["height"],
            "roughness": q["roughness"],
            "spp": q["spp"],
            "seed": q["seed"],
            "pixels": None,
            "backend": self.backend,
            "threads": self.session.threads,
        }

    def submit(self, e: dict, kind: str, frame=None) -> set:
        """Submit the render ``kind`` of entry ``e`` (a lobe: one task per tile); its futures."""
        jobs = (
            [(None, self._job(e, kind))]
            if kind not in LOBES
            else [(i, dict(self._job(e, kind), pixels=t)) for i, t in enumerate(e["tiles"])]
        )
        P = e["req"]["width"] * e["req"]["height"]
        new = set()
        for i, job in jobs:
            weight = e["stages"][kind] * ((job["pixels"][1] - job["pixels"][0]) / P if i is not None else 1.0)
            f = self.client.submit(
                render_task, job, frame, key=f"ssct-{kind}-{i}-{uuid.uuid4().hex}", pure=False, retries=TASK_RETRIES
            )
            self.futures[f] = (e, kind, i, weight)
            e["pending"] += 1
            new.add(f)
        return new

    def results(self):
        """Yield (index, rendered) per entry as its last task comes back."""
        pending = set(self.futures)
        idle = _IdleWatch(self.session, self.timeout)
        while pending:
            done, pending = idle.wait(pending)
            for f in done:
                e = self._collect(f)
                if not e["oracle_sent"] and all(_got(e, k) for k in ("gbuffer", "color", "specular_albedo")):
                    pending |= self._submit_oracle(e)
                if e["oracle_sent"] and e["pending"] == 0:
                    yield e["req"]["index"], self._finished(e)
                    e["results"].clear()

    def _collect(self, f) -> dict:
        """Store the result of the done future ``f`` in its entry (HarnessError when the task failed)."""
        e, kind, i, weight = self.futures.pop(f)
        q = e["req"]
        try:
            out, secs = f.result(timeout=self.timeout)
        except HarnessError:
            raise
        except Exception as ex:
            name = type(ex).__name__
            if name == "KilledWorker":
                raise HarnessError(
                    f"scene {q['scene'].name}: the {kind} render killed its Dask worker "
                    f"too many times (distributed.scheduler.allowed-failures); nothing "
                    f"was cached for it"
                ) from None
            raise HarnessError(
                f"scene {q['scene'].name}: the {kind} render failed on the Dask cluster "
                f"({name}: {ex}); nothing was cached for it"
            ) from None
        e["pending"] -= 1
        e["seconds"][kind] = round(e["seconds"].get(kind, 0.0) + secs, 3)
        if kind in LOBES:
            e["results"].setdefault(kind, {})[i] = out
        else:
            e["results"][kind] = out
        self.bar.set_postfix_str(f"{q['scene'].name} {kind}")
        self.bar.update(weight)
        return e

    def _submit_oracle(self, e: dict) -> set:
        """The Frame of entry ``e`` (colour and albedo validated) and the tasks of the oracle and its
        visible weight on it."""
        q = e["req"]
        color, albedo = _assembled(e, "color"), _assembled(e, "specular_albedo")
        render.validate_buffer(q["scene"].name, "color", color)
        render.validate_buffer(q["scene"].name, "specular_albedo", albedo)
        e["frame"] = render.frame_of(q["scene"], e["results"]["gbuffer"], color, albedo)
        # a task that returns the frame, not scattered data: if the worker holding it
        # dies, the scheduler computes it again from the task (scattered data is lost)
        ff = self.client.submit(_keep, e["frame"], key=f"ssct-frame-{uuid.uuid4().hex}", pure=False)
        e["oracle_sent"] = True
        out = self.submit(e, "oracle", ff) | self.submit(e, "visible_weight", ff)
        if e["frame"].environment is not None:  # known from the G-buffer
            out |= self.submit(e, "environment_weight")
        return out

    def _finished(self, e: dict) -> tuple:
        """(frame, images, f0, meta parts) of an entry whose every task is back."""
        q, s = e["req"], self.session
        kinds = (*render.lobe_images(e["frame"].environment is not None), "full")
        images = {k: _assembled(e, k) for k in kinds}
        images = render.masked(q["scene"], e["frame"], images)
        mi_scene = q["scene"].load(q["width"], q["height"], q["roughness"])  # the refinement runs here
        refined = render.converge(q["scene"], mi_scene, e["frame"], images, q["spp"], q["seed"])
        e["seconds"]["refine"] = refined["seconds"]
        secs = dict(e["seconds"], total=round(time.perf_counter() - e["t0"], 3))
        parts = {
            "render_seconds": secs,
            "adaptive": refined,
            "distributed": {
                "scheduler": s.address if s.cluster is None else "LocalCluster",
                "workers": self.workers,
                "tiles": len(e["tiles"]),
                "worker_threads": s.threads,
                "note": "render_seconds are summed over the tasks of each render",
            },
        }
        return e["frame"], images, e["results"]["gbuffer"].f0, parts

    def close(self) -> None:
        """Close the progress bar and cancel the tasks not collected."""
        self.bar.close()
        if self.futures:
            with contextlib.suppress(Exception):
                self.client.cancel(list(self.futures))


class _IdleWatch:
    """Waits on the pending futures; HarnessError once the cluster has had no worker for too long."""

    def __init__(self, session: cluster.Session, timeout: float):
        self.session = session
        self.since = None
        self.timeout = timeout

    def wait(self, pending: set) -> tuple[set, set]:
        """(done, pending) after at most a second."""
        from distributed import wait  # deferred: distributed is slow to import (about 0.45 s)

        try:
            done, pending = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
        except TimeoutError:
            done = set()
        if done:
            return done, pending
        if self.session.n_workers() == 0:
            self.since = self.since or time.monotonic()
            if time.monotonic() - self.since > max(self.timeout, 30.0):
                raise HarnessError(
                    f"the Dask cluster at {self.session.address} has had no workers for "
                    f"{time.monotonic() - self.since:.0f} s while {len(pending)} render "
                    f"tasks wait; start workers or check the cluster"
                )
        else:
            self.since = None
        return set(), pending


def _got(e: dict, kind: str) -> bool:
    """Whether every task of the render ``kind`` of entry ``e`` is back."""
    return kind in e["results"] and (kind not in LOBES or len(e["results"][kind]) == len(e["tiles"]))


def _assembled(e: dict, kind: str):
    """The result of the render ``kind`` of entry ``e``, a lobe's tiles stitched into (H, W, 3)."""
    r = e["results"][kind]
    if kind not in LOBES:
        return r
    q = e["req"]
    return np.concatenate([r[i] for i in range(len(e["tiles"]))]).reshape(q["height"], q["width"], 3)
