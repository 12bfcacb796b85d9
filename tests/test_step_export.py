"""CurveSet -> OCC edges -> STEP, read back with OpenCascade: types, geometry, vertices."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from converters.step.read import read_step
from converters.step.write import curveset_to_edges, edges_compound, write_step
from nerve_cad.errors import NerveInputError
from nerve_cad.values.curves import BSpline, Circle, Ellipse, Line
from nerve_cad.values.grid import CurveSet

OCC_TYPE = {
    "GeomAbs_Line": "Line",
    "GeomAbs_Circle": "Circle",
    "GeomAbs_Ellipse": "Ellipse",
    "GeomAbs_BSplineCurve": "BSpline",
}


def _shapes(shape, kind):
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_VERTEX
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    m = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_EDGE if kind == "edge" else TopAbs_VERTEX, m)
    cast = TopoDS.Edge_s if kind == "edge" else TopoDS.Vertex_s
    return [cast(m.FindKey(i)) for i in range(1, m.Extent() + 1)]


def _edge_types(shape) -> dict[str, int]:
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    out: dict[str, int] = {}
    for e in _shapes(shape, "edge"):
        name = OCC_TYPE.get(BRepAdaptor_Curve(e).GetType().name, "Other")
        out[name] = out.get(name, 0) + 1
    return out


def _vertex_points(shape) -> np.ndarray:
    from OCP.BRep import BRep_Tool

    pts = [BRep_Tool.Pnt_s(v) for v in _shapes(shape, "vertex")]
    return np.array([[p.X(), p.Y(), p.Z()] for p in pts]).reshape(-1, 3)


def _unique_positions(points: np.ndarray, tol: float) -> int:
    reps: list[np.ndarray] = []
    for p in points:
        if not any(np.linalg.norm(p - r) <= tol for r in reps):
            reps.append(p)
    return len(reps)


def _max_deviation(curve, edge, n: int = 41) -> float:
    """Largest distance from the curve value's samples to the OCC edge (projection)."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GeomAPI import GeomAPI_ProjectPointOnCurve
    from OCP.gp import gp_Pnt

    geom = BRep_Tool.Curve_s(edge, 0.0, 0.0)
    if not edge.Location().IsIdentity():
        geom = geom.Transformed(edge.Location().Transformation())
    adaptor = BRepAdaptor_Curve(edge)
    first, last = adaptor.FirstParameter(), adaptor.LastParameter()
    ends = [np.array(geom.Value(t).Coord()) for t in (first, last)]
    worst = 0.0
    for p in curve.evaluate(np.linspace(curve.t0, curve.t1, n)):
        # orthogonal projections inside the range, or an end point
        proj = GeomAPI_ProjectPointOnCurve(gp_Pnt(*p), geom, first, last)
        d = min(np.linalg.norm(p - q) for q in ends)
        if proj.NbPoints() > 0:
            d = min(d, proj.LowerDistance())
        worst = max(worst, d)
    return worst


def _box_outline(lo=(0.0, 0.0, 0.0), hi=(3.0, 2.0, 1.0)) -> CurveSet:
    lo, hi = np.asarray(lo), np.asarray(hi)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    lines = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.sum(corners[i] != corners[j]) == 1:
                lines.append(Line(corners[i], corners[j]))
    assert len(lines) == 12
    return CurveSet(tuple(lines), corners)


