"""Worker processes with a time limit per task: a task that overruns is killed with its worker.

``concurrent.futures`` cannot stop a task that never returns (an OpenCascade boolean or
fillet that loops in C++): its worker stays busy for ever and the pool never finishes.
``DeadlinePool`` runs each task in a worker process of its own making; when a task runs past
``timeout`` seconds, or its worker dies (a crash in native code), that worker is killed and
replaced and the task is reported as such, so the caller can redraw or give up.

Workers are started with "spawn" (a fresh interpreter) by default, not "fork": a process
forked from one that has already run OpenCascade (parts built and meshed in the parent, as in
a test session) hung in its first OCC build here (3 tries of 15 s timed out; the same build
takes about 1 s in a spawned or clean worker), most likely on OCC state copied by fork. The
task function must then be importable by name (a module-level function).

Example:
    with DeadlinePool(build, workers=2, timeout=120) as pool:
        for i in range(n):
            pool.submit(i, seed, i)
        for o in pool.outcomes():       # in finishing order; submit() may be called here
            if o.status == "timeout":
                pool.submit(o.key, seed, o.key, "next")
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from multiprocessing.connection import wait
from typing import Any, NamedTuple

__all__ = [
    "DeadlinePool", "TaskOutcome", "call_isolated", "cap_workers", "die_with_parent",
    "exit_reason",
]

#: Seconds a worker gets to stop after SIGTERM before SIGKILL.
_TERM_GRACE_S = 2.0
#: Largest number of worker processes per CPU core.
MAX_WORKERS_PER_CPU = 2
#: Seconds between two looks at whether a worker's parent is still alive.
_PARENT_POLL_S = 0.5


class TaskOutcome(NamedTuple):
    """How one task ended.

    status: "done" (``value`` is what the function returned), "error" (it raised; ``value``
    is "ExceptionType: message"), "timeout" (it ran past the limit and was killed; ``value``
    None) or "died" (its worker exited without answering; ``value`` names the exit code).
    """

    key: Any
    status: str
    value: Any
    seconds: float


def cap_workers(workers: int, tasks: int) -> int:
    """Worker processes to start: at least 1, at most one per task and MAX_WORKERS_PER_CPU
    per CPU (more only fill memory with idle interpreters).

    Raises:
        NerveInputError: workers < 1.
    """
    from .errors import NerveInputError

    if int(workers) < 1:
        raise NerveInputError(None, f"--workers must be >= 1, got {workers}")
    limit = MAX_WORKERS_PER_CPU * (os.cpu_count() or 1)
    return max(1, min(int(workers), int(tasks), limit))


def exit_reason(code: int | None) -> str:
    """How a process ended, in words: "killed by SIGSEGV", "exit code 3"."""
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def die_with_parent(parent: int | None = None, poll_s: float = _PARENT_POLL_S) -> None:
    """End this process soon after its parent dies (a daemon thread watches the parent's
    pid): a killed ``build-dataset`` or ``extract`` leaves no worker writing behind it.

    A watch rather than Linux's parent-death signal, which fires when the parent *thread*
    ends: a pool started from a worker thread (as on a Dask worker) would lose its
    processes whenever that thread was recycled. ``parent``: the pid the parent had when it
    started this process (read there, before this process's slow imports: a parent killed
    meanwhile is seen at once); default this process's parent now.
    """
    parent = os.getppid() if parent is None else int(parent)
    if os.getppid() != parent:
        os._exit(1)

    def watch():
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _worker_main(fn: Callable, conn, parent: int) -> None:
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent stops the workers
    try:
        conn.send(("ready", None))  # started and fn's module imported: tasks' clocks start now
    except OSError:
        return
    while True:
        try:
            args = conn.recv()
        except (EOFError, OSError):
            return
        if args is None:
            return
        try:
            answer = ("done", fn(*args))
        except Exception as e:  # reported to the parent, the worker goes on
            answer = ("error", f"{type(e).__name__}: {e}")
        try:
            conn.send(answer)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    def __init__(self, ctx, fn: Callable):
        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(fn, child, os.getpid()),
                                daemon=True)
        self.proc.start()
        child.close()  # the parent sees EOF when the worker dies
        self.conn = parent
        self.key: Any = None
        self.ready = False
        self.busy = False
        self.started = 0.0

    def stop(self, *, kill: bool) -> None:
        if not kill and self.proc.is_alive():
            try:
                self.conn.send(None)
            except OSError:
                kill = True
            self.proc.join(_TERM_GRACE_S)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(_TERM_GRACE_S)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


class DeadlinePool:
    """Run ``fn(*args)`` for submitted tasks in ``workers`` processes, ``timeout`` s each at most.

    Args:
        fn: the task function: a module-level function (pickled by name) unless
            ``start_method`` is "fork". Its arguments and return value must pickle.
        workers: worker processes (>= 1).
        timeout: seconds one task may run, measured from when a worker takes it; None or
            <= 0: no limit.
        start_method: multiprocessing start method of the workers ("spawn", "forkserver",
            "fork").

    Raises:
        ValueError: workers < 1 or an unknown start method.
    """

    def __init__(
        self,
        fn: Callable,
        *,
        workers: int = 1,
        timeout: float | None = None,
        start_method: str = "spawn",
    ):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self._ctx = mp.get_context(start_method)
        self._fn = fn
        self._n = int(workers)
        self._timeout = float(timeout) if timeout and timeout > 0 else None
        self._queue: deque = deque()
        self._workers: list[_Worker] = []

    def __enter__(self) -> DeadlinePool:
        return self

    def __exit__(self, *exc) -> None:
        self.close(kill=exc[0] is not None)

    def submit(self, key: Any, *args) -> None:
        """Queue ``fn(*args)``; its outcome carries ``key``."""
        self._queue.append((key, args))

    def pending(self) -> int:
        """Tasks queued or running."""
        return len(self._queue) + sum(w.busy for w in self._workers)

    def _dispatch(self) -> None:
        idle = sum(not w.busy for w in self._workers)
        while len(self._workers) < self._n and idle < len(self._queue):
            self._workers.append(_Worker(self._ctx, self._fn))
            idle += 1
        for w in self._workers:
            if not self._queue:
                return
            if w.ready and not w.busy:
                key, args = self._queue.popleft()
                w.key, w.busy, w.started = key, True, time.monotonic()
                w.conn.send(args)

    def _replace(self, w: _Worker) -> None:
        w.stop(kill=True)
        self._workers.remove(w)

    def _starting(self, ready: list) -> None:
        """Mark the workers whose ready message came (a worker dead before it: RuntimeError)."""
        for w in [w for w in self._workers if not w.ready and w.conn in ready]:
            try:
                w.conn.recv()
            except (EOFError, OSError):
                w.proc.join(_TERM_GRACE_S)
                code = w.proc.exitcode
                self._replace(w)
                raise RuntimeError(
                    f"a worker process exited (code {code}) before it could take tasks; "
                    "is the task function importable by name?"
                ) from None
            w.ready = True

    def outcomes(self) -> Iterator[TaskOutcome]:
        """Yield each task's outcome as it ends, until nothing is queued or running.

        Raises:
            RuntimeError: a worker died while starting (it never took a task).
        """
        while self.pending():
            self._dispatch()
            busy = [w for w in self._workers if w.busy]
            wait_s = None
            if self._timeout is not None and busy:
                wait_s = max(0.0, min(w.started + self._timeout for w in busy) - time.monotonic())
            starting = [w.conn for w in self._workers if not w.ready]
            ready = wait([w.conn for w in busy] + starting, timeout=wait_s)
            self._starting(ready)
            now = time.monotonic()
            for w in busy:
                if w.conn in ready:
                    try:
                        status, value = w.conn.recv()
                    except (EOFError, OSError):
                        w.proc.join(_TERM_GRACE_S)
                        status, value = "died", exit_reason(w.proc.exitcode)
                    w.busy = False
                    outcome = TaskOutcome(w.key, status, value, now - w.started)
                    if status == "died":
                        self._replace(w)
                    yield outcome
                elif self._timeout is not None and now - w.started >= self._timeout:
                    w.busy = False
                    outcome = TaskOutcome(w.key, "timeout", None, now - w.started)
                    self._replace(w)
                    yield outcome

    def close(self, *, kill: bool = False) -> None:
        """Stop the workers (killing them where ``kill`` or where they don't stop)."""
        self._queue.clear()
        for w in self._workers:
            w.stop(kill=kill or w.busy)
        self._workers.clear()


def _guarded(fn: Callable, args: tuple, kwargs: dict):
    """In the child of :func:`call_isolated`: fn's value, or its input error as a value."""
    from .errors import NerveInputError

    try:
        return ("ok", fn(*args, **kwargs))
    except NerveInputError as err:
        return ("input", err.path, err.problem)


def call_isolated(fn: Callable, *args, path=None, what: str = "reading this file",
                  kwargs: dict | None = None, timeout: float | None = None):
    """``fn(*args, **kwargs)`` in a fresh worker process: a crash in native code there
    (OpenCascade's STEP parser segfaults on some corrupt files) becomes a one-line
    ``NerveInputError`` naming ``path`` instead of killing the caller, and so does a run
    past ``timeout`` seconds (None: no limit), after which the worker is killed from here
    (a parser that loops in C++ holds the GIL, and its own watch of the parent never runs).
    ``fn`` must be importable by name; its ``NerveInputError`` is raised again here, other
    errors as RuntimeError.
    """
    from .errors import NerveInputError

    with DeadlinePool(_guarded, workers=1, timeout=timeout) as pool:
        pool.submit(0, fn, args, kwargs or {})
        (outcome,) = list(pool.outcomes())
    if outcome.status == "died":
        raise NerveInputError(path, f"OpenCascade crashed {what} ({outcome.value}); the file "
                              "is corrupt or uses geometry it cannot read")
    if outcome.status == "timeout":
        raise NerveInputError(path, f"{what} did not finish in {timeout:g} s and was stopped; "
                              "the file is corrupt or very large: check it, or give more "
                              "time with --timeout")
    if outcome.status != "done":
        raise RuntimeError(f"{what}: {outcome.value}")
    kind, *rest = outcome.value
    if kind == "input":
        raise NerveInputError(*rest)
    return rest[0]
