"""Mitsuba references for a scene, rendered once and cached by content.

``get_references(scene, W, H, roughness)`` returns the Frame the methods
consume and the :class:`References` they are scored against; what each image
is and how it is rendered is :mod:`harness.frames.render`. This module holds
the cache: keys, entry paths, the atomic write of an entry, its verified read.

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
import dataclasses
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

import numpy as np

from harness.errors import HarnessError
from harness.frames import cluster, distributed, render
from harness.frames.adaptive import ADAPTIVE_VERSION, NOISE_TARGET
from harness.frames.backend import ensure_backend
from harness.frames.cache_guard import check_camera, scene_camera
from harness.frames.noise import reference_noise
from harness.frames.render import COLOR_SPP, DEFAULT_SPP, FULL_MAX_DEPTH, FULL_SPP
from harness.io.exr import decode_exr, exr_bytes, rgb
from harness.io.labels import roughness_label
from ssct.frame import Camera, Frame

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

#: Bump when the layout or the meaning of a cache entry changes (the history: CHANGELOG.md).
REFERENCES_VERSION = "references-3"
#: Files of an entry besides meta.json.
ENTRY_FILES = (
    "gbuffer.exr",
    "color.exr",
    "specular_albedo.exr",
    "reflection.exr",
    "reflection_seed2.exr",
    "oracle.exr",
    "visible_weight.exr",
    "full.exr",
    "color.png",
    "full.png",
    "reflection.png",
    "oracle.png",
)

_REPO = Path(__file__).resolve().parents[2]


@dataclasses.dataclass(eq=False)
class References:
    """Reference images of one Frame, each (H, W, 3) float32 linear radiance.

    ``reflection`` is what ``specular_albedo * method.radiance`` is scored
    against; ``reflection_seed2`` is the same render with another seed (the
    noise floor); ``full`` a path-traced image for context; ``f0`` the Schlick
    F0 of the lobe (extra). ``meta`` is the entry's meta.json (plus
    ``cache_path`` and ``cache_hit``). Two screen-space limits, neither a bound on every method
    (:mod:`harness.frames.render`): ``oracle``, the lobe integral of the colour buffer over the
    hits visible on screen, 0 elsewhere (methods that count misses as 0), and :attr:`ratio_oracle`,
    that integral renormalised to the whole lobe (methods that renormalise what they found)."""

    reflection: np.ndarray
    reflection_seed2: np.ndarray
    specular_albedo: np.ndarray
    oracle: np.ndarray
    full: np.ndarray
    meta: dict
    f0: np.ndarray | None = None
    visible_weight: np.ndarray | None = None  #: lobe weight of the oracle's samples visible on screen

    @property
    def ratio_oracle(self) -> np.ndarray:
        """(H, W, 3) float32: :func:`harness.frames.render.ratio_oracle` of the entry's images."""
        return render.ratio_oracle(self.oracle, self.visible_weight, self.specular_albedo)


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
    import mitsuba as mi

    from harness.frames import gbuffer
    from harness.frames.integrators import DEFAULT_DEPTH_TOLERANCE, INTEGRATOR_VERSION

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
        "depth_tolerance": DEFAULT_DEPTH_TOLERANCE,
        "integrators": INTEGRATOR_VERSION,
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


class CorruptEntry(HarnessError):
    """A cache entry that fails its checksums or its consistency checks (names the entry and the file)."""


# ---------------------------------------------------------------------------------------------
# entry files: previews, checksums


def _png_bytes(a: np.ndarray, exposure: float = 1.0) -> bytes:
    import mitsuba as mi

    x = np.ascontiguousarray(np.clip(np.nan_to_num(a * exposure), 0.0, 1.0), dtype=np.float32)
    ms = mi.MemoryStream()
    mi.Bitmap(x).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True).write(
        ms, mi.Bitmap.FileFormat.PNG
    )
    return bytes(ms.raw_buffer())


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _meta_digest(meta: dict) -> str:
    """sha256 of the canonical JSON of ``meta`` without its own ``meta_sha256``."""
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    return _sha256(json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode())


