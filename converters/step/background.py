"""``write_step`` in a second process that loads OpenCascade while the caller works.

Importing OCP (one large extension module) takes about a second, as long as the rest of an
``extract`` on the 2-core sandbox. :class:`BackgroundStepWriter` forks a child process that
imports the STEP writer at once and then waits for one CurveSet; the parent meanwhile reads
the scan and runs the network on its own core. :meth:`BackgroundStepWriter.write` makes the
edge plan here (``converters.step.plan``: the curve values evaluated, the vertices merged;
this process has scipy loaded, so the child imports OpenCascade alone, not scipy.interpolate
as well), hands both over and returns when the file is written, with the same result and the
same errors as :func:`converters.step.write.write_step` (the child writes through it).

Where ``fork`` is not available, or the child fails to start or dies, the write happens in
the calling process instead: the background process saves time, never correctness.
"""

from __future__ import annotations

import multiprocessing
import os
import resource
from pathlib import Path

from nerve_cad.errors import NerveInputError

__all__ = ["BackgroundStepWriter"]


def _serve(conn, parent: int) -> None:
    """Child: load the writer, write one CurveSet, report ``("ok", path)`` or the error."""
    try:
        from converters.step.write import preload, write_step
        from nerve_cad.pool import die_with_parent

        die_with_parent(parent)  # a killed extract leaves no writer to rename a file into place
        preload()
        conn.send(("ready",))
        job = conn.recv()
        if job is None:
            return
        curveset, path, options = job
        try:
            written = str(write_step(curveset, path, **options))
            conn.send(("ok", written, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))
        except NerveInputError as err:
            conn.send(("input", err.path, err.problem))
        except Exception as err:  # sent to the parent, which raises it there
            conn.send(("error", type(err).__name__, str(err)))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass
    finally:
        conn.close()


def _plan_here(curveset, options: dict):
    """The edge plan, made in this process (which has scipy loaded; the child then loads
    OpenCascade alone), or None where making it fails: the child then raises the error
    in the order ``write_step`` checks its arguments."""
    from converters.step.plan import plan_edges

    if options.get("plan") is not None or not curveset.curves:
        return options.get("plan")
    try:
        return plan_edges(curveset, merge_tolerance=options.get("merge_tolerance"))
    except (ValueError, TypeError):
        return None


class BackgroundStepWriter:
    """A forked process that imports OpenCascade now and writes one STEP file later.

    Use it as a context manager (the child is stopped on exit, written or not)::

        with BackgroundStepWriter() as writer:
            curves = ...  # the slow work, in parallel with the OCC import
            writer.write(curves, "edges.step")

    Args:
        enabled: ``False`` writes in the calling process (no child).

    Attributes:
        child_peak_mib: the child's peak resident memory in MiB (Linux ``ru_maxrss``) once
            it has written; ``None`` before, or when the write happened in this process.
    """

    def __init__(self, *, enabled: bool = True):
        self._process = None
        self._conn = None
        self._ready = False
        self.child_peak_mib: float | None = None
        if not enabled or "fork" not in multiprocessing.get_all_start_methods():
            return
        ctx = multiprocessing.get_context("fork")
        parent, child = ctx.Pipe()
        try:
            process = ctx.Process(target=_serve, args=(child, os.getpid()), daemon=True,
                                  name="nerve-cad step writer")
            process.start()
        except OSError:
            parent.close()
            return
        finally:
            child.close()
        self._process, self._conn = process, parent

    @property
    def in_background(self) -> bool:
        """Whether a child process is waiting to write."""
        return self._process is not None and self._process.is_alive()

    @property
    def loading(self) -> bool:
        """Whether the child is alive and still loading OpenCascade (busy on its core)."""
        if not self.in_background:
            return False
        if not self._ready:
            try:
                self._ready = self._conn.poll() and self._conn.recv() == ("ready",)
            except (EOFError, OSError):
                return False
        return not self._ready

    def write(self, curveset, path: str | os.PathLike, **options) -> Path:
        """Write ``curveset`` to ``path`` as :func:`~converters.step.write.write_step` does.

        Keyword options are passed to ``write_step``. One call per writer: later calls (and
        a writer whose child is gone) write in the calling process.

        Raises:
            NerveInputError, ValueError, RuntimeError: as ``write_step`` raises them (an
                error in the child is raised here with its message).
        """
        reply = None
        if self.in_background:
            options = {**options, "plan": _plan_here(curveset, options)}
            try:
                self._conn.send((curveset, os.fspath(path), options))
            except OSError:
                reply = None  # the child was gone before the job: write here instead
            else:
                try:
                    reply = self._conn.recv()
                    if reply == ("ready",):
                        reply = self._conn.recv()
                except (EOFError, OSError):  # it died on this job: writing it here would too
                    process = self._process
                    process.join(timeout=5)
                    self.close()
                    from nerve_cad.pool import exit_reason

                    raise NerveInputError(path, f"OpenCascade crashed writing these curves "
                                          f"({exit_reason(process.exitcode)}); nothing was "
                                          "written") from None
            self.close()
        if reply is None:
            from converters.step.write import write_step

            return write_step(curveset, path, **options)
        if reply[0] == "ok":
            self.child_peak_mib = reply[2] / 1024.0
            return Path(reply[1])
        if reply[0] == "input":
            raise NerveInputError(reply[1], reply[2])
        kind = RuntimeError if reply[1] == "RuntimeError" else ValueError
        raise kind(reply[2])

    def close(self) -> None:
        """Stop the child (if any); the writer then writes in the calling process."""
        if self._conn is not None:
            try:
                self._conn.send(None)
            except (OSError, ValueError):
                pass
            self._conn.close()
            self._conn = None
        if self._process is not None:
            self._process.join(timeout=5)
            if self._process.is_alive():
                self._process.kill()
                self._process.join()
            self._process = None

    def __enter__(self) -> BackgroundStepWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
