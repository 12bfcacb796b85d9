"""Errors the command line reports as one line and exit code 2."""

from __future__ import annotations

import os

__all__ = ["NerveInputError", "InputError", "first_line"]


class NerveInputError(ValueError):
    """Bad input: names the file (or option), the problem, and what to do.

    ``str(err)`` is the one line the CLI prints, ``path: problem``.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        super().__init__(problem if self.path is None else f"{self.path}: {problem}")


InputError = NerveInputError


def first_line(err: BaseException) -> str:
    """The first non-blank line of an exception's message, or its type's name: a one-line
    reason from libraries (torch, trimesh, numpy, yaml) whose messages run over many lines."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
