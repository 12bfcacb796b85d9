"""build-dataset and evaluate on a real Dask LocalCluster (2 worker processes): the same
items as the local pool, array for array; a worker killed mid-run and a killed client lose
nothing; a missing Dask is one line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import dask.distributed  # noqa: F401  (a missing Dask is a failure here, not a skip)
import numpy as np
import pytest
from conftest import REPO

_ENV = {**os.environ, "PYTHONPATH": str(REPO)}
_OPTS = ["--resolution", "16", "--points", "1024", "--seed", "3"]


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "nerve_cad", *map(str, args)], cwd=REPO,
                          env=_ENV, capture_output=True, text=True, timeout=timeout)


def _children(pid: int) -> list[int]:
    """Child processes of every thread of ``pid`` (Dask starts workers from its loop thread)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return kids


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = _children(todo.pop())
        out += kids
        todo += kids
    return out


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _arrays(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for f in sorted(folder.glob("*.npz")):
        with np.load(f) as z:
            out[f.stem] = {k: z[k] for k in z.files}
    return out


def _statuses(folder: Path) -> dict[str, tuple[str, str]]:
    """Each item's status and reason; "ok" for a skipped item too (a task Dask reruns after its
    worker died finds its item complete when the worker had written it before dying)."""
    m = json.loads((folder / "manifest.json").read_text())
    return {i["id"]: ("ok", "") if i["status"] == "skipped" else (i["status"], i["reason"])
            for i in m["items"]}


def _assert_same_items(a: Path, b: Path):
    xa, xb = _arrays(a), _arrays(b)
    assert xa.keys() == xb.keys() and xa
    for iid in xa:
        assert xa[iid].keys() == xb[iid].keys()
        for k in xa[iid]:
            np.testing.assert_array_equal(xa[iid][k], xb[iid][k], err_msg=f"{iid}:{k}")


@pytest.fixture(scope="module")
def inputs(abc_dir, tmp_path_factory):
    """The shared ABC models and a small synthetic corpus, as two input folders."""
    corpus = tmp_path_factory.mktemp("corpus")
    proc = _cli("synth", "-n", "3", "-o", corpus, "--seed", "5")
    assert proc.returncode == 0, proc.stderr
    return [abc_dir, corpus]


@pytest.fixture(scope="module")
def reference(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    proc = _cli("build-dataset", *inputs, "-o", out, *_OPTS, "--workers", "2")
    assert proc.returncode == 1, proc.stderr  # three shared models have no sharp curve/mesh
    return out


def test_local_cluster_builds_the_same_items_and_evaluates_the_same(inputs, reference,
                                                                    tmp_path):
    out = tmp_path / "dask"
    proc = _cli("build-dataset", *inputs, "-o", out, *_OPTS, "--scheduler", "local",
                "--workers", "2", "--worker-memory", "3GiB")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert _statuses(out) == _statuses(reference)
    _assert_same_items(out, reference)
    local = _cli("evaluate", reference, "--split", "all", "--oracle-only", "-r", "16", "--json")
    dask_ev = _cli("evaluate", reference, "--split", "all", "--oracle-only", "-r", "16",
                   "--json", "--scheduler", "local", "--workers", "2")
    assert local.returncode == dask_ev.returncode == 0, dask_ev.stderr
    a, b = json.loads(local.stdout), json.loads(dask_ev.stdout)
    assert a["summary"]["mean"] == b["summary"]["mean"]
    assert [i["id"] for i in a["items"]] == [i["id"] for i in b["items"]]


def test_a_killed_worker_loses_no_item(inputs, reference, tmp_path):
    out = tmp_path / "dask"
    p = subprocess.Popen([sys.executable, "-m", "nerve_cad", "build-dataset", *map(str, inputs),
                          "-o", str(out), *_OPTS, "--scheduler", "local", "--workers", "2"],
                         cwd=REPO, env=_ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and len(list(out.glob("*.npz"))) < 2:
        time.sleep(0.05)
    # the LocalCluster's worker processes are the client's spawned children (their own
    # children are the per-model build processes)
    workers = [c for c in _children(p.pid) if b"spawn_main" in _cmdline(c)]
    assert workers, "no Dask worker process found"
    os.kill(workers[0], signal.SIGKILL)  # the nanny restarts it; Dask reruns its task
    _, stderr = p.communicate(timeout=600)
    assert p.returncode == 1 and "Traceback" not in stderr, stderr
    assert _statuses(out) == _statuses(reference)
    _assert_same_items(out, reference)


def test_a_killed_client_resumes_to_the_same_set(inputs, reference, tmp_path):
    out = tmp_path / "dask"
    cmd = ["build-dataset", *inputs, "-o", out, *_OPTS, "--scheduler", "local", "--workers", "2"]
    p = subprocess.Popen([sys.executable, "-m", "nerve_cad", *map(str, cmd)], cwd=REPO,
                         env=_ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and len(list(out.glob("*.npz"))) < 3:
        time.sleep(0.05)
    family = _descendants(p.pid)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    t0 = time.monotonic()  # its workers end with it (they watch their parent)
    while time.monotonic() - t0 < 20 and any(_cmdline(c) for c in family):
        time.sleep(0.2)
    for f in out.glob("*.npz"):
        with np.load(f) as z:
            assert z["points"].shape == (1024, 3)  # complete or absent
    proc = _cli(*cmd)
    assert proc.returncode == 1, proc.stderr
    st = _statuses(out)
    assert {k: v[0] == "failed" for k, v in st.items()} == {
        k: v[0] == "failed" for k, v in _statuses(reference).items()}
    m = json.loads((out / "manifest.json").read_text())
    assert any(i["status"] == "skipped" for i in m["items"])
    _assert_same_items(out, reference)


def test_scheduler_that_is_not_there_is_one_line(tmp_path):
    proc = _cli("build-dataset", REPO / "examples" / "part.step", "-o", tmp_path / "o",
                *_OPTS, "--scheduler", "tcp://127.0.0.1:9", timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "cannot reach a Dask scheduler" in proc.stderr


def test_scheduler_without_dask_installed_is_one_line(tmp_path):
    code = ("import sys; sys.modules['dask'] = None; from nerve_cad.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "build-dataset",
                           str(REPO / "examples" / "part.step"), "-o", str(tmp_path / "o"),
                           "--scheduler", "local"], cwd=REPO, env=_ENV, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and ".[cluster]" in proc.stderr
    assert not (tmp_path / "o").exists()


_LOGS_SCRIPT = """
import logging
from nerve_cad.cluster import connect

def fail_loudly(where):
    try:
        raise ConnectionError("stream closed\\nsecond line")
    except ConnectionError:
        logging.getLogger("distributed.worker").exception("heartbeat failed %s", where)

with connect("local", workers=1) as client:
    client.run(fail_loudly, "on the worker")
    fail_loudly("in the client")
"""


def test_dask_log_records_with_a_traceback_print_as_one_line():
    """What Dask logs with a traceback (a heartbeat that lost its stream when a worker was
    killed) reaches the terminal as one line, from the worker and the client alike."""
    p = subprocess.run([sys.executable, "-c", _LOGS_SCRIPT], cwd=REPO, env=_ENV,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "heartbeat failed" in ln]
    assert len(lines) == 2, p.stderr
    assert all(ln.endswith("(ConnectionError: stream closed)") for ln in lines), lines
    assert "Traceback" not in p.stderr and "second line" not in p.stderr, p.stderr
