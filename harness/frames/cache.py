"""Mitsuba references for a scene, rendered once and cached by content.

``get_references(scene, W, H, roughness)`` returns the Frame the methods
consume and the :class:`References` they are scored against; what each image
is and how it is rendered is :mod:`harness.frames.render`. This module holds
the cache: keys, entry paths, the atomic write of an entry; an entry's files, their checksums
and their verified read are :mod:`harness.frames.entry`'s.

Cache: ``<root>/<scene>_<W>x<H>_r<alpha>_spp<spp>_s<seed>_<key>/`` holding EXRs
(``gbuffer.exr`` is multi-channel; always index channels by name, EXR sorts
them), PNG previews and ``meta.json``. The key hashes the scene's content hash,
resolution, roughness, spp, seed, the colour/full settings and the code
versions of the integrators, G-buffer and this module, so a changed scene or
setting gets a new entry and nothing stale is reused. An entry is written to a
temporary directory (``.tmp-*``, removed on any Python-level failure or
interrupt; one left by a killed process is ignored and swept after a day) and
renamed into place (an existing entry is swapped out atomically), so an
interrupted or failed render leaves no entry and never replaces an existing one.
Root: ``cache_dir``, else ``$SSCT_CACHE_DIR``, else ``<repo>/references/cache``.

Scale-out: with a Dask cluster configured (:mod:`harness.frames.distributed`, the CLI's ``--workers`` /
``--scheduler``), :func:`get_references_many` (and :func:`get_references`) render the entries'
renders as tasks there, the lobe renders in pixel tiles whose stitched images are bit for bit the
single-process ones; results return here, and this module writes every entry as above.

Integrity: before anything is cached, every rendered buffer must be finite,
non-negative and at most :data:`harness.frames.render.MAX_VALUE` (else HarnessError naming the
scene, the buffer and the pixel count, and nothing is written). ``meta.json`` records
the sha256 of every other file of the entry (``files``) and of its own canonical
JSON (``meta_sha256``); :func:`load_entry` verifies all of them and that the meta
matches the entry's name and the requested key, size, roughness, spp and seed.
An entry that fails (:class:`CorruptEntry`, naming the entry and the file) is
rendered again and replaced, with a warning; so is one that cannot be read at all: every file is
read with bounds (:mod:`harness.io.bounded`: a folder, a FIFO or a link to a device in place of a
file, an oversized file, a meta.json nested too deep or with a huge integer are corrupt), and an
entry path that is a file or a dangling symbolic link is swapped out like a corrupt entry (a link
to another entry is read through, fails its key check, and only the link is replaced).
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import logging
import os
import re
import shutil
import time
import uuid
from pathlib import Path

from harness.errors import HarnessError
from harness.frames import cluster, distributed, gbuffer, integrators, render
from harness.frames.adaptive import ADAPTIVE_VERSION, NOISE_TARGET
from harness.frames.backend import ensure_backend, versions
from harness.frames.cache_guard import check_camera, check_environment, has_environment, scene_camera
from harness.frames.entry import ENTRY_FILES, REFERENCES_VERSION, CorruptEntry, References, load_entry, write_entry
from harness.frames.noise import reference_noise
from harness.frames.render import COLOR_SPP, DEFAULT_SPP, FULL_MAX_DEPTH, FULL_SPP
from harness.io import atomic
from harness.io.atomic import check_dir_path, describe_oserror, probe_writable, with_path
from harness.io.labels import roughness_label
from ssct.frame import Frame

__all__ = [
    "References",
    "CorruptEntry",
    "get_references",
    "get_references_many",
    "load_entry",
    "cache_root",
    "cache_key",
    "entry_path",
    "ENTRY_FILES",
    "REFERENCES_VERSION",
    "STALE_TMP_SECONDS",
]

log = logging.getLogger(__name__)

_REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------------------
# cache keys and paths


def cache_root(cache_dir: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``cache_dir``, else ``$SSCT_CACHE_DIR``, else ``<repo>/references/cache``."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("SSCT_CACHE_DIR")
    return Path(env) if env else _REPO / "references" / "cache"


def cache_key(scene, width: int, height: int, roughness, spp: int = DEFAULT_SPP, seed: int = 0) -> str:
    """Content address of an entry (hex)."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    r = scene.resolve_roughness(roughness)
    blob = {
        "scene": scene.content_hash(width, height, r),
        "width": int(width),
        "height": int(height),
        "roughness": None if r is None else float(r),
        "spp": int(spp),
        "seed": int(seed),
        "color_spp": COLOR_SPP,
        "full_spp": FULL_SPP,
        "full_max_depth": FULL_MAX_DEPTH,
        "depth_tolerance": integrators.DEFAULT_DEPTH_TOLERANCE,
        "integrators": integrators.INTEGRATOR_VERSION,
        "gbuffer": getattr(gbuffer, "GBUFFER_VERSION", "gbuffer-1"),
        "references": REFERENCES_VERSION,
        "adaptive": [ADAPTIVE_VERSION, NOISE_TARGET],
        "mitsuba": mi.__version__,
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:24]


