"""write_step files open in FreeCAD (Import.insert and Part.read), every edge and type kept."""

from __future__ import annotations

import numpy as np
import pytest
from test_step_export import _box_outline, _mixed

from converters.freecad import FreeCADNotFoundError, freecad_import
from converters.step.write import curveset_to_edges, edges_compound, write_step
from nerve_cad.errors import NerveInputError
from nerve_cad.values.curves import BSpline, Circle, Ellipse, Line
from nerve_cad.values.grid import CurveSet

FREECAD_NAME = {Line: "Line", Circle: "Circle", Ellipse: "Ellipse", BSpline: "BSplineCurve"}


def _expected_types(cs: CurveSet) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in cs.curves:
        name = FREECAD_NAME[type(c)]
        out[name] = out.get(name, 0) + 1
    return out


def _all_kinds() -> CurveSet:
    box = _box_outline(lo=(10, 10, 10), hi=(12, 13, 14))
    return CurveSet(_mixed().curves + box.curves, box.junctions)


@pytest.mark.parametrize("method", ["insert", "read"])
@pytest.mark.parametrize("which", ["box", "all_kinds"])
def test_write_step_imports_in_freecad(tmp_path, freecadcmd, method, which):
    cs = _box_outline() if which == "box" else _all_kinds()
    path = write_step(cs, tmp_path / f"{which}.step")
    r = freecad_import(path, method=method, executable=freecadcmd)
    assert r["ok"], r
    assert not r["crashed"] and r["signal"] is None
    assert r["objects"] == 1
    assert r["edges"] == len(cs.curves)
    assert r["types"] == _expected_types(cs)


def _plain_free_edge_compound(cs: CurveSet, path) -> None:
    """The layout FreeCAD 0.20 cannot import: STEPControl_Writer on a compound of free edges."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPControl import STEPControl_StepModelType, STEPControl_Writer

    from converters.occ import quiet

    writer = STEPControl_Writer()
    with quiet():
        status = writer.Transfer(
            edges_compound(curveset_to_edges(cs)), STEPControl_StepModelType.STEPControl_AsIs
        )
        assert status == IFSelect_ReturnStatus.IFSelect_RetDone
        assert writer.Write(str(path)) == IFSelect_ReturnStatus.IFSelect_RetDone


def test_regression_freecad_0_20_crashes_on_plain_free_edge_compound(tmp_path, freecadcmd):
    """REGRESSION / known FreeCAD bug, kept on purpose.

    FreeCAD 0.20's Import.insert segfaults on the plain STEPControl_Writer layout (one
    wireframe product per edge under an assembly), which is why write_step uses a single
    XCAF label. If this test starts failing, FreeCAD has changed: the plain layout may
    import now; revisit the layout note in converters/step/write.py.
    """
    cs = CurveSet(
        (Line([0, 0, 0], [1, 0, 0]), Circle([0, 0, 0], [0, 0, 1], [1, 0, 0], 2.0)),
        np.zeros((0, 3)),
    )
    path = tmp_path / "plain.step"
    _plain_free_edge_compound(cs, path)
    crashed = freecad_import(path, method="insert", executable=freecadcmd)
    assert crashed["crashed"], crashed
    assert not crashed["ok"]
    assert crashed["signal"] == "SIGSEGV"
    # Part.read reads the same file fine, and the layout write_step uses imports.
    read = freecad_import(path, method="read", executable=freecadcmd)
    assert read["ok"] and read["types"] == {"Line": 1, "Circle": 1}, read
    good = freecad_import(write_step(cs, tmp_path / "good.step"), executable=freecadcmd)
    assert good["ok"] and good["types"] == {"Line": 1, "Circle": 1}, good


def test_missing_freecadcmd_names_the_package(tmp_path, monkeypatch):
    path = write_step(_box_outline(), tmp_path / "box.step")
    with pytest.raises(FreeCADNotFoundError, match="no such FreeCAD console program"):
        freecad_import(path, executable=tmp_path / "no-freecadcmd")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(FreeCADNotFoundError, match="freecad-python3"):
        freecad_import(path)


def test_bad_arguments(tmp_path):
    with pytest.raises(NerveInputError, match="no such STEP file"):
        freecad_import(tmp_path / "missing.step")
    with pytest.raises(ValueError, match="unknown FreeCAD import method"):
        freecad_import(tmp_path / "missing.step", method="open")


def test_real_abc_model_sharp_curves_import(tmp_path, freecadcmd):
    from conftest import abc_file

    from converters.step.read import step_edges

    sharp = [e for e in step_edges(abc_file("00144025", "step")) if e.sharp]
    cs = CurveSet(tuple(e.curve for e in sharp))
    path = write_step(cs, tmp_path / "edges.step")
    for method in ("insert", "read"):
        r = freecad_import(path, method=method, executable=freecadcmd)
        assert r["ok"], r
        assert r["edges"] == len(sharp)
        assert r["types"] == _expected_types(cs)
