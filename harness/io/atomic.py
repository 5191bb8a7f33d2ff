"""Atomic writes, and the checks that run before any work.

* :func:`write_atomically`: one file through a temporary file in the same folder and a rename:
  what a failed or interrupted run leaves is the old file, never half a new one.
* :func:`write_set`: a report (several files) as a set: every file is written into a temporary
  sibling folder, which is then swapped with the old folder in one ``renameat2(RENAME_EXCHANGE)``,
  so a failure or a kill at any point leaves the previous report whole (or the new one whole).
* :func:`exchange`: that atomic swap of two paths (two renames where the kernel lacks it).
* :func:`check_out_dir`, :func:`check_out_file`, :func:`check_dir_path`, :func:`probe_writable`:
  the pre-flight checks the commands run before rendering anything.
* :func:`describe_oserror`: one line naming the path and the cause of an ``OSError``.

Every ``OSError`` raised here carries the path it concerns (``.filename``).
"""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
import tempfile
import uuid
from collections.abc import Mapping
from pathlib import Path

from harness.errors import HarnessError

__all__ = [
    "write_atomically",
    "write_file",
    "write_set",
    "exchange",
    "check_out_dir",
    "check_out_file",
    "check_dir_path",
    "probe_writable",
    "describe_oserror",
    "with_path",
]


def with_path(e: OSError, path) -> OSError:
    """``e`` with ``.filename`` set to ``path`` when the OS left it out (write(2) errors do)."""
    if getattr(e, "filename", None) is None:
        try:
            e.filename = str(path)
        except (AttributeError, TypeError):
            pass
    return e


def describe_oserror(e: OSError) -> str:
    """``'<path>': <strerror> (<ENAME>)`` in one line."""
    cause = e.strerror or str(e) or type(e).__name__
    name = errno.errorcode.get(e.errno or 0)
    if name:
        cause = f"{cause} ({name})"
    paths = [p for p in (getattr(e, "filename", None), getattr(e, "filename2", None)) if p is not None]
    where = " -> ".join(repr(os.fsdecode(p)) for p in paths)
    return f"{where}: {cause}" if where else cause


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def write_file(path, data: str | bytes) -> None:
    """Write ``data`` to a new file ``path`` (no rename); OSErrors name ``path``."""
    path = Path(path)
    try:
        with open(path, "xb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
    except OSError as e:
        raise with_path(e, path) from e


def write_atomically(path, data: str | bytes) -> None:
    """Write `path` through a temporary file in the same folder and rename it into place
    (readable by everyone the umask allows: mkstemp alone would make it 0600)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:64]}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise with_path(e, path) from e
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise with_path(e, path) from e
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# -- atomic swap of two paths --------------------------------------------------------------------------

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
_renameat2 = None


def _libc_renameat2():
    global _renameat2
    if _renameat2 is None:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            f = libc.renameat2
            f.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
            f.restype = ctypes.c_int
            _renameat2 = f
        except (AttributeError, OSError):
            _renameat2 = False
    return _renameat2


def _exchange_syscall(a: Path, b: Path) -> bool:
    """renameat2(a, b, RENAME_EXCHANGE); False where the kernel, libc or file system lacks it."""
    f = _libc_renameat2()
    if not f:
        return False
    if f(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b), None, str(a))


def exchange(a, b) -> None:
    """Swap the paths ``a`` and ``b`` (both exist, same file system): atomically with
    ``renameat2(RENAME_EXCHANGE)``; else by three renames, which put everything back on failure
    (a kill between them leaves ``b`` missing and both folders under their other names)."""
    a, b = Path(a), Path(b)
    if _exchange_syscall(a, b):
        return
    side = b.with_name(f".{b.name[:32]}.swap-{uuid.uuid4().hex[:8]}")
    os.rename(b, side)
    try:
        os.rename(a, b)
    except BaseException:
        os.rename(side, b)
        raise
    os.rename(side, a)


# -- report sets -----------------------------------------------------------------------------------------


def _carry(src: Path, dst: Path) -> None:
    """Recreate ``src`` at ``dst`` with hard links (copies where a link is refused)."""
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        dst.mkdir()
        shutil.copymode(src, dst)
        for child in src.iterdir():
            _carry(child, dst / child.name)
    else:
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)


def write_set(out_dir, files: Mapping[str, str | bytes]) -> list[Path]:
    """Write ``files`` ({relative name: content}) as one set into ``out_dir``; return their paths.

    ``out_dir`` is resolved first (``.``, ``..``, a link: the real folder). The files go into a
    temporary sibling folder (``.<name>.set-*``, in the real folder's parent, never inside it)
    together with hard links of everything else ``out_dir`` holds (other reports, sentinels: kept
    as they are), and the two folders are then swapped atomically; a process whose current folder
    was ``out_dir`` or below it follows the swap. A failure or a kill at any point leaves ``out_dir`` as it
    was (a killed run may leave the hidden sibling behind; it is never read). Where ``out_dir`` is
    itself a mount point (it cannot be renamed), the files are written into a temporary folder
    inside it first and then renamed into place one by one: a full disk still changes nothing,
    but a kill during those renames can leave a mixed set.
    """
    out = Path(out_dir).resolve()  # `.`, `..`, a link: the folder itself (a link is kept), beside its parent's others
    if out.exists() and not out.is_dir():
        raise HarnessError(f"--out {str(out)!r} exists and is not a folder")
    names = list(files)
    for n in names:
        if Path(n).is_absolute() or ".." in Path(n).parts:
            raise ValueError(f"report file name {n!r} must be relative")
    tops = {Path(n).parts[0] for n in names}
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise with_path(e, out.parent) from e
    if out.is_dir() and os.path.ismount(out):
        return _write_set_in_place(out, files)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name[:32]}.set-", dir=out.parent))
    except OSError as e:
        raise with_path(e, out.parent) from e
    try:
        _fill(tmp, files)
        if out.is_dir():
            for child in out.iterdir():
                if child.name not in tops:
                    _carry(child, tmp / child.name)
            shutil.copymode(out, tmp)
            cwd = _cwd_inside(out)
            exchange(tmp, out)  # tmp now names the previous report
            old, tmp = tmp, None
            if cwd is not None:
                _follow(cwd, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.chmod(tmp, 0o777 & ~_umask())
            os.rename(tmp, out)
            tmp = None
    except OSError as e:
        raise with_path(e, out) from e
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in names]


def _fill(tmp: Path, files: Mapping[str, str | bytes]) -> None:
    """Write every file of a set into the temporary folder ``tmp``, with the umask's permissions."""
    for n, data in files.items():
        p = tmp / n
        p.parent.mkdir(parents=True, exist_ok=True)
        write_file(p, data)
        os.chmod(p, 0o666 & ~_umask())


def _cwd_inside(out: Path) -> str | None:
    """The current folder when it is ``out`` or lies below it (the swap moves it), else None."""
    try:
        cwd = Path.cwd()
    except OSError:
        return None
    return str(cwd) if cwd == out or out in cwd.parents else None


def _follow(cwd: str, out: Path) -> None:
    """After the swap, make the process's current folder the one now at ``cwd`` (the new set's)."""
    for where in (cwd, out):
        try:
            os.chdir(where)
            return
        except OSError:
            continue


def _write_set_in_place(out: Path, files: Mapping[str, str | bytes]) -> list[Path]:
    try:
        tmp = Path(tempfile.mkdtemp(prefix=".set-", dir=out))
    except OSError as e:
        raise with_path(e, out) from e
    try:
        _fill(tmp, files)
        for n in files:
            (out / n).parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / n, out / n)
    except OSError as e:
        raise with_path(e, out) from e
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in files]


