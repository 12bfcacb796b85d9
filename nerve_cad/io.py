"""Atomic file output: write to a temp file in the target's folder, then rename into place."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_path"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temp path beside ``path``; on success it replaces ``path``, on error it goes.

    A reader never sees a half-written file, and a failed or interrupted write leaves
    whatever was there before (or nothing).

    Example:
        with atomic_path("out.npz") as tmp:
            np.savez(tmp, a=a)   # write through the name, not "out.npz"
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
