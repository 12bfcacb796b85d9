"""Random byte mutations of real files, fed to the readers through the command line: each run
ends with exit 0 (a harmless mutation), or exit 2 with one line on stderr and no traceback,
and leaves no output file. Mutations are drawn from a fixed seed: the same cases every run."""

from __future__ import annotations

import subprocess
import sys
import zlib

import numpy as np
import pytest
from conftest import REPO, abc_file

#: Mutations per file.
CASES = 6


def _mutations(data: bytes, seed: int) -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(CASES):
        b = bytearray(data)
        kind = ("flip", "truncate", "splice", "zero")[k % 4]
        if kind == "flip":
            for i in rng.integers(0, len(b), size=max(1, len(b) // 200)):
                b[i] = int(rng.integers(0, 256))
        elif kind == "truncate":
            b = b[: int(rng.integers(1, len(b)))]
        elif kind == "splice":
            i = int(rng.integers(0, len(b)))
            b[i:i] = bytes(rng.integers(0, 256, size=64, dtype=np.uint8))
        else:
            i = int(rng.integers(0, len(b) - 16))
            b[i : i + 4096] = bytes(min(4096, len(b) - i))
        out.append((f"{kind}{k}", bytes(b)))
    return out


def _files():
    return {
        "scan.ply": REPO / "examples" / "scan.ply",
        "part.step": abc_file("00256166", "step"),
        "features.yml": abc_file("00004494", "features"),
        "trimesh.obj": abc_file("00004494", "trimesh"),
    }


def _run(*args):
    return subprocess.run([sys.executable, "-m", "nerve_cad", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def _clean(proc):
    assert proc.returncode in (0, 2), (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    if proc.returncode == 2:
        assert proc.stderr.strip().count("\n") == 0, proc.stderr


@pytest.mark.parametrize("name", ["scan.ply", "part.step", "features.yml", "trimesh.obj"])
def test_inspect_survives_mutations(abc_dir, tmp_path, name):
    src = _files()[name]
    for label, data in _mutations(src.read_bytes(), seed=zlib.crc32(name.encode())):
        bad = tmp_path / f"{label}_{src.name}"
        bad.write_bytes(data)
        _clean(_run("inspect", bad, "--timeout", "120"))


def test_extract_survives_mutated_scans(tmp_path):
    src = REPO / "examples" / "scan.ply"
    for label, data in _mutations(src.read_bytes(), seed=7)[:3]:
        bad = tmp_path / f"{label}.ply"
        bad.write_bytes(data)
        out = tmp_path / f"{label}.step"
        proc = _run("extract", bad, "-o", out, "--passes", "1")
        _clean(proc)
        if proc.returncode == 2:
            assert not out.exists() and not list(tmp_path.glob(f".{label}.step.*"))


def test_roundtrip_survives_a_step_that_crashes_the_parser(abc_dir, tmp_path):
    src = abc_file("00256166", "step")
    for label, data in _mutations(src.read_bytes(), seed=zlib.crc32(b"part.step")):
        bad = tmp_path / f"{label}.step"
        bad.write_bytes(data)
        _clean(_run("roundtrip", src, bad, "--timeout", "120"))


def test_build_dataset_records_mutated_models(abc_dir, tmp_path):
    step = abc_file("00256166", "step")
    models = tmp_path / "models"
    models.mkdir()
    for label, data in _mutations(step.read_bytes(), seed=11):
        (models / f"m_{label}.step").write_bytes(data)
    out = tmp_path / "out"
    proc = _run("build-dataset", models, "-o", out, "--resolution", "16", "--points", "512")
    assert proc.returncode in (0, 1) and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    built = {p.stem for p in out.glob("*.npz")}
    failed = [ln for ln in proc.stderr.splitlines() if ln.startswith("  failed ")]
    assert len(built) + len(failed) == CASES
