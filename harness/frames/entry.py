"""One cache entry's files: the :class:`References` they hold, their write with checksums and
their verified read (:func:`load_entry`). The cache around them (keys, paths, the atomic swap,
rendering what is missing) is :mod:`harness.frames.cache`.

An entry holds ``gbuffer.exr`` (multi-channel; channels are indexed by name, EXR sorts them),
``color.exr``, ``specular_albedo.exr``, the lobe images of :mod:`harness.frames.render`,
``full.exr``, PNG previews and ``meta.json`` with the sha256 of every other file. A scene with a
distant emitter adds :data:`ENVIRONMENT_FILES`: ``environment.exr`` (the Frame's map) and
``environment_weight.exr`` (the lobe weight that leaves the scene); ``meta.json``'s
``environment`` names the map's source.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.frames import render
from harness.io import atomic
from harness.io.bounded import LIMITS, load_json, read_bytes
from harness.io.exr import decode_exr, exr_bytes, rgb, rgb_image
from ssct.frame import Camera, Environment, Frame

__all__ = [
    "REFERENCES_VERSION",
    "ENTRY_FILES",
    "ENVIRONMENT_FILES",
    "References",
    "CorruptEntry",
    "write_entry",
    "load_entry",
    "meta_digest",
    "read_meta",
    "read_verified",
    "sha256",
]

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
#: Files an entry holds only where its scene has a distant emitter.
ENVIRONMENT_FILES = ("environment.exr", "environment_weight.exr")


@dataclasses.dataclass(eq=False)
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
    #: lobe weight of the samples whose reflected ray leaves the scene (None: no distant emitter)
    environment_weight: np.ndarray | None = None

    @classmethod
    def of(cls, frame: Frame, images: dict, f0: np.ndarray, meta: dict) -> References:
        """The References of a rendered entry's `images` (by name, :mod:`harness.frames.render`)."""
        return cls(
            reflection=images["reflection"],
            reflection_seed2=images["reflection_seed2"],
            specular_albedo=frame.specular_albedo.copy(),
            oracle=images["oracle"],
            full=images["full"],
            meta=meta,
            f0=f0,
            visible_weight=images["visible_weight"],
            environment_weight=images.get("environment_weight"),
        )

    @property
    def ratio_oracle(self) -> np.ndarray:
        """(H, W, 3) float32: :func:`harness.frames.render.ratio_oracle` of the entry's images."""
        return render.ratio_oracle(self.oracle, self.visible_weight, self.specular_albedo)


class CorruptEntry(HarnessError):
    """A cache entry that fails its checksums or its consistency checks (names the entry and the file)."""


# ---------------------------------------------------------------------------------------------
# entry files: previews, checksums


def png_bytes(a: np.ndarray, exposure: float = 1.0) -> bytes:
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    x = np.ascontiguousarray(np.clip(np.nan_to_num(a * exposure), 0.0, 1.0), dtype=np.float32)
    ms = mi.MemoryStream()
    mi.Bitmap(x).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True).write(
        ms, mi.Bitmap.FileFormat.PNG
    )
    return bytes(ms.raw_buffer())


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def meta_digest(meta: dict) -> str:
    """sha256 of the canonical JSON of ``meta`` without its own ``meta_sha256``."""
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    return sha256(json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode())


def write_entry(tmp: Path, frame: Frame, images: dict, f0: np.ndarray, meta: dict) -> None:
    """Write every file of an entry into ``tmp``; meta.json last, with the sha256 of each file."""
    files: dict[str, str] = {}

    def put(name: str, data: bytes) -> None:
        atomic.write_file(tmp / name, data)
        files[name] = sha256(data)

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
    if frame.environment is not None:
        put("environment.exr", exr_bytes(rgb(frame.environment.radiance)))
        meta["environment"] = {"source": frame.environment.source, "shape": list(frame.environment.shape)}
    for k in (*render.lobe_images(frame.environment is not None), "full"):
        put(f"{k}.exr", exr_bytes(rgb(images[k])))
    refl = images["reflection"][frame.reflective]
    expo = 0.5 / max(float(np.percentile(refl, 99)), 1e-6) if refl.size else 1.0
    put("color.png", png_bytes(frame.color))
    put("full.png", png_bytes(images["full"]))
    put("reflection.png", png_bytes(images["reflection"], expo))
    put("oracle.png", png_bytes(images["oracle"], expo))
    meta["preview_exposure"] = expo
    meta["files"] = files
    meta["meta_sha256"] = meta_digest(meta)
    atomic.write_file(tmp / "meta.json", json.dumps(meta, indent=2, sort_keys=True, allow_nan=False))