def _mixed() -> CurveSet:
    rng = np.random.default_rng(3)
    ctrl = np.cumsum(rng.normal(size=(6, 3)), axis=0) + [0, 0, 10]
    cp = np.array(
        [[np.cos(a), np.sin(a), 30.0] for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    )
    cp = np.vstack([cp, cp[:3]])
    curves = (
        Circle([0, 0, 0], [0, 0, 1], [1, 0, 0], 2.0),  # full circle
        Circle([5, 0, 0], [0, 1, 0], [1, 0, 0], 1.0, 0.3, 2.0),  # arc
        Ellipse([0, 5, 0], [0, 0, 1], [1, 0, 0], 3.0, 1.0),  # full ellipse
        Ellipse([0, 9, 0], [1, 1, 0], [0, 0, 1], 1.0, 2.5, -0.5, 1.5),  # arc, minor > major
        BSpline(np.r_[0, 0, 0, 0, 0.4, 0.7, 1, 1, 1, 1], ctrl, 3),  # non-rational
        BSpline(
            np.r_[0, 0, 0, 1, 1, 1],
            [[0, 0, 20], [1, 1, 20], [2, 0, 20]],
            2,
            weights=[1.0, np.sqrt(0.5), 1.0],
        ),  # rational
        BSpline(np.arange(len(cp) + 4, dtype=float), cp, 3, periodic=True),  # periodic
    )
    return CurveSet(curves)


def test_box_outline_edges_share_eight_vertices(tmp_path):
    cs = _box_outline()
    edges = curveset_to_edges(cs)
    assert len(edges) == 12
    assert len(_shapes(edges_compound(edges), "vertex")) == 8

    path = write_step(cs, tmp_path / "box.step")
    shape = read_step(path)
    assert _edge_types(shape) == {"Line": 12}
    pts = _vertex_points(shape)
    # The file has no vertex topology (see the module docstring): one vertex per edge end,
    # but the ends of edges meeting at a corner are written at the very same point.
    assert _unique_positions(pts, 1e-9) == 8
    corners = cs.junctions
    assert np.max(np.min(np.linalg.norm(pts[:, None] - corners[None], axis=2), axis=1)) < 1e-9
    read_edges = _shapes(shape, "edge")
    for line in cs.curves:
        assert min(_max_deviation(line, e) for e in read_edges) < 1e-9


def test_mixed_types_round_trip_with_geometry(tmp_path):
    cs = _mixed()
    path = write_step(cs, tmp_path / "mixed.step")
    shape = read_step(path)
    assert _edge_types(shape) == {"Circle": 2, "Ellipse": 2, "BSpline": 3}
    read_edges = _shapes(shape, "edge")
    for i, c in enumerate(cs.curves):
        dev = min(_max_deviation(c, e) for e in read_edges)
        assert dev < 1e-7, f"curve {i}: {dev}"
    # and the read edges' lengths match (catches a wrong trimming range)
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GCPnts import GCPnts_AbscissaPoint

    adaptors = [BRepAdaptor_Curve(e) for e in read_edges]
    lengths = sorted(
        GCPnts_AbscissaPoint.Length_s(a, a.FirstParameter(), a.LastParameter(), 1e-10)
        for a in adaptors
    )
    ours = sorted(c.length() for c in cs.curves)
    np.testing.assert_allclose(lengths, ours, rtol=1e-3)


def test_closed_curves_are_closed_edges_with_one_vertex():
    from OCP.BRep import BRep_Tool

    cs = _mixed()
    edges = curveset_to_edges(cs)
    for c, e in zip(cs.curves, edges, strict=True):
        n_v = len(_shapes(e, "vertex"))
        assert n_v == (1 if c.is_closed else 2)
        assert BRep_Tool.IsClosed_s(e) == c.is_closed


def test_rational_weights_kept():
    from OCP.BRep import BRep_Tool

    cs = _mixed()
    edge = curveset_to_edges(CurveSet((cs.curves[5],)))[0]
    geom = BRep_Tool.Curve_s(edge, 0.0, 0.0)
    assert geom.IsRational()
    # a quarter circle: every point at distance sqrt(2) from (1, -1, 20)
    pts = cs.curves[5].evaluate(np.linspace(0, 1, 11))
    np.testing.assert_allclose(np.linalg.norm(pts - [1, -1, 20], axis=1), np.sqrt(2), rtol=1e-12)


def test_units_declared_and_numbers_unscaled(tmp_path):
    cs = _box_outline(hi=(3.0, 2.0, 1.0))
    path = write_step(cs, tmp_path / "box_in.step", units="INCH")
    text = path.read_text()
    assert "INCH" in text.upper()
    assert "CARTESIAN_POINT('',(3.,2.,1.))" in text.replace(" ", "")
    # OpenCascade reads into millimetres: 25.4 times the written numbers.
    pts = _vertex_points(read_step(path))
    np.testing.assert_allclose(pts.max(axis=0), [3 * 25.4, 2 * 25.4, 25.4], rtol=1e-9)
    mm = write_step(cs, tmp_path / "box_mm.step")
    np.testing.assert_allclose(_vertex_points(read_step(mm)).max(axis=0), [3, 2, 1], rtol=1e-9)


def test_bad_curve_error_names_index_and_type(tmp_path):
    good = tmp_path / "out.step"
    write_step(_box_outline(), good)
    before = good.read_bytes()
    bad = CurveSet((Line([0, 0, 0], [1, 0, 0]), Line([1, 0, 0], [1, 0, 1e-12])))
    with pytest.raises(ValueError, match=r"curve 1 \(Line\)"):
        write_step(bad, good)
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.step"]


@pytest.mark.parametrize("where", ["missing", "under_file", "proc"])
def test_unwritable_output_raises_and_leaves_no_file(tmp_path, where):
    if where == "missing":
        out = tmp_path / "no" / "such" / "edges.step"
    elif where == "under_file":
        (tmp_path / "plain").write_text("x")
        out = tmp_path / "plain" / "edges.step"
    else:
        if not Path("/proc/self").is_dir():
            pytest.skip("no /proc on this system")
        out = Path("/proc/self/edges.step")
    with pytest.raises(NerveInputError) as info:
        write_step(_box_outline(), out)
    assert str(out) in str(info.value)
    assert not os.path.exists(out)
    if where != "proc":
        assert [p.name for p in tmp_path.rglob("*") if p.is_file() and p.name != "plain"] == []


def test_unknown_units_and_empty_curveset(tmp_path):
    with pytest.raises(ValueError, match="unknown STEP length unit"):
        write_step(_box_outline(), tmp_path / "a.step", units="furlong")
    with pytest.raises(ValueError, match="no curves"):
        write_step(CurveSet(()), tmp_path / "b.step")
    assert list(tmp_path.iterdir()) == []


def test_background_writer_writes_what_write_step_writes(tmp_path):
    from converters.step.background import BackgroundStepWriter

    cs = _mixed()
    with BackgroundStepWriter() as writer:
        assert writer.in_background  # a forked child that is loading OpenCascade
        child = writer._process.pid
        assert child != os.getpid()
        out = writer.write(cs, tmp_path / "bg.step")
        assert not writer.in_background  # one file per writer; the child has finished
        assert writer.child_peak_mib > 50  # it had OpenCascade loaded
    inline = write_step(cs, tmp_path / "inline.step")
    assert out == tmp_path / "bg.step"
    assert _edge_types(read_step(out)) == _edge_types(read_step(inline))
    strip = [x for x in out.read_text().splitlines() if "FILE_NAME" not in x]
    assert strip == [x for x in inline.read_text().splitlines() if "FILE_NAME" not in x]
    # a second write on the same writer happens in this process, with the same result
    again = writer.write(cs, tmp_path / "again.step")
    assert _edge_types(read_step(again)) == _edge_types(read_step(inline))


def test_a_write_given_its_plan_loads_opencascade_alone(tmp_path):
    """What the background writer's child does: given the edge plan made elsewhere, a write
    evaluates no curve value and merges no vertex itself, so it imports no scipy (a fresh
    interpreter here, as the child has none loaded); the file is the one written without."""
    import pickle
    import subprocess
    import sys

    from converters.step.plan import plan_edges

    cs = _mixed()
    job = tmp_path / "job.pkl"
    job.write_bytes(pickle.dumps((cs, plan_edges(cs), str(tmp_path / "planned.step"))))
    script = ("import pickle, sys; from converters.step.write import preload, write_step; "
              "preload(); cs, plan, out = pickle.load(open(sys.argv[1], 'rb')); "
              "write_step(cs, out, plan=plan); "
              "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, "-c", script, str(job)], capture_output=True,
                         text=True, cwd=root, timeout=120, check=True)
    assert run.stdout.strip() == "[]"
    inline = write_step(cs, tmp_path / "inline.step")
    strip = [x for x in (tmp_path / "planned.step").read_text().splitlines()
             if "FILE_NAME" not in x]
    assert strip == [x for x in inline.read_text().splitlines() if "FILE_NAME" not in x]


def test_background_writer_raises_the_childs_errors_here(tmp_path):
    from converters.step.background import BackgroundStepWriter

    out = tmp_path / "no" / "edges.step"
    with BackgroundStepWriter() as writer, pytest.raises(NerveInputError) as info:
        writer.write(_box_outline(), out)
    assert info.value.path == str(out) and not out.exists()
    with BackgroundStepWriter() as writer, pytest.raises(ValueError, match="no curves"):
        writer.write(CurveSet(()), tmp_path / "b.step")
    with BackgroundStepWriter(enabled=False) as writer:
        assert not writer.in_background
        assert writer.write(_box_outline(), tmp_path / "c.step").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.step"]


def test_background_writer_that_dies_on_its_job_is_one_error_not_a_retry(tmp_path):
    """A crash of OpenCascade in the writer child (here: SIGSEGV sent while it writes) is
    reported, not retried in the calling process (where it would crash that one too). The
    signal is timed from the end of the job's hand-over, so that it lands on the write: a
    child gone before it has the job is written around in this process, and handing the
    20000 lines over (pickled and sent) took 0.8 s on a busy 2-core machine."""
    import signal
    import threading

    from converters.step.background import BackgroundStepWriter

    rng = np.random.default_rng(0)
    starts = rng.random((20000, 3)) * 100
    cs = CurveSet(tuple(Line(a, a + rng.random(3) + 0.5) for a in starts))
    out = tmp_path / "big.step"
    with BackgroundStepWriter() as writer:
        child, conn = writer._process.pid, writer._conn
        hand_over = conn.send

        def send_then_kill(job):
            hand_over(job)
            if job is not None:
                threading.Timer(0.5, os.kill, (child, signal.SIGSEGV)).start()

        conn.send = send_then_kill
        with pytest.raises(NerveInputError, match="crashed writing these curves") as info:
            writer.write(cs, out)
    assert "SIGSEGV" in str(info.value) and not out.exists()
