"""The harness's one OpenEXR codec, through Mitsuba's Bitmap (the OpenEXR library it bundles).

Every EXR is float32, scanline, one named (H, W) channel per entry of a dict, row 0 at the top.
Before the decoder sees a file, :func:`check_layout` reads its header in Python: only float
(half or float32) channels are read, and every chunk its offset table names must lie inside the
data, since the bundled decoder can spin forever on a truncated file.
OpenEXR sorts the channels by name, so always index them by name (:func:`rgb` names an
(H, W, 3) image R, G, B). Python does the file io (OSErrors name the path). Mitsuba must have a
variant selected (:func:`harness.frames.backend.init_backend`) before any of these is called.

This is the only module of :mod:`harness.io` that imports Mitsuba.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.io.atomic import write_atomically
from harness.io.bounded import LIMITS, read_bytes

__all__ = ["exr_bytes", "check_layout", "decode_exr", "read_exr", "write_exr", "rgb", "rgb_image", "EXR_MAGIC"]

#: The first four bytes of every OpenEXR file.
EXR_MAGIC = b"\x76\x2f\x31\x01"


def exr_bytes(channels: dict[str, np.ndarray]) -> bytes:
    """A float32 scanline EXR with the named (H, W) channels."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    names = list(channels)
    a = np.ascontiguousarray(np.stack([np.asarray(channels[n], np.float32) for n in names], axis=-1))
    bm = mi.Bitmap(a, mi.Bitmap.PixelFormat.MultiChannel, names)
    ms = mi.MemoryStream()
    bm.write(ms, mi.Bitmap.FileFormat.OpenEXR)
    return bytes(ms.raw_buffer())


#: Scanlines per chunk of each compression (OpenEXR's NONE, RLE, ZIPS, ZIP, PIZ, PXR24, B44, B44A, DWAA, DWAB).
_LINES = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}
_PIXEL_TYPES = {0: "UINT", 1: "HALF", 2: "FLOAT"}


def _header(data: bytes) -> tuple[dict, int]:
    """The attributes of a single-part EXR header (name -> (type, value bytes)) and where it ends."""
    attrs, pos = {}, 8
    while True:
        end = data.find(b"\0", pos)
        if end < 0:
            raise ValueError("the header is cut short")
        if end == pos:
            return attrs, pos + 1
        name = data[pos:end].decode("latin-1")
        t_end = data.find(b"\0", end + 1)
        if t_end < 0 or t_end + 5 > len(data):
            raise ValueError("the header is cut short")
        (size,) = struct.unpack_from("<i", data, t_end + 1)
        if size < 0 or t_end + 5 + size > len(data):
            raise ValueError(f"the header attribute {name!r} runs past the end of the file")
        attrs[name] = (data[end + 1 : t_end].decode("latin-1"), data[t_end + 5 : t_end + 5 + size])
        pos = t_end + 5 + size


def _channel_types(value: bytes) -> dict[str, str]:
    out, pos = {}, 0
    while pos < len(value) and value[pos] != 0:
        end = value.index(b"\0", pos)
        (ptype,) = struct.unpack_from("<i", value, end + 1)
        out[value[pos:end].decode("latin-1")] = _PIXEL_TYPES.get(ptype, f"type {ptype}")
        pos = end + 1 + 16
    return out