def read_file(path: Path, name: str) -> bytes:
    """One file of the entry ``path``, read with bounds (a regular file, at most its kind's cap)."""
    try:
        return read_bytes(path / name, LIMITS[name.rsplit(".", 1)[-1]], name)
    except HarnessError as e:  # missing, a folder, a FIFO, a link to a device, too large, unreadable
        raise CorruptEntry(f"cache entry {path} is corrupt: {e}") from None


def read_verified(path: Path, meta: dict, name: str) -> bytes:
    want = meta["files"].get(name)
    if want is None:
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json lists no checksum for {name}")
    data = read_file(path, name)
    if sha256(data) != want:
        raise CorruptEntry(f"cache entry {path} is corrupt: {name} does not match its sha256 in meta.json")
    return data


def read_meta(path: Path, version: str = REFERENCES_VERSION) -> dict:
    """The entry's meta.json, read with bounds and checked: a JSON object of format `version`
    (its ``references_version``) with a checksum per file and a correct one of its own."""
    try:
        text = read_file(path, "meta.json").decode("utf-8")
    except UnicodeDecodeError:
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json is not UTF-8") from None
    try:
        meta = load_json(text, "meta.json")  # bounded nesting and integers
    except HarnessError as e:
        raise CorruptEntry(f"cache entry {path} is corrupt: {e}") from None
    if not isinstance(meta, dict):
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json is not a JSON object")
    if meta.get("references_version") != version:
        raise CorruptEntry(
            f"cache entry {path} has format {meta.get('references_version')!r}, this harness reads {version!r}"
        )
    if not isinstance(meta.get("files"), dict) or not isinstance(meta.get("meta_sha256"), str):
        raise CorruptEntry(f"cache entry {path} is corrupt: meta.json has no checksums")
    try:
        digest = meta_digest(meta)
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
    meta = read_meta(path)
    key = meta.get("key")
    if not isinstance(key, str) or not path.name.endswith("_" + key[:12]):
        raise CorruptEntry(f"cache entry {path} is corrupt: its meta.json key {key!r} does not match the entry's name")
    for k, v in (expect or {}).items():
        if meta.get(k) != v:
            raise CorruptEntry(f"cache entry {path} is corrupt: meta.json has {k} = {meta.get(k)!r}, expected {v!r}")
    blobs = {}
    extra = ENVIRONMENT_FILES if "environment" in meta else ()
    for name in (*ENTRY_FILES, *extra):  # previews too: every file of the entry is verified
        data = read_verified(path, meta, name)
        if name.endswith(".exr"):
            blobs[name] = data
    W, H = meta.get("width"), meta.get("height")
    try:
        cam = Camera.from_dict(meta["camera"])
        if (cam.width, cam.height) != (W, H):
            raise CorruptEntry(f"cache entry {path} is corrupt: camera is {cam.width}x{cam.height}, entry is {W}x{H}")

        def image(name):
            a = rgb_image(decode_exr(blobs[name]))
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
        env = _environment(path, meta, blobs)
        frame = Frame(
            cam,
            image("color.exr"),
            g["depth"],
            normal,
            g["roughness"],
            image("specular_albedo.exr"),
            g["reflective"] > 0.5,
            env,
        )
        kinds = (*render.lobe_images(env is not None), "full")
        f0 = np.stack([g["f0.R"], g["f0.G"], g["f0.B"]], axis=-1)
        refs = References.of(frame, {k: image(f"{k}.exr") for k in kinds}, f0, meta)
        for name in kinds:
            render.validate_buffer(meta.get("scene", {}).get("name", path.name), name, getattr(refs, name))
    except CorruptEntry:
        raise
    except Exception as e:
        raise CorruptEntry(f"cache entry {path} is unreadable ({type(e).__name__}: {e})") from None
    refs.meta["cache_path"] = str(path)
    return frame, refs


def _environment(path: Path, meta: dict, blobs: dict) -> Environment | None:
    """The entry's Environment (None where meta.json names none); CorruptEntry when its map
    does not have the shape meta.json gives."""
    info = meta.get("environment")
    if info is None:
        return None
    a = rgb_image(decode_exr(blobs["environment.exr"]))
    if not isinstance(info, dict) or list(a.shape[:2]) != info.get("shape"):
        raise CorruptEntry(f"cache entry {path} is corrupt: environment.exr is {a.shape[:2]}, meta.json says {info!r}")
    return Environment(a, info.get("source"))