# -- pre-flight checks -----------------------------------------------------------------------------------


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        if p.parent == p:
            break
        p = p.parent
    return p


def _check_names(path: Path, flag: str, anchor: Path) -> None:
    """Every component that does not exist yet must fit NAME_MAX of the file system at ``anchor``."""
    try:
        name_max = os.pathconf(anchor if anchor.is_dir() else anchor.parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    rel = path.relative_to(anchor) if path != anchor else Path()
    for part in rel.parts:
        if len(os.fsencode(part)) > name_max:
            raise HarnessError(
                f"{flag} {str(path)!r}: the name {part[:24]!r}... is {len(os.fsencode(part))} bytes "
                f"long; the file system allows {name_max} (ENAMETOOLONG)"
            )


def check_dir_path(path, flag: str) -> Path:
    """``path`` is a folder or could be made one: no part of it is a file. Nothing is created."""
    path = Path(path).absolute()
    anchor = _nearest_existing(path)
    if anchor.exists() and not anchor.is_dir():
        if anchor == path:
            raise HarnessError(f"{flag} {str(path)!r} exists and is not a folder")
        raise HarnessError(f"{flag} {str(path)!r}: {str(anchor)!r} is a file, not a folder (ENOTDIR)")
    _check_names(path, flag, anchor)
    return anchor


def probe_writable(folder, flag: str, target=None) -> None:
    """Create and remove an empty file in the existing ``folder``: HarnessError naming ``target``
    (default: the folder) and the cause when the file system refuses (read-only, permissions)."""
    folder = Path(folder)
    target = folder if target is None else target
    try:
        _probe(folder)
    except OSError as e:
        raise HarnessError(
            f"{flag} {str(target)!r} is not writable: {describe_oserror(with_path(e, folder))}"
        ) from None


def _probe(folder: Path) -> None:
    """Create and remove an empty file in ``folder`` (the tests inject read-only file systems here)."""
    probe = folder / f".ssct-probe-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    os.close(fd)
    os.unlink(probe)


def check_out_dir(path, flag: str = "--out") -> None:
    """An output folder: not a file, names that fit, and writable where its set will be written
    (its parent, for the sibling folder, and itself when it exists)."""
    path = Path(path).absolute()
    anchor = check_dir_path(path, flag)
    probe_writable(anchor, flag, path)
    real = path.resolve()  # `.` and `..`: the set is written beside the real folder, in its parent
    if anchor == path and real.parent != real:
        probe_writable(real.parent, flag, path)


def check_out_file(path, flag: str) -> None:
    """An output file (``--json``): not a folder, names that fit, its folder writable."""
    path = Path(path).absolute()
    if path.is_dir():
        raise HarnessError(f"{flag} {str(path)!r} is a folder")
    anchor = check_dir_path(path.parent, flag)
    _check_names(path, flag, _nearest_existing(path))
    probe_writable(anchor, flag, path)
