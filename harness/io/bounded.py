"""Every file the harness reads from a user or from the cache, read with bounds.

* :func:`read_bytes` (and :func:`read_text`): only a regular file is read (opened with
  ``O_NONBLOCK`` and checked with ``fstat``, so a FIFO, a socket or a symbolic link to
  ``/dev/zero`` is refused at once instead of hanging or filling memory), and at most a cap of
  bytes per kind (:data:`LIMITS`): a larger file is refused before it is read.
* :func:`load_json` and :func:`load_toml`: parsed with a nesting limit (:data:`MAX_DEPTH`, checked
  on the text before the parser recurses) and an integer-size limit (JSON integers of at most
  :data:`MAX_INT_DIGITS` digits, TOML integers within 64 bits as the TOML spec has them), so
  hostile nesting or a 100k-digit integer is one message, not a RecursionError or a ValueError.

Each violation is a :class:`harness.errors.HarnessError` whose one-line message starts with the
caller's ``label`` (a name for the file, e.g. ``"thresholds file 'ci.toml'"``; by default the
path), so a command exits 2 naming the file. Nothing here imports Mitsuba.
"""

from __future__ import annotations

import errno
import io
import json
import os
import re
import stat
from pathlib import Path

import numpy as np
import tomllib

from harness.errors import HarnessError
from harness.io.atomic import describe_oserror, with_path

__all__ = [
    "LIMITS",
    "MAX_DEPTH",
    "MAX_INT_DIGITS",
    "read_bytes",
    "read_text",
    "load_json",
    "load_toml",
    "read_json",
    "read_toml",
    "read_npz",
]

MiB = 1 << 20
#: The largest file of each kind the harness reads, in bytes.
LIMITS = {
    "json": 16 * MiB,  # meta.json, timings.json, results.json, a baseline's metadata
    "toml": 1 * MiB,  # thresholds.toml
    "xml": 64 * MiB,  # a --scene-file
    "exr": 1 << 30,  # a cache entry's images, an external radiance.exr / coverage.exr
    "png": 256 * MiB,  # a cache entry's previews
    "npz": 1 << 30,  # a baseline (and the sum of its members, uncompressed)
}
#: The deepest nesting of arrays and tables/objects a JSON or TOML file may have (the harness's
#: own files nest at most 5 deep).
MAX_DEPTH = 64
#: Digits of the largest JSON integer read (a 64-bit integer has at most 19).
MAX_INT_DIGITS = 20
_INT64 = (-(2**63), 2**63 - 1)

_KINDS = {
    stat.S_IFIFO: "a FIFO",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
    stat.S_IFDIR: "a folder",
}


def _size(n: int) -> str:
    return f"{n / MiB:g} MiB" if n >= MiB else f"{n} bytes"


def read_bytes(path, limit: int, label: str | None = None, *, head: bool = False) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them; HarnessError naming
    ``label`` (default: the path) when it is missing, not a regular file, larger, or unreadable.
    ``head``: its first ``limit`` bytes, however large it is."""
    path = Path(path)
    label = label or repr(str(path))
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        what = "a dangling symbolic link" if path.is_symlink() else None
        raise HarnessError(f"{label} is {what}" if what else f"{label} does not exist") from None
    except OSError as e:
        if e.errno == errno.ENXIO:  # a socket
            raise HarnessError(f"{label} is a socket, not a regular file") from None
        raise HarnessError(f"cannot read {label}: {describe_oserror(with_path(e, path))}") from None
    try:
        st = os.fstat(fd)
        kind = stat.S_IFMT(st.st_mode)
        if kind != stat.S_IFREG:
            raise HarnessError(
                f"{label} is {_KINDS[kind]}, not a regular file" if kind in _KINDS else f"{label} is not a regular file"
            )
        if st.st_size > limit and not head:
            raise HarnessError(f"{label} is {_size(st.st_size)}, more than the {_size(limit)} it may have")
        chunks, n = [], 0
        while n <= limit:
            b = os.read(fd, min(limit + 1 - n, 16 * MiB))
            if not b:
                break
            chunks.append(b)
            n += len(b)
    except OSError as e:
        raise HarnessError(f"cannot read {label}: {describe_oserror(with_path(e, path))}") from None
    finally:
        os.close(fd)
    if head:
        return b"".join(chunks)[:limit]
    if n > limit:  # it grew while being read
        raise HarnessError(f"{label} is more than the {_size(limit)} it may have")
    return b"".join(chunks)


def read_text(path, limit: int, label: str | None = None) -> str:
    """:func:`read_bytes` decoded as UTF-8 (HarnessError naming ``label`` when it is not)."""
    label = label or repr(str(Path(path)))
    data = read_bytes(path, limit, label)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise HarnessError(f"{label} is not UTF-8 text ({e.reason} at byte {e.start})") from None


_OPEN = frozenset(b"[{")


def _depth(brackets: str) -> int:
    """The deepest nesting of a string of only ``[]{}`` characters."""
    if not brackets:
        return 0
    b = np.frombuffer(brackets.encode("ascii"), np.uint8)
    step = np.where(np.isin(b, list(_OPEN)), 1, -1).astype(np.int32)
    return int(np.cumsum(step, dtype=np.int32).max())


_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")


class _IntTooLong(ValueError):
    pass


def _json_int(s: str) -> int:
    if len(s.lstrip("-")) > MAX_INT_DIGITS:
        raise _IntTooLong(s)
    return int(s)


def load_json(text: str, label: str, max_depth: int = MAX_DEPTH):
    """``json.loads(text)`` with the nesting and integer limits; HarnessError naming ``label``.
    Non-finite constants (NaN, Infinity) are read as Python's json reads them."""
    d = _depth(_NOT_BRACKET.sub("", _JSON_STRING.sub("", text)))
    if d > max_depth:
        raise HarnessError(f"{label} nests {d} levels deep, more than the {max_depth} it may")
    try:
        return json.loads(text, parse_int=_json_int)
    except _IntTooLong as e:
        raise HarnessError(
            f"{label} holds an integer of {len(str(e).lstrip('-'))} digits, more than the {MAX_INT_DIGITS} it may"
        ) from None
    except json.JSONDecodeError as e:
        raise HarnessError(f"{label} is not JSON (JSONDecodeError: {e})") from None
    except (ValueError, RecursionError) as e:
        raise HarnessError(f"{label} is not JSON ({type(e).__name__}: {str(e)[:200]})") from None


