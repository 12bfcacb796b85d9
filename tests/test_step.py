"""STEP reading, edges, curve values, sharpness and meshing (converters/step.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ABC_DIR

from converters.step import read_step
from nerve_cad.errors import NerveInputError

STEP_MODELS = ["00000050", "00009999", "00002261", "00013700", "00130561", "00144025",
               "00180964", "00256166", "00775127"]


def _step_path(model: str) -> Path:
    assert ABC_DIR is not None, "shared ABC samples not found (set NERVE_CAD_ABC_DIR)"
    hits = sorted((ABC_DIR / model).glob(f"{model}_*_step_*.step"))
    assert len(hits) == 1, f"expected one STEP file for {model}, found {hits}"
    return hits[0]


# ---------------------------------------------------------------- read_step


@pytest.mark.parametrize("model", STEP_MODELS)
def test_read_step_shared(model):
    shape = read_step(_step_path(model))
    assert not shape.IsNull()


def _bad(tmp_path: Path, name: str, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_read_step_missing(tmp_path):
    p = tmp_path / "nope.step"
    with pytest.raises(NerveInputError, match="no such file") as e:
        read_step(p)
    assert e.value.path == str(p)


def test_read_step_directory(tmp_path):
    with pytest.raises(NerveInputError, match="directory"):
        read_step(tmp_path)


def test_read_step_empty(tmp_path):
    with pytest.raises(NerveInputError, match="empty"):
        read_step(_bad(tmp_path, "empty.step", b""))


def test_read_step_garbage(tmp_path):
    rng = np.random.default_rng(0)
    with pytest.raises(NerveInputError, match="not a STEP file"):
        data = rng.integers(0, 256, 4000, dtype=np.uint8).tobytes()
        read_step(_bad(tmp_path, "garbage.step", data))


def test_read_step_garbage_after_header(tmp_path):
    data = b"ISO-10303-21;\nHEADER;\n#1 = ((( nonsense\x00\x01;\nEND-ISO-10303-21;\n"
    with pytest.raises(NerveInputError, match="could not parse|no shape"):
        read_step(_bad(tmp_path, "garbage2.step", data))


@pytest.mark.parametrize("frac", [0.05, 0.5, 0.95])
def test_read_step_truncated(tmp_path, frac):
    data = _step_path("00000050").read_bytes()
    with pytest.raises(NerveInputError, match="truncated"):
        read_step(_bad(tmp_path, "trunc.step", data[: int(len(data) * frac)]))


def test_read_step_truncated_keeping_end_line(tmp_path):
    """Cut out the middle of DATA but keep the end lines: OCC's parser must still refuse it."""
    data = _step_path("00000050").read_bytes()
    cut = data[: len(data) // 2] + b"\nENDSEC;\nEND-ISO-10303-21;\n"
    with pytest.raises(NerveInputError):
        read_step(_bad(tmp_path, "trunc2.step", cut))


def test_read_step_no_shapes(tmp_path):
    data = (b"ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION(('' ),'2;1');\n"
            b"FILE_NAME('x','2020-01-01T00:00:00',(''),(''),'','','');\n"
            b"FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\n"
            b"DATA;\n#1 = CARTESIAN_POINT('',(0.,0.,0.));\nENDSEC;\nEND-ISO-10303-21;\n")
    with pytest.raises(NerveInputError, match="no shape"):
        read_step(_bad(tmp_path, "noshape.step", data))
