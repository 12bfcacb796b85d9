"""Errors the command line reports as one line and exit code 2."""

from __future__ import annotations

import os

__all__ = ["NerveInputError", "InputError"]


class NerveInputError(ValueError):
    """Bad input: names the file (or option), the problem, and what to do.

    ``str(err)`` is the one line the CLI prints, ``path: problem``.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        super().__init__(problem if self.path is None else f"{self.path}: {problem}")


InputError = NerveInputError