def _write_entry(tmp: Path, frame: Frame, images: dict, f0: np.ndarray, meta: dict) -> None:
    """Write every file of an entry into ``tmp``; meta.json last, with the sha256 of each file."""
    from harness.io.atomic import write_file

    files: dict[str, str] = {}

    def put(name: str, data: bytes) -> None:
        write_file(tmp / name, data)
        files[name] = _sha256(data)

    put(
        "gbuffer.exr",
        exr_bytes(
            {
                "depth": frame.depth,
                "normal.X": frame.normal[..., 0],
                "normal.Y": frame.normal[..., 1],
                "normal.Z": frame.normal[..., 2],
                "roughness": frame.roughness,
                "reflective": frame.reflective.astype(np.float32),
                "f0.R": f0[..., 0],
                "f0.G": f0[..., 1],
                "f0.B": f0[..., 2],
            }
        ),
    )
    put("color.exr", exr_bytes(rgb(frame.color)))
    put("specular_albedo.exr", exr_bytes(rgb(frame.specular_albedo)))
    for k in (*render.LOBE_IMAGES, "full"):
        put(f"{k}.exr", exr_bytes(rgb(images[k])))
    refl = images["reflection"][frame.reflective]
    expo = 0.5 / max(float(np.percentile(refl, 99)), 1e-6) if refl.size else 1.0
    put("color.png", _png_bytes(frame.color))
    put("full.png", _png_bytes(images["full"]))
    put("reflection.png", _png_bytes(images["reflection"], expo))
    put("oracle.png", _png_bytes(images["oracle"], expo))
    meta["preview_exposure"] = expo
    meta["files"] = files
    meta["meta_sha256"] = _meta_digest(meta)
    write_file(tmp / "meta.json", json.dumps(meta, indent=2, sort_keys=True, allow_nan=False))


def _read_file(path: Path, name: str) -> bytes:
    """One file of the entry ``path``, read with bounds (a regular file, at most its kind's cap)."""
    from harness.io.bounded import LIMITS, read_bytes

    try:
        return read_bytes(path / name, LIMITS[name.rsplit(".", 1)[-1]], name)
    except HarnessError as e:  # missing, a folder, a FIFO, a link to a device, too large, unreadable
        raise CorruptEntry(f"cache entry {path} is corrupt: {e}") from None


def _read_verified(path: Path, meta: dict, name: str) -> bytes:
    want = meta["files"].get(name)
    if want is None:
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json lists no checksum for {name}")
    data = _read_file(path, name)
    if _sha256(data) != want:
        raise CorruptEntry(f"cache entry {path} is corrupt: {name} does not match its sha256 in meta.json")
    return data


def _read_meta(path: Path) -> dict:
    from harness.io.bounded import load_json

    try:
        text = _read_file(path, "meta.json").decode("utf-8")
    except UnicodeDecodeError:
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json is not UTF-8") from None
    try:
        meta = load_json(text, "meta.json")  # bounded nesting and integers
    except HarnessError as e:
        raise CorruptEntry(f"cache entry {path} is corrupt: {e}") from None
    if not isinstance(meta, dict):
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json is not a JSON object")
    if meta.get("references_version") != REFERENCES_VERSION:
        raise CorruptEntry(
            f"cache entry {path} has format {meta.get('references_version')!r}, this harness "
            f"reads {REFERENCES_VERSION!r}"
        )
    if not isinstance(meta.get("files"), dict) or not isinstance(meta.get("meta_sha256"), str):
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json has no checksums")
    try:
        digest = _meta_digest(meta)
    except ValueError:  # NaN or Inf edited into it
        digest = None
    if digest != meta["meta_sha256"]:
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json does not match its own sha256 (meta_sha256)")
    return meta


