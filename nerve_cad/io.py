"""Atomic file output: write to a temp file in the target's folder, then rename into place.

Temp files are named ``.{name}.{pid}-{8 hex}.tmp`` (the writer's process id), so that
:func:`remove_stale_temps` can tell the leftovers of a killed writer from a live one's.
"""

from __future__ import annotations

import contextlib
import glob
import os
import secrets
from pathlib import Path

__all__ = ["atomic_path", "atomic_open", "check_output_file", "check_output_folder",
           "remove_stale_temps"]

_CREATE_TRIES = 100


def _create_temp(path: Path) -> Path:
    """Create an empty, new temp file beside ``path``; its mode is what open() would give.

    The kernel applies the umask (0o666 & ~umask), as for any file a program creates, so
    the result is readable like a plain ``open(path, "w")`` file (mkstemp would give 0600).
    """
    folder = path.parent
    for _ in range(_CREATE_TRIES):
        tmp = folder / f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp"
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


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike,
    mode: str = "w",
    *,
    encoding: str | None = "utf-8",
    newline: str | None = None,
    fsync: bool = False,
    file_mode: int | None = None,
):
    """Open a temp file beside ``path`` for writing; it becomes ``path`` when the block ends.

    ``atomic_path`` for writers that take a file object: the yielded object is
    ``open(tmp, mode)``; it is closed (after ``os.fsync`` where ``fsync``) before the rename.

    Args:
        mode: "w" (text, ``encoding``, ``newline`` as for open) or "wb".
        fsync: flush the data to disk before the rename (survives a power cut).
        file_mode: permission bits, as ``atomic_path``'s ``mode``.

    Raises:
        ValueError: ``mode`` is not "w" or "wb".
        OSError: as atomic_path.

    Example:
        with atomic_open("out.json") as fh:
            json.dump(obj, fh)
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes a new file: mode 'w' or 'wb', got {mode!r}")
    text = {} if mode == "wb" else {"encoding": encoding, "newline": newline}
    with atomic_path(path, mode=file_mode) as tmp:
        with open(tmp, mode, **text) as fh:
            yield fh
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _temp_pid(name: str) -> int | None:
    """The writer's pid of a ``.{name}.{pid}-{hex}.tmp`` or ``.{name}.{pid}.tmp`` name."""
    parts = name.rsplit(".", 2)
    if len(parts) != 3 or not parts[0].startswith(".") or parts[2] != "tmp":
        return None
    pid = parts[1].split("-", 1)[0]
    return int(pid) if pid.isdigit() else None


def remove_stale_temps(folder: str | os.PathLike, name: str | None = None) -> list[Path]:
    """Delete the temp files in ``folder`` whose writing process is gone; return them.

    Matches atomic_path's names and the older ``.{name}.{pid}.tmp`` (only those of the file
    ``name`` when given); the temp files of a live process (another run writing into the
    same folder) are kept.
    """
    removed = []
    pattern = ".*.tmp" if name is None else f".{glob.escape(name)}.*.tmp"
    for tmp in Path(folder).glob(pattern):
        pid = _temp_pid(tmp.name)
        if pid is not None and not _pid_alive(pid):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def check_output_file(path: str | os.PathLike, *, suffix: str | None = None) -> Path:
    """Refuse an output file that cannot be written, before any work; clean up after a killed
    writer of the same file (its temp files, see :func:`remove_stale_temps`).

    Raises:
        NerveInputError: a folder, a missing or unwritable folder, or the wrong suffix.
    """
    from .errors import NerveInputError

    out = Path(path)
    if suffix is not None and out.suffix.lower() != suffix:
        raise NerveInputError(out, f"give a file name ending in {suffix}")
    if out.is_dir():
        raise NerveInputError(out, "is a folder; give a file name")
    parent = out.parent
    if not parent.is_dir():
        raise NerveInputError(out, f"folder {str(parent)!r} does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise NerveInputError(out, f"folder {str(parent)!r} is not writable")
    remove_stale_temps(parent, out.name)
    return out


def check_output_folder(path: str | os.PathLike) -> Path:
    """Create an output folder (and its parents) or refuse it in one line, before any work.

    Raises:
        NerveInputError: a file is there, or it cannot be created or written.
    """
    from .errors import NerveInputError

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise NerveInputError(out, "exists and is not a folder; give an output folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise NerveInputError(out, f"cannot create the folder ({err.strerror})") from err
    if not os.access(out, os.W_OK | os.X_OK):
        raise NerveInputError(out, "the folder is not writable")
    return out
