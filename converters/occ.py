"""Shared OpenCascade plumbing: silencing the kernel's console output, checked builders."""

from __future__ import annotations

import contextlib
import os
import sys

__all__ = ["quiet", "check_done"]


@contextlib.contextmanager
def quiet():
    """Silence C-level stdout/stderr (OCC's console chatter) inside the block.

    Python-level writes are flushed first, so nothing is lost or reordered.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:  # pragma: no cover
        yield
        return
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(devnull, fd)
            except OSError:
                pass
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


def check_done(builder, what: str):
    """Raise ValueError naming ``what`` unless an OCC builder reports IsDone()."""
    if not builder.IsDone():
        raise ValueError(f"OpenCascade could not {what}")
    return builder