def entry_path(scene, width, height, roughness, spp=DEFAULT_SPP, seed=0, cache_dir=None) -> Path:
    """The folder of an entry: ``<root>/<scene>_<W>x<H>_r<alpha>_spp<spp>_s<seed>_<key[:12]>``
    (``r<alpha>`` is ``rscene`` for the scene's own materials, :func:`~harness.io.labels.roughness_label`)."""
    r = scene.resolve_roughness(roughness)
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", scene.name)[:48] or "scene"
    key = cache_key(scene, width, height, r, spp, seed)
    return cache_root(cache_dir) / f"{name}_{width}x{height}_r{roughness_label(r)}_spp{spp}_s{seed}_{key[:12]}"


#: Temporary entry directories older than this are leftovers of killed renders.
STALE_TMP_SECONDS = 24 * 3600


def _clean_stale_tmp(root: Path) -> None:
    """Remove temporary directories left behind by renders that were killed (SIGKILL, power loss).

    Only by age: the cache may be shared by processes in other containers (other PID namespaces),
    whose live renders must not be touched."""
    if not root.is_dir():
        return
    now = time.time()
    for d in root.glob(".tmp-*"):
        try:
            if now - d.lstat().st_mtime > STALE_TMP_SECONDS:
                _remove(d)
        except OSError:
            pass


def get_references(
    scene,
    width: int,
    height: int,
    roughness=None,
    *,
    spp: int = DEFAULT_SPP,
    seed: int = 0,
    force: bool = False,
    cache_dir=None,
    progress: bool = True,
) -> tuple[Frame, References]:
    """The Frame and References of ``scene`` (a Scene or a scene file) at ``width`` x ``height``
    and GGX alpha ``roughness`` (None: the scene's default), rendered or read from the cache.

    ``force`` renders again and replaces the entry only once the new one is complete. With a Dask
    cluster configured (:mod:`harness.frames.distributed`, ``--workers`` / ``--scheduler``) the renders
    run there, tiled, and the stitched images are the ones this process would render.
    """
    return get_references_many(
        [(scene, width, height, roughness)], spp=spp, seed=seed, force=force, cache_dir=cache_dir, progress=progress
    )[0]


def get_references_many(
    jobs, *, spp: int = DEFAULT_SPP, seed: int = 0, force: bool = False, cache_dir=None, progress: bool = True
) -> list[tuple[Frame, References]]:
    """:func:`get_references` of every ``(scene, width, height, roughness)`` of ``jobs``, in order.

    Entries that are cached are read; the others are rendered, in this process one after the other
    (:func:`harness.frames.render.render_entry`), or, with a Dask cluster configured
    (:mod:`harness.frames.distributed`), all at once on the cluster (every render of every entry,
    the lobe renders split into pixel tiles, under one progress bar). Each entry is written
    (atomically) as soon as all its renders are back; a failure leaves the entries finished before
    it and no partial one.
    """
    plans = [_prepare(sc, w, h, r, spp, seed, force, cache_dir) for sc, w, h, r in jobs]
    out: list = [p[1] if p[0] == "hit" else None for p in plans]
    misses = [i for i, p in enumerate(plans) if p[0] == "miss"]
    if misses and cluster.configured():
        reqs = [dict({k: plans[i][1][k] for k in distributed.REQUEST_KEYS}, index=i) for i in misses]
        with contextlib.closing(distributed.render_entries(reqs, progress=progress)) as results:
            for i, rendered in results:  # closing: a failed write cancels the other tasks
                out[i] = _finish(plans[i][1], rendered)
    else:
        for i in misses:
            c = plans[i][1]
            out[i] = _finish(
                c,
                render.render_entry(c["scene"], c["width"], c["height"], c["roughness"], c["spp"], c["seed"], progress),
            )
    return out


