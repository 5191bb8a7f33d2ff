"""The harness's one OpenEXR codec, through Mitsuba's Bitmap (the OpenEXR library it bundles).

Every EXR is float32, scanline, one named (H, W) channel per entry of a dict, row 0 at the top.
OpenEXR sorts the channels by name, so always index them by name (:func:`rgb` names an
(H, W, 3) image R, G, B). Python does the file io (OSErrors name the path). Mitsuba must have a
variant selected (:func:`harness.frames.backend.init_backend`) before any of these is called.

This is the only module of :mod:`harness.io` that imports Mitsuba.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.errors import HarnessError

__all__ = ["exr_bytes", "decode_exr", "read_exr", "write_exr", "rgb", "EXR_MAGIC"]

#: The first four bytes of every OpenEXR file.
EXR_MAGIC = b"\x76\x2f\x31\x01"


def exr_bytes(channels: dict[str, np.ndarray]) -> bytes:
    """A float32 scanline EXR with the named (H, W) channels."""
    import mitsuba as mi

    names = list(channels)
    a = np.ascontiguousarray(np.stack([np.asarray(channels[n], np.float32) for n in names], axis=-1))
    bm = mi.Bitmap(a, mi.Bitmap.PixelFormat.MultiChannel, names)
    ms = mi.MemoryStream()
    bm.write(ms, mi.Bitmap.FileFormat.OpenEXR)
    return bytes(ms.raw_buffer())


def decode_exr(data: bytes) -> dict[str, np.ndarray]:
    """Channel name -> (H, W) float32 of the EXR ``data`` (Mitsuba's errors pass through)."""
    import mitsuba as mi

    ms = mi.MemoryStream()
    ms.write(data)
    ms.seek(0)
    bm = mi.Bitmap(ms)
    names = [bm.struct_()[i].name for i in range(bm.channel_count())]
    a = np.array(bm, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    return {n: a[..., i].copy() for i, n in enumerate(names)}


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """Channel name -> (H, W) float32; HarnessError naming the file when it is not a readable EXR."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise HarnessError(f"{str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise HarnessError(f"{str(path)!r} is a folder, not an EXR file") from None
    except OSError as e:
        from harness.io.atomic import describe_oserror, with_path

        raise HarnessError(f"cannot read {describe_oserror(with_path(e, path))}") from None
    if data[:4] != EXR_MAGIC:
        raise HarnessError(f"{str(path)!r} is not an OpenEXR file")
    try:
        return decode_exr(data)
    except Exception as e:
        raise HarnessError(f"{str(path)!r} cannot be read as OpenEXR: {e}") from None


def write_exr(path: str | Path, channels: dict[str, np.ndarray]) -> None:
    """Write :func:`exr_bytes` of ``channels`` to ``path`` atomically (a reader never sees half a file)."""
    from harness.io.atomic import write_atomically

    write_atomically(Path(path), exr_bytes(channels))


def rgb(a: np.ndarray) -> dict[str, np.ndarray]:
    """The channels R, G, B of an (H, W, 3) image, for :func:`exr_bytes`."""
    return {"R": a[..., 0], "G": a[..., 1], "B": a[..., 2]}
