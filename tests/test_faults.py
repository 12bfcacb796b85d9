"""Faults a long build meets on real data: OpenCascade crashing on a model, a worker killed
mid-model, the parent killed while its workers run. Each is run for real, in processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO

from converters.step.read import read_step, shape_edges

#: abc_real models from ABC's ``conversion_failure`` folder that crashed OpenCascade 7.9
#: (a segmentation fault in BRepAdaptor_Curve2d on edges with no pcurve on a face).
CRASHERS = ("00103052", "00105557", "00107532", "00108019", "00108035")
_ENV = {**os.environ, "PYTHONPATH": str(REPO)}
_BUILD = ["--resolution", "16", "--points", "1024", "--workers", "1", "--json"]


def _workers(pid: int) -> list[int]:
    """The pool worker processes of ``pid`` (multiprocessing's resource tracker left out)."""
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    out = []
    for c in map(int, text.split()):
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd:
            out.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(predicate, timeout: float) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _build(inputs, out) -> tuple[int, dict]:
    proc = subprocess.run([sys.executable, "-m", "nerve_cad", "build-dataset", *map(str, inputs),
                           "-o", str(out), *_BUILD], cwd=REPO, env=_ENV, capture_output=True,
                          text=True, timeout=600)
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.returncode, json.loads(proc.stdout)


@pytest.mark.parametrize("model", CRASHERS)
def test_models_that_crashed_opencascade_now_read(abc_real_dir, model):
    step = next((abc_real_dir / model).glob("*.step"))
    edges = shape_edges(read_step(step))
    assert edges and any(e.sharp for e in edges)
    proc = subprocess.run([sys.executable, "-m", "nerve_cad", "inspect", str(step), "--json"],
                          cwd=REPO, env=_ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert sum(json.loads(proc.stdout)["sharp"].values()) > 0


def test_build_of_the_crasher_folder_records_every_model(abc_real_dir, tmp_path):
    rc, summary = _build([abc_real_dir / m for m in CRASHERS], tmp_path / "out")
    assert summary["items"] == len(CRASHERS)
    assert rc == (1 if summary["failed"] else 0)
    assert summary["ok"] + summary["failed"] == len(CRASHERS)
    for f in summary["failures"]:  # recorded with a reason, none of them a crash
        assert f["reason"] and "crashed" not in f["reason"]


def test_a_worker_killed_mid_model_fails_that_model_only(abc_dir, tmp_path):
    """SIGSEGV to the worker (as OpenCascade's crash would): its model is recorded as crashed,
    a new worker takes the rest, and every other model ends as in an undisturbed build."""
    rc_ref, ref = _build([abc_dir], tmp_path / "ref")
    failed_ref = {f["id"] for f in ref["failures"]}
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "nerve_cad", "build-dataset", str(abc_dir), "-o",
                          str(out), *_BUILD], cwd=REPO, env=_ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: len(list(out.glob("*.npz"))) >= 2, 120)
    workers = _workers(p.pid)
    assert len(workers) == 1
    os.kill(workers[0], signal.SIGSEGV)
    stdout, stderr = p.communicate(timeout=600)
    assert "Traceback" not in stderr, stderr
    assert p.returncode == 1
    summary = json.loads(stdout)
    assert summary["items"] == ref["items"]
    crashed = [f for f in summary["failures"] if "killed by SIGSEGV" in f["reason"]]
    assert len(crashed) == 1 and "OpenCascade crashed" in crashed[0]["reason"]
    others = {f["id"] for f in summary["failures"]} - {crashed[0]["id"]}
    assert others == failed_ref - {crashed[0]["id"]}
    assert summary["ok"] == ref["ok"] - (crashed[0]["id"] not in failed_ref)


def test_killing_the_parent_ends_its_workers(abc_dir, tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "nerve_cad", "build-dataset", str(abc_dir), "-o",
                          str(tmp_path / "out"), *_BUILD], cwd=REPO, env=_ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert _wait_for(lambda: bool(_workers(p.pid)), 60)
    workers = _workers(p.pid)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    assert _wait_for(lambda: not any(_alive(w) for w in workers), 10), workers


def test_killing_extract_ends_its_step_writer(tmp_path):
    """extract forks its STEP writer at the start; kill -9 of extract must not leave it
    alive to rename a file into place later."""
    out = tmp_path / "edges.step"
    p = subprocess.Popen([sys.executable, "-m", "nerve_cad", "extract",
                          str(REPO / "examples" / "scan.ply"), "-o", str(out)], cwd=REPO,
                         env=_ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def writer():
        kids = []
        for task in Path(f"/proc/{p.pid}/task").glob("*"):
            try:
                kids += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                pass
        return kids

    assert _wait_for(lambda: bool(writer()), 60)
    kids = writer()
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    assert _wait_for(lambda: not any(_alive(k) for k in kids), 10), kids
    time.sleep(1.0)
    assert not out.exists()