_TOML_SKIP = re.compile(
    r'"""(?:[^\\]|\\.)*?"""|\'\'\'.*?\'\'\'|"[^"\\\n]*(?:\\.[^"\\\n]*)*"|\'[^\'\n]*\'|#[^\n]*', re.S
)
_LONG_NUMBER = re.compile(r"[0-9_]{100,}")
_KEY_CHARS = re.compile(r"[A-Za-z0-9_\- \t]+")  # what separates the dots of a dotted key


def _toml_walk(doc, label: str, max_depth: int) -> None:
    """HarnessError when a parsed TOML document nests deeper than ``max_depth`` (dotted keys nest
    without brackets) or holds an integer outside 64 bits."""
    stack = [(doc, 1, "")]
    while stack:
        v, depth, where = stack.pop()
        if isinstance(v, (dict, list)):
            if depth > max_depth:
                raise HarnessError(f"{label} nests more than the {max_depth} levels it may (at {where[:80]})")
            items = v.items() if isinstance(v, dict) else enumerate(v)
            stack.extend((x, depth + 1, f"{where}.{k}" if where else str(k)) for k, x in items)
        elif isinstance(v, int) and not isinstance(v, bool) and not _INT64[0] <= v <= _INT64[1]:
            raise HarnessError(f"{label}: {where[:80]} is an integer outside 64 bits (TOML integers are 64-bit)")


def load_toml(text: str, label: str, max_depth: int = MAX_DEPTH) -> dict:
    """``tomllib.loads(text)`` with the nesting and integer limits; HarnessError naming ``label``."""
    bare = _TOML_SKIP.sub("", text)
    d = _depth(_NOT_BRACKET.sub("", bare))
    if d > max_depth:
        raise HarnessError(f"{label} nests {d} levels deep, more than the {max_depth} it may")
    dots = max((len(m) for m in re.findall(r"\.+", _KEY_CHARS.sub("", bare))), default=0)
    if dots >= max_depth:  # a.b.c...: tables nested by dotted keys, quadratic in tomllib
        raise HarnessError(f"{label} has a dotted key of {dots + 1} parts, more than the {max_depth} it may")
    if _LONG_NUMBER.search(bare):
        raise HarnessError(f"{label} holds a number of 100 digits or more (TOML integers are 64-bit)")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise HarnessError(f"{label} is not valid TOML: {e}") from None
    except (ValueError, RecursionError) as e:
        raise HarnessError(f"{label} is not valid TOML ({type(e).__name__}: {str(e)[:200]})") from None
    _toml_walk(doc, label, max_depth)
    return doc


def read_json(path, label: str | None = None, limit: int = LIMITS["json"]):
    """:func:`read_text` then :func:`load_json`."""
    label = label or repr(str(Path(path)))
    return load_json(read_text(path, limit, label), label)


def read_toml(path, label: str | None = None, limit: int = LIMITS["toml"]) -> dict:
    """:func:`read_text` then :func:`load_toml`."""
    label = label or repr(str(Path(path)))
    return load_toml(read_text(path, limit, label), label)


def read_npz(path, names, label: str | None = None, limit: int = LIMITS["npz"], optional=()) -> dict:
    """The members ``names`` of the ``.npz`` at ``path`` as numpy arrays, and those of ``optional``
    it holds, read with bounds: a regular file of at most ``limit`` bytes whose members also unpack
    to at most ``limit``, no pickles. HarnessError naming ``label`` when it is larger, not an npz,
    or lacks a member of ``names``."""
    label = label or repr(str(Path(path)))
    data = read_bytes(path, limit, label)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if sum(i.file_size for i in z.zip.infolist()) > limit:
                raise HarnessError(f"{label} unpacks to more than {limit >> 20} MiB")
            missing = [k for k in names if k not in z.files]
            if missing:
                raise HarnessError(f"{label} has no {', '.join(missing)}")
            return {k: np.asarray(z[k]) for k in (*names, *(k for k in optional if k in z.files))}
    except HarnessError:
        raise
    except Exception as e:
        raise HarnessError(f"{label} is unreadable: {type(e).__name__}: {e}") from None
