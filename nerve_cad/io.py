"""Atomic file output: write to a temp file in the target's folder, then rename into place."""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path

__all__ = ["atomic_path"]

_CREATE_TRIES = 100


def _create_temp(path: Path) -> Path:
    """Create an empty, new temp file beside ``path``; its mode is what open() would give.

    The kernel applies the umask (0o666 & ~umask), as for any file a program creates, so
    the result is readable like a plain ``open(path, "w")`` file (mkstemp would give 0600).
    """
    folder = path.parent
    for _ in range(_CREATE_TRIES):
        tmp = folder / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(f"no free temp file name beside {path} after {_CREATE_TRIES} tries")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, mode: int | None = None):
    """Yield a temp path beside ``path``; on success it replaces ``path``, on error it goes.

    A reader never sees a half-written file, and a failed or interrupted write leaves
    whatever was there before (or nothing). The temp file exists (empty) when the block
    starts; write through its name (reopening it keeps its mode) or replace it.

    Args:
        path: the file to write; its folder must exist.
        mode: permission bits the file gets (e.g. 0o644); None: what ``open()`` would
            give a new file (0o666 less the process umask).

    Raises:
        OSError: the temp file cannot be created (folder missing or not writable), or the
            rename fails; whatever the block raises passes through after the temp file
            is removed.

    Example:
        with atomic_path("out.npz") as tmp:
            with open(tmp, "wb") as f:   # np.savez on a name would append ".npz"
                np.savez(f, a=a)
    """
    path = Path(path)
    tmp = _create_temp(path)
    try:
        yield tmp
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
