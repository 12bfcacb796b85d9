"""nerve_cad.pool.DeadlinePool: results, errors, timeouts and crashed workers, for real."""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import pytest

from nerve_cad.errors import NerveInputError
from nerve_cad.pool import DeadlinePool, call_isolated


def _task(kind: str, x: int):
    if kind == "sleep":
        time.sleep(60)
    if kind == "raise":
        raise ValueError(f"bad {x}")
    if kind == "crash":
        os._exit(3)  # a native crash: the worker ends without answering
    return x * x, os.getpid()


def test_outcomes_of_each_kind_and_workers_replaced():
    t0 = time.monotonic()
    with DeadlinePool(_task, workers=2, timeout=1.0) as pool:
        for i, kind in enumerate(["ok", "sleep", "raise", "crash", "ok", "ok"]):
            pool.submit(i, kind, i)
        got = {o.key: o for o in pool.outcomes()}
        assert pool.pending() == 0
    assert time.monotonic() - t0 < 15
    assert sorted(got) == list(range(6))
    assert got[0].status == "done" and got[0].value[0] == 0
    assert got[1].status == "timeout" and got[1].value is None and got[1].seconds >= 1.0
    assert got[2].status == "error" and got[2].value == "ValueError: bad 2"
    assert got[3].status == "died" and got[3].value == "exit code 3"
    assert got[4].value[0] == 16 and got[5].value[0] == 25
    assert mp.active_children() == []


def test_submit_while_iterating_and_no_limit():
    done = []
    with DeadlinePool(_task, workers=1, timeout=0) as pool:
        pool.submit(0, "ok", 2)
        for o in pool.outcomes():
            done.append(o.value[0])
            if o.key < 3:
                pool.submit(o.key + 1, "ok", o.value[0])
    assert done == [4, 16, 256, 65536]


def test_one_worker_serves_tasks_in_turn():
    with DeadlinePool(_task, workers=1, timeout=5) as pool:
        for i in range(4):
            pool.submit(i, "ok", i)
        pids = {o.value[1] for o in pool.outcomes()}
    assert len(pids) == 1 and os.getpid() not in pids


def test_bad_worker_count():
    with pytest.raises(ValueError, match="workers"):
        DeadlinePool(_task, workers=0)


def test_local_function_needs_fork():
    def local(x):
        return x + 1

    with DeadlinePool(local, workers=1, timeout=5) as pool:  # spawn pickles fn by name
        pool.submit(0, 1)
        with pytest.raises(Exception, match="pickle"):
            list(pool.outcomes())
    with DeadlinePool(local, workers=1, timeout=5, start_method="fork") as pool:
        pool.submit(0, 1)
        assert [o.value for o in pool.outcomes()] == [2]


def test_call_isolated_stops_a_task_past_its_timeout():
    """A task that never returns (a parser looping in native code) is killed from the
    parent, and the caller gets one line naming the file and the limit."""
    t0 = time.monotonic()
    with pytest.raises(NerveInputError) as err:
        call_isolated(_task, "sleep", 0, path="part.step", what="reading this STEP file",
                      timeout=1.0)
    assert time.monotonic() - t0 < 15
    line = str(err.value)
    assert "part.step" in line and "did not finish in 1 s" in line and "\n" not in line
    assert mp.active_children() == []
    assert call_isolated(_task, "ok", 3, timeout=30)[0] == 9
