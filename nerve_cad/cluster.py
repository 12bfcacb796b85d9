"""Per-model work on a Dask cluster (``dask.distributed``): build-dataset and evaluate beyond
one machine.

``cluster_outcomes(fn, tasks, scheduler=...)`` sends ``fn(*args)`` for every task to a Dask
scheduler (``tcp://host:8786``) or to a ``LocalCluster`` it starts (``scheduler="local"``,
worker processes, one thread each) and yields a :class:`~nerve_cad.pool.TaskOutcome` per
task as the futures finish, exactly as :class:`~nerve_cad.pool.DeadlinePool` does locally, so
the callers share one way of turning outcomes into results.

On a worker, each task runs in a child process of that worker (a ``DeadlinePool`` of one,
kept for the worker's life): a model that crashes OpenCascade or runs past ``timeout`` kills
the child only, and is reported like that (``"died"``, ``"timeout"``). A worker process that
dies itself (killed, out of memory past Dask's memory limit) loses no task: Dask runs its
tasks again elsewhere; a task whose worker died twice is reported as ``"died"``.

What a cluster needs (docs/cluster.md): nerve-cad of the same version on every worker,
workers that may start processes (Dask config ``distributed.worker.daemon: false``;
``connect`` sets it for a LocalCluster), the input files at the same paths on every worker,
and an output folder they all write to (a shared filesystem), or per-worker output folders
merged afterwards (the items are independent files; the manifest comes from the client).
"""

from __future__ import annotations

import contextlib
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence

from .errors import NerveInputError
from .pool import DeadlinePool, TaskOutcome

__all__ = ["cluster_outcomes", "connect", "require_dask", "run_isolated"]

#: Deaths of a task's worker after which Dask gives the task up (KilledWorker).
ALLOWED_WORKER_DEATHS = 1
#: Seconds the client waits to reach a scheduler.
CONNECT_TIMEOUT_S = 10

_local = threading.local()


def require_dask():
    """Import ``dask.distributed``, or say in one line how to install it."""
    try:
        import dask.distributed
    except ImportError:
        raise NerveInputError(None, "--scheduler needs Dask: pip install -e '.[cluster]' "
                              "(or pip install 'dask[distributed]')") from None
    return dask.distributed


def run_isolated(fn: Callable, timeout: float | None, *args) -> tuple[str, object, float]:
    """On a worker: ``fn(*args)`` in this thread's child process; (status, value, seconds)."""
    import multiprocessing

    if multiprocessing.current_process().daemon:
        raise RuntimeError("this Dask worker is a daemonic process and cannot start the "
                           "per-model process: start the workers with the Dask config "
                           "distributed.worker.daemon: false (docs/cluster.md)")
    pools = getattr(_local, "pools", None)
    if pools is None:
        pools = _local.pools = {}
    key = (fn, timeout)
    if key not in pools:
        pools[key] = DeadlinePool(fn, workers=1, timeout=timeout)
    pool = pools[key]
    pool.submit(0, *args)
    (outcome,) = list(pool.outcomes())
    return outcome.status, outcome.value, outcome.seconds


@contextlib.contextmanager
def connect(scheduler: str, *, workers: int = 2, memory_limit: str | None = None):
    """A ``Client`` of the scheduler at ``scheduler``, or of a LocalCluster ("local") with
    ``workers`` processes of one thread and ``memory_limit`` each (Dask's form: "4GiB")."""
    distributed = require_dask()
    import dask

    from . import cluster_logs

    cluster_logs.install()  # this process: the client, a LocalCluster's scheduler, nannies
    # workers that may start processes (the per-task child); Dask's default is daemonic
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_WORKER_DEATHS,
                          "distributed.worker.daemon": False}):
        if scheduler == "local":
            cluster = distributed.LocalCluster(
                n_workers=int(workers), threads_per_worker=1, processes=True,
                memory_limit=memory_limit or "auto", dashboard_address=None)
            try:
                with distributed.Client(cluster) as client:
                    # the workers print on this terminal: one line per record there too
                    client.register_plugin(cluster_logs.OneLineLogsPlugin())
                    yield client
            finally:
                cluster.close()
            return
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as err:
            raise NerveInputError(None, f"--scheduler {scheduler}: cannot reach a Dask "
                                  f"scheduler there ({err}); start one with dask scheduler, "
                                  "or use --scheduler local") from err
        with client:  # a remote cluster's workers log to their own terminals
            yield client


def cluster_outcomes(
    fn: Callable,
    tasks: Sequence[tuple],
    *,
    scheduler: str,
    workers: int = 2,
    timeout: float | None = None,
    memory_limit: str | None = None,
) -> Iterator[TaskOutcome]:
    """Run ``fn(*tasks[i])`` on the cluster; yield one outcome per task (key ``i``) as each
    finishes. ``fn`` must be importable by name on the workers."""
    distributed = require_dask()
    run = uuid.uuid4().hex[:8]  # a fresh key per run: never a result cached by the scheduler
    with connect(scheduler, workers=workers, memory_limit=memory_limit) as client:
        futures = {client.submit(run_isolated, fn, timeout, *args, key=f"nerve-{run}-{i}",
                                 pure=False): i for i, args in enumerate(tasks)}
        for fut in distributed.as_completed(futures):
            i = futures[fut]
            try:
                status, value, seconds = fut.result()
            except distributed.KilledWorker:
                yield TaskOutcome(i, "died", "its Dask worker died twice while running it", 0.0)
            except Exception as err:  # raised on the worker outside fn (a lost file, ...)
                yield TaskOutcome(i, "error", f"{type(err).__name__}: {err}", 0.0)
            else:
                yield TaskOutcome(i, status, value, seconds)
            fut.release()