def check_layout(data: bytes) -> None:
    """ValueError (a short reason) unless ``data`` is an EXR whose channels are all HALF or FLOAT
    and, for a single-part scanline or one-level tiled image, whose every chunk lies inside it."""
    if data[:4] != EXR_MAGIC or len(data) < 8:
        raise ValueError("not an OpenEXR file")
    flags = data[5]
    try:
        attrs, pos = _header(data)
        types = _channel_types(attrs["channels"][1]) if "channels" in attrs else {}
        not_float = sorted(n for n, t in types.items() if t not in ("HALF", "FLOAT"))
        if not_float:
            kinds = sorted({types[n] for n in not_float})
            raise ValueError(
                f"channel{'s' if len(not_float) > 1 else ''} {', '.join(not_float)} {'are' if len(not_float) > 1 else 'is'} "
                f"{'/'.join(kinds)}; only float (HALF or FLOAT) channels are read"
            )
        if flags & 0x18 or "dataWindow" not in attrs or "compression" not in attrs:
            return  # deep or multi-part: left to the decoder
        x0, y0, x1, y1 = struct.unpack_from("<4i", attrs["dataWindow"][1])
        w, h = x1 - x0 + 1, y1 - y0 + 1
        if flags & 0x02:  # tiled
            tiles = attrs.get("tiles", ("", b""))[1]
            if len(tiles) < 9 or tiles[8] & 0x0F:  # mip- or rip-mapped: left to the decoder
                return
            tx, ty = struct.unpack_from("<2I", tiles)
            chunks, head = -(-w // max(tx, 1)) * -(-h // max(ty, 1)), 20
        else:
            chunks, head = -(-h // _LINES.get(attrs["compression"][1][0], 1)), 8
    except (ValueError, struct.error, IndexError, KeyError) as e:
        raise ValueError(str(e) if isinstance(e, ValueError) and str(e) else "its header is malformed") from None
    if w <= 0 or h <= 0 or pos + 8 * chunks > len(data):
        raise ValueError("the file is cut short (its offset table is incomplete)")
    for (off,) in struct.iter_unpack("<Q", data[pos : pos + 8 * chunks]):
        if off < pos + 8 * chunks or off + head > len(data):
            raise ValueError("the file is cut short (a chunk lies past its end)")
        (size,) = struct.unpack_from("<i", data, off + head - 4)
        if size < 0 or off + head + size > len(data):
            raise ValueError("the file is cut short (a chunk runs past its end)")


def _one_line(e: Exception) -> str:
    """Mitsuba's message without the MemoryStream it dumps: its last sentence, on one line."""
    text = " ".join(str(e).split())
    return text.rsplit(']". ', 1)[-1] or type(e).__name__


def decode_exr(data: bytes) -> dict[str, np.ndarray]:
    """Channel name -> (H, W) float32 of the EXR ``data``: ValueError from :func:`check_layout`,
    else Mitsuba's errors pass through."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    check_layout(data)
    ms = mi.MemoryStream()
    ms.write(data)
    ms.seek(0)
    bm = mi.Bitmap(ms)
    names = [bm.struct_()[i].name for i in range(bm.channel_count())]
    a = np.array(bm, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    return {n: a[..., i].copy() for i, n in enumerate(names)}


def read_exr(path: str | Path, limit: int | None = None) -> dict[str, np.ndarray]:
    """Channel name -> (H, W) float32; HarnessError naming the file when it is not a regular file
    of at most ``limit`` bytes (default 1 GiB, :mod:`harness.io.bounded`), not an EXR, has channels
    that are not float, or cannot be decoded (one line)."""
    data = read_bytes(path, LIMITS["exr"] if limit is None else limit)
    if data[:4] != EXR_MAGIC:
        raise HarnessError(f"{str(path)!r} is not an OpenEXR file")
    try:
        check_layout(data)
    except ValueError as e:
        raise HarnessError(f"{str(path)!r} cannot be read as OpenEXR: {e}") from None
    try:
        return decode_exr(data)
    except Exception as e:
        raise HarnessError(f"{str(path)!r} cannot be read as OpenEXR: {_one_line(e)}") from None


def write_exr(path: str | Path, channels: dict[str, np.ndarray]) -> None:
    """Write :func:`exr_bytes` of ``channels`` to ``path`` atomically (a reader never sees half a file)."""
    write_atomically(Path(path), exr_bytes(channels))


def rgb(a: np.ndarray) -> dict[str, np.ndarray]:
    """The channels R, G, B of an (H, W, 3) image, for :func:`exr_bytes`."""
    return {"R": a[..., 0], "G": a[..., 1], "B": a[..., 2]}


def rgb_image(channels: dict[str, np.ndarray]) -> np.ndarray:
    """The (H, W, 3) image of the channels R, G, B (:func:`decode_exr`'s): the inverse of :func:`rgb`."""
    return np.stack([channels["R"], channels["G"], channels["B"]], axis=-1)