def load_entry(path: str | os.PathLike, expect: dict | None = None) -> tuple[Frame, References]:
    """Read a cache entry, verifying every file against its sha256 in meta.json, meta.json against
    its own, the entry's name against its key, and (``expect``: {field: value}, e.g. key, width,
    height, roughness, spp, seed) the meta against the request. Raises :class:`CorruptEntry` (a
    HarnessError naming the entry and the file) when any check fails or the entry is unreadable."""
    path = Path(path)
    meta = _read_meta(path)
    key = meta.get("key")
    if not isinstance(key, str) or not path.name.endswith("_" + key[:12]):
        raise CorruptEntry(f"cache entry {path} is corrupt: its meta.json key {key!r} does not match the entry's name")
    for k, v in (expect or {}).items():
        if meta.get(k) != v:
            raise CorruptEntry(f"cache entry {path} is corrupt: meta.json has {k} = {meta.get(k)!r}, expected {v!r}")
    blobs = {}
    for name in ENTRY_FILES:  # previews too: every file of the entry is verified
        data = _read_verified(path, meta, name)
        if name.endswith(".exr"):
            blobs[name] = data
    W, H = meta.get("width"), meta.get("height")
    try:
        cam = Camera.from_dict(meta["camera"])
        if (cam.width, cam.height) != (W, H):
            raise CorruptEntry(f"cache entry {path} is corrupt: camera is {cam.width}x{cam.height}, entry is {W}x{H}")

        def rgb(name):
            ch = decode_exr(blobs[name])
            a = np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)
            if a.shape != (H, W, 3):
                raise CorruptEntry(
                    f"cache entry {path} is corrupt: {name} is {a.shape[1]}x{a.shape[0]}, entry is {W}x{H}"
                )
            return a

        g = decode_exr(blobs["gbuffer.exr"])
        if g["depth"].shape != (H, W):
            raise CorruptEntry(
                f"cache entry {path} is corrupt: gbuffer.exr is {g['depth'].shape[1]}x"
                f"{g['depth'].shape[0]}, entry is {W}x{H}"
            )
        normal = np.stack([g["normal.X"], g["normal.Y"], g["normal.Z"]], axis=-1)
        frame = Frame(
            cam, rgb("color.exr"), g["depth"], normal, g["roughness"], rgb("specular_albedo.exr"), g["reflective"] > 0.5
        )
        refs = References(
            reflection=rgb("reflection.exr"),
            reflection_seed2=rgb("reflection_seed2.exr"),
            specular_albedo=frame.specular_albedo.copy(),
            oracle=rgb("oracle.exr"),
            full=rgb("full.exr"),
            meta=meta,
            f0=np.stack([g["f0.R"], g["f0.G"], g["f0.B"]], axis=-1),
            visible_weight=rgb("visible_weight.exr"),
        )
        for name in (*render.LOBE_IMAGES, "full"):
            render.validate_buffer(meta.get("scene", {}).get("name", path.name), name, getattr(refs, name))
    except CorruptEntry:
        raise
    except Exception as e:
        raise CorruptEntry(f"cache entry {path} is unreadable ({type(e).__name__}: {e})") from None
    refs.meta["cache_path"] = str(path)
    return frame, refs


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
    from harness.io.atomic import check_dir_path, describe_oserror, probe_writable, with_path

    check_dir_path(root, "cache folder")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise HarnessError(
            f"cache folder {str(root)!r} cannot be created: {describe_oserror(with_path(e, root))}"
        ) from None
    probe_writable(root, "cache folder")


def _entry_meta(ctx, frame: Frame, images: dict, parts: dict) -> dict:
    """meta.json of a rendered entry (before the checksums of :func:`_write_entry`)."""
    from harness.frames.backend import versions
    from harness.frames.integrators import DEFAULT_DEPTH_TOLERANCE, INTEGRATOR_VERSION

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
        "depth_tolerance": DEFAULT_DEPTH_TOLERANCE,
        "camera": frame.camera.to_dict(),
        "versions": versions(),
        "backend": versions()["variant"],
        "integrator_version": INTEGRATOR_VERSION,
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
        _write_entry(tmp, frame, images, f0, meta)
        if os.path.lexists(final) and replace:
            from harness.io.atomic import exchange

            exchange(tmp, final)  # atomic: the complete new entry for the old one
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
        from harness.io.atomic import with_path

        raise with_path(e, tmp if tmp is not None else final) from e
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    images["specular_albedo"] = frame.specular_albedo
    meta = dict(meta, cache_path=str(final), cache_hit=False)
    refs = References(
        reflection=images["reflection"],
        reflection_seed2=images["reflection_seed2"],
        specular_albedo=frame.specular_albedo.copy(),
        oracle=images["oracle"],
        full=images["full"],
        meta=meta,
        f0=f0,
        visible_weight=images["visible_weight"],
    )
    return frame, refs