def _prepare(scene, width, height, roughness, spp, seed, force, cache_dir):
    """('hit', (frame, refs)) for a valid cached entry, else ('miss', context for :func:`_finish`),
    once the cache has been checked to take the entry."""
    render.check_sampling(spp, seed)
    ensure_backend()
    r = scene.resolve_roughness(roughness)
    root = cache_root(cache_dir)
    final = entry_path(scene, width, height, r, spp, seed, cache_dir)
    replace = bool(force)  # replace an existing entry once the new one is complete
    key = cache_key(scene, width, height, r, spp, seed)
    expect = {
        "key": key,
        "width": int(width),
        "height": int(height),
        "roughness": r,
        "spp": int(spp),
        "seed": int(seed),
    }
    if final.is_dir() and not force:  # a link to a folder is read through, and must verify
        try:
            frame, refs = load_entry(final, expect)
            check_camera(final, frame.camera, scene_camera(scene, width, height, r), CorruptEntry)
            env = has_environment(scene, width, height, r)
            check_environment(final, frame.environment is not None, env, CorruptEntry)
            refs.meta["cache_hit"] = True
            return "hit", (frame, refs)
        except HarnessError as e:
            log.warning("%s; rendering it again (it is replaced once the new render is complete)", e)
            replace = True  # a broken entry is replaced like with force
    elif os.path.lexists(final) and not final.is_dir():  # a file, a dangling link, a FIFO...
        what = "a dangling symbolic link" if final.is_symlink() and not final.exists() else "not a folder"
        log.warning(
            "cache entry %s is %s; rendering it again (it is replaced once the new render is complete)", final, what
        )
        replace = True
    _check_cache_takes(root)  # the cache must take the entry before anything is rendered
    return "miss", {
        "scene": scene,
        "width": int(width),
        "height": int(height),
        "roughness": r,
        "spp": int(spp),
        "seed": int(seed),
        "root": root,
        "final": final,
        "replace": replace,
        "key": key,
        "expect": expect,
    }


def _check_cache_takes(root: Path) -> None:
    """HarnessError unless the cache folder ``root`` is (or can be made) a writable folder."""
    check_dir_path(root, "cache folder")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise HarnessError(
            f"cache folder {str(root)!r} cannot be created: {describe_oserror(with_path(e, root))}"
        ) from None
    probe_writable(root, "cache folder")


def _entry_meta(ctx, frame: Frame, images: dict, parts: dict) -> dict:
    """meta.json of a rendered entry (before the checksums of :func:`harness.frames.entry.write_entry`)."""
    scene, width, height, r, spp, seed = (ctx[k] for k in ("scene", "width", "height", "roughness", "spp", "seed"))
    noise = reference_noise(images["reflection"], images["reflection_seed2"], frame.reflective)
    mref = noise["mean_reflection"]
    return {
        "key": ctx["key"],
        "scene": {
            "name": scene.name,
            "content_hash": scene.content_hash(width, height, r),
            "description": scene.description,
            "source": getattr(scene, "source", "builtin"),
        },
        "width": int(width),
        "height": int(height),
        "roughness": r,
        "spp": int(spp),
        "seed": int(seed),
        "seed2": int(seed) + 1,
        "color_spp": COLOR_SPP,
        "full_spp": FULL_SPP,
        "full_max_depth": FULL_MAX_DEPTH,
        "depth_tolerance": integrators.DEFAULT_DEPTH_TOLERANCE,
        "camera": frame.camera.to_dict(),
        "versions": versions(),
        "backend": versions()["variant"],
        "integrator_version": integrators.INTEGRATOR_VERSION,
        "references_version": REFERENCES_VERSION,
        "noise": noise,
        "stats": {
            "reflective_fraction": float(frame.reflective.mean()),
            "oracle_over_reflection": (float(images["oracle"][frame.reflective].mean()) / mref if mref > 0 else 0.0),
            "color_mean": float(frame.color.mean()),
        },
        "warnings": list(getattr(scene, "warnings", [])),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        **parts,
    }


def _remove(old: Path) -> None:
    """Remove what an entry's swap left at ``old``: a folder, or a link or file (never followed)."""
    if old.is_dir() and not old.is_symlink():
        shutil.rmtree(old, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            old.unlink()


def _finish(ctx, rendered) -> tuple[Frame, References]:
    """Write the rendered entry of :func:`_prepare`'s context atomically; its Frame and References."""
    root, final, replace, expect = (ctx[k] for k in ("root", "final", "replace", "expect"))
    frame, images, f0, parts = rendered
    meta = _entry_meta(ctx, frame, images, parts)
    _clean_stale_tmp(root)
    tmp = root / f".tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}-{final.name}"
    try:
        tmp.mkdir()
        write_entry(tmp, frame, images, f0, meta)
        if os.path.lexists(final) and replace:
            atomic.exchange(tmp, final)  # atomic: the complete new entry for the old one
            old, tmp = tmp, None
            _remove(old)
        else:
            try:
                os.rename(tmp, final)
                tmp = None
            except OSError:
                if not final.is_dir():
                    raise
                # another process finished the same entry first: use theirs
                frame, refs = load_entry(final, expect)
                refs.meta["cache_hit"] = True
                return frame, refs
    except OSError as e:
        raise with_path(e, tmp if tmp is not None else final) from e
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    images["specular_albedo"] = frame.specular_albedo
    meta = dict(meta, cache_path=str(final), cache_hit=False)
    return frame, References.of(frame, images, f0, meta)
