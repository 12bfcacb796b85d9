"""Shared fixtures: the real ABC files, found beside the checkout (never copied into it)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run: CI never fails by chance, and a
# failure found once is found again. (NERVE_CAD_HYPOTHESIS=random explores new examples.)
settings.register_profile("fixed", derandomize=True)
settings.register_profile("random", derandomize=False)
settings.load_profile(os.environ.get("NERVE_CAD_HYPOTHESIS", "fixed"))

REPO = Path(__file__).resolve().parents[1]


def _find_abc() -> Path | None:
    candidates = [os.environ.get("NERVE_CAD_ABC_DIR"), REPO.parent / "shared" / "abc",
                  Path("/work/shared/abc")]
    for c in candidates:
        if c and (Path(c) / "00000050").is_dir():
            return Path(c)
    return None


ABC_DIR = _find_abc()


@pytest.fixture(scope="session")
def abc_dir() -> Path:
    """The shared ABC samples folder. Missing data is an error, not a skip."""
    if ABC_DIR is None:
        pytest.fail("shared ABC samples not found: set NERVE_CAD_ABC_DIR to the shared/abc folder")
    return ABC_DIR


def _find_abc_real() -> Path | None:
    candidates = [os.environ.get("NERVE_CAD_ABC_REAL_DIR"), REPO.parent / "shared" / "abc_real",
                  Path("/work/shared/abc_real")]
    for c in candidates:
        if c and (Path(c) / "00103052").is_dir():
            return Path(c)
    return None


@pytest.fixture(scope="session")
def abc_real_dir() -> Path:
    """The shared folder of 323 real ABC models. Missing data is an error, not a skip."""
    found = _find_abc_real()
    if found is None:
        pytest.fail("shared real ABC models not found: set NERVE_CAD_ABC_REAL_DIR to the "
                    "shared/abc_real folder")
    return found


def abc_file(model: str, kind: str) -> Path:
    """The one file of ``kind`` (step, features, trimesh, stats) of an ABC model id."""
    assert ABC_DIR is not None, "shared ABC samples not found (set NERVE_CAD_ABC_DIR)"
    hits = sorted((ABC_DIR / model).glob(f"{model}_*_{kind}_*"))
    assert len(hits) == 1, f"expected one {kind} file for {model}, found {hits}"
    return hits[0]


@pytest.fixture(scope="session")
def freecadcmd() -> str:
    """Path of freecadcmd; skipped with a reason where absent, unless CI requires it."""
    exe = shutil.which("freecadcmd") or shutil.which("FreeCADCmd")
    if exe is None:
        if os.environ.get("NERVE_CAD_REQUIRE_FREECAD"):
            pytest.fail("freecadcmd not found but NERVE_CAD_REQUIRE_FREECAD is set")
        pytest.skip("freecadcmd not installed (apt-get install freecad-python3)")
    return exe


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread for a test module: on the shared 2-core sandbox two threads spin
    and run 10-50x slower. Use with ``pytestmark = pytest.mark.usefixtures(...)``."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
