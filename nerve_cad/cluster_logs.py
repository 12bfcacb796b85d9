"""Dask's own log lines, one line each: a record that carries a traceback (a worker's
heartbeat that found the scheduler's stream closed after a worker was killed, ...) prints
its message and the exception's one-line summary instead.

Installed in the client's process (scheduler and nannies of a LocalCluster live there) and,
through a :class:`OneLineLogsPlugin` the scheduler keeps, in every worker process, restarted
ones included. Imported only where Dask is (``cluster.connect``).
"""

from __future__ import annotations

import logging

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["OneLineLogs", "OneLineLogsPlugin", "install"]


class OneLineLogs(logging.Filter):
    """Turns a record's traceback into ``message (ExceptionType: first line)``."""

    def filter(self, record: logging.LogRecord) -> bool:
        err = record.exc_info[1] if record.exc_info else None
        if err is not None:
            summary = str(err).strip().splitlines()
            record.msg = f"{record.getMessage()} ({type(err).__name__}"
            record.msg += f": {summary[0]})" if summary else ")"
            record.args = ()
        record.exc_info = record.exc_text = record.stack_info = None
        return True


def install() -> None:
    """Add the filter to every handler of Dask's ``distributed`` logger in this process."""
    for handler in logging.getLogger("distributed").handlers:
        if not any(isinstance(f, OneLineLogs) for f in handler.filters):
            handler.addFilter(OneLineLogs())


class OneLineLogsPlugin(WorkerPlugin):
    """Installs :class:`OneLineLogs` on each worker as it joins."""

    idempotent = True

    def setup(self, worker) -> None:
        install()
