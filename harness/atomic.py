"""Atomic file writes: what a failed or interrupted run leaves is the old file, never half a new one."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomically(path, data: str | bytes) -> None:
    """Write `path` through a temporary file in the same folder and rename it into place
    (readable by everyone the umask allows: mkstemp alone would make it 0600)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
