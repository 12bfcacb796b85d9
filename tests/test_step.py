"""STEP reading, edges, curve values, sharpness and meshing (converters/step/read.py, edges.py,
curves.py, topology.py, mesh.py)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import ABC_DIR

from converters.step.mesh import mesh_shape
from converters.step.read import (
    read_step,
    seam_edges,
    shape_edges,
    sharp_curves,
    step_edges,
    summarize_step,
)
from nerve_cad.errors import NerveInputError
from nerve_cad.values.curves import curve_type_name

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


# ---------------------------------------------------------------- edges


def _occ_edge_census(shape):
    """(edges in the TopExp map, degenerate, seam) counted straight from OCC."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp, TopExp_Explorer
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    emap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_EDGE, emap)
    degenerate = sum(BRep_Tool.Degenerated_s(TopoDS.Edge_s(emap.FindKey(i)))
                     for i in range(1, emap.Size() + 1))
    seams = TopTools_IndexedMapOfShape()
    fx = TopExp_Explorer(shape, TopAbs_ShapeEnum.TopAbs_FACE)
    while fx.More():
        face = TopoDS.Face_s(fx.Current())
        ex = TopExp_Explorer(face, TopAbs_ShapeEnum.TopAbs_EDGE)
        while ex.More():
            e = TopoDS.Edge_s(ex.Current())
            if BRep_Tool.IsClosed_s(e, face) and not BRep_Tool.Degenerated_s(e):
                seams.Add(e)
            ex.Next()
        fx.Next()
    return emap.Size(), degenerate, seams.Size()


@pytest.fixture(scope="module")
def shared_edges():
    return {m: (read_step(_step_path(m)), step_edges(_step_path(m))) for m in STEP_MODELS}


@pytest.mark.parametrize("model", STEP_MODELS)
def test_edge_counts_vs_step_text(model, shared_edges):
    """One listed edge per EDGE_CURVE of the STEP text; OCC's edges = pieces + seams + degenerate.

    On reading, OCC's shape healing adds seam edges to periodic faces written without them
    and, where a closed boundary circle's vertex is not on the new seam, cuts the circle
    there (00009999: 12 EDGE_CURVE, 14 OCC curve edges). shape_edges joins such pieces into
    one edge again and leaves seams and degenerate edges out.
    """
    shape, edges = shared_edges[model]
    n_text = len(re.findall(r"=\s*EDGE_CURVE\s*\(", _step_path(model).read_text()))
    n_map, n_degen, n_seam = _occ_edge_census(shape)
    assert [e.index for e in edges] == list(range(len(edges)))
    assert sum(len(e.pieces) for e in edges) + n_degen + n_seam == n_map
    assert len(edges) == n_text
    for e in edges:
        if len(e.pieces) > 1:  # only split circles / ellipses are joined, into whole ones
            assert e.kind in ("Circle", "Ellipse") and e.curve.is_full
    assert all(e.n_faces == 2 for e in edges), "closed solids: every edge has two faces"


def test_curve_kinds_cover_shared_files(shared_edges):
    kinds = {e.kind for _, edges in shared_edges.values() for e in edges}
    assert {"Line", "Circle", "Ellipse", "BSpline"} <= kinds


@pytest.mark.parametrize("model", STEP_MODELS)
def test_curve_values_match_occ(model, shared_edges):
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    _, edges = shared_edges[model]
    for e in edges:
        assert curve_type_name(e.curve) == (e.kind if e.kind != "Other" else "BSpline")
        a, b = e.t_range
        refs, offset = [], a
        for piece in e.pieces:  # one piece, or a split circle's pieces in order
            ad = BRepAdaptor_Curve(piece)
            pa, pb = ad.FirstParameter(), ad.LastParameter()
            if len(e.pieces) == 1:
                assert (a, b) == (pa, pb)
            t = np.linspace(pa, pb, 17)
            ref = np.array([[p.X(), p.Y(), p.Z()] for p in (ad.Value(float(x)) for x in t)])
            # the joined edge's parameter runs on from piece to piece
            got = e.evaluate_occ(t - pa + offset)
            offset += pb - pa
            scale = max(1.0, float(np.abs(ref).max()))
            assert np.abs(got - ref).max() <= 1e-9 * scale, (model, e.index, e.kind)
            assert np.allclose(e.occ_parameter(e.curve_parameter(t)), t)
            refs.append(ref)
        assert offset == pytest.approx(b, abs=1e-9)
        # the value covers exactly the edge
        assert np.allclose(e.curve.start, refs[0][0], atol=1e-9 * scale)
        assert np.allclose(e.curve.end, refs[-1][-1], atol=1e-9 * scale)


def _by_sharp(edges):
    return sorted((e.kind, e.sharp) for e in edges)


def test_box_edges():
    import cadquery as cq

    edges = shape_edges(cq.Workplane().box(10, 20, 30).val().wrapped)
    assert _by_sharp(edges) == [("Line", True)] * 12
    assert all(e.n_faces == 2 and abs(e.dihedral_deg - 90.0) < 1e-6 for e in edges)
    lengths = sorted(round(e.curve.length(), 9) for e in edges)
    assert lengths == [10.0] * 4 + [20.0] * 4 + [30.0] * 4


def test_filleted_box_edges():
    import cadquery as cq
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_SurfaceType

    solid = cq.Workplane().box(10, 20, 30).edges("|Z").edges(">X and >Y").fillet(2).val()
    shape = solid.wrapped
    edges = shape_edges(shape)
    fillet_faces = [f for f in solid.Faces()
                    if BRepAdaptor_Surface(f.wrapped).GetType()
                    == GeomAbs_SurfaceType.GeomAbs_Cylinder]
    assert len(fillet_faces) == 1
    fillet_edges = [e for e in edges
                    if any(e._edge.IsSame(x.wrapped) for x in fillet_faces[0].Edges())]
    assert len(edges) == 15 and len(fillet_edges) == 4
    tangent = [e for e in fillet_edges if not e.sharp]
    assert sorted(e.kind for e in tangent) == ["Line", "Line"]
    assert all(e.dihedral_deg < 1e-6 for e in tangent)
    arcs = [e for e in fillet_edges if e.sharp]
    assert sorted(e.kind for e in arcs) == ["Circle", "Circle"]
    for arc in arcs:
        assert abs(arc.curve.radius - 2.0) < 1e-9 and not arc.curve.is_full
        assert abs(arc.curve.length() - np.pi) < 1e-9
    assert sum(e.sharp for e in edges) == 13


def test_cylinder_edges():
    import cadquery as cq

    shape = cq.Workplane().cylinder(10, 3).val().wrapped
    n_map, n_degen, n_seam = _occ_edge_census(shape)
    assert (n_map, n_seam) == (3, 1)
    edges = shape_edges(shape)
    assert _by_sharp(edges) == [("Circle", True)] * 2
    assert all(e.curve.is_full and abs(e.curve.radius - 3) < 1e-9 for e in edges)


def test_open_shell_free_edges_sharp():
    import cadquery as cq

    box = cq.Workplane().box(1, 2, 3).val()
    faces = box.Faces()
    top = max(faces, key=lambda f: f.Center().z)
    shell = cq.Shell.makeShell([f for f in faces if not f.isSame(top)])
    edges = shape_edges(shell.wrapped)
    assert len(edges) == 12
    free = [e for e in edges if e.n_faces == 1]
    assert len(free) == 4 and all(e.sharp and e.dihedral_deg is None for e in free)
    assert all(e.sharp for e in edges)


def _unsewn_step(solid, path: Path) -> Path:
    """The solid's faces, each a copy with its own edges, written as one STEP compound."""
    import cadquery as cq
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Copy

    faces = [cq.Face(BRepBuilderAPI_Copy(f.wrapped).Shape()) for f in solid.Faces()]
    cq.Compound.makeCompound(faces).exportStep(str(path))
    return path


def test_unsewn_faces_are_sewn_on_reading(tmp_path):
    """A STEP of faces that touch along separate edge copies reads as the sewn part: the
    fillet's tangent lines are not sharp, each edge is listed once with two faces."""
    import cadquery as cq

    solid = cq.Workplane().box(10, 20, 30).edges("|Z").edges(">X and >Y").fillet(2).val()
    unsewn = cq.importers.importStep(str(_unsewn_step(solid, tmp_path / "unsewn.step")))
    raw = shape_edges(unsewn.val().wrapped)  # as the file holds it: 2 copies of each edge
    assert len(raw) == 30 and all(e.n_faces == 1 and e.sharp for e in raw)
    edges = step_edges(tmp_path / "unsewn.step")
    assert _by_sharp(edges) == _by_sharp(shape_edges(solid.wrapped))
    assert len(edges) == 15 and all(e.n_faces == 2 for e in edges)
    assert sum(e.sharp for e in edges) == 13


def test_open_shell_stays_open_on_reading(tmp_path):
    """Sewing closes only what touches: a box without its top keeps four free edges."""
    import cadquery as cq

    box = cq.Solid.makeBox(1, 2, 3)
    faces = [f for f in box.Faces() if f.Center().z < 2.9]
    edges = step_edges(_unsewn_step(cq.Shell.makeShell(faces), tmp_path / "open.step"))
    assert len(edges) == 12 and all(e.sharp for e in edges)
    assert sorted(e.n_faces for e in edges) == [1] * 4 + [2] * 8


def test_wire_only_edges(tmp_path):
    import cadquery as cq

    comp = cq.Compound.makeCompound([
        cq.Edge.makeLine(cq.Vector(0, 0, 0), cq.Vector(1, 0, 0)),
        cq.Edge.makeCircle(2.0),
        cq.Edge.makeSpline([cq.Vector(0, 0, 0), cq.Vector(1, 1, 0), cq.Vector(2, 0, 1)]),
    ])
    p = tmp_path / "wires.step"
    comp.exportStep(str(p))
    edges = step_edges(p)
    assert sorted(e.kind for e in edges) == ["BSpline", "Circle", "Line"]
    assert all(e.n_faces == 0 and e.sharp and e.dihedral_deg is None for e in edges)
    assert len(sharp_curves(p)) == 3


def test_sharp_angle_threshold():
    import cadquery as cq

    # a wedge-like extrusion with a 5 degree kink along one edge
    pts = [(0, 0), (10, 0), (20, 10 * np.tan(np.radians(5))), (20, 5), (0, 5)]
    solid = cq.Workplane("XY").polyline(pts).close().extrude(3).val().wrapped
    kink = [e for e in shape_edges(solid) if e.dihedral_deg is not None
            and abs(e.dihedral_deg - 5.0) < 1e-6]
    assert len(kink) == 1 and not kink[0].sharp
    loose = shape_edges(solid, sharp_angle=4.0)
    assert loose[kink[0].index].sharp


# ---------------------------------------------------------------- mesh_shape


def _edge_use_counts(faces: np.ndarray) -> np.ndarray:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


def _signed_volume(m) -> float:
    a, b, c = (m.vertices[m.faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _distance_near(curve, p, t, h) -> float:
    """Distance from p to the curve, searching around parameter t (window +-h, refined)."""
    d = np.inf
    for _ in range(6):
        ts = np.clip(np.linspace(t - h, t + h, 41), curve.t0, curve.t1)
        dist = np.linalg.norm(curve.evaluate(ts) - p, axis=1)
        t, d, h = ts[dist.argmin()], float(dist.min()), h / 10.0
    return d


def _assert_edge_vertices_on_curves(m, edges, tol):
    assert sorted(m.edge_vertices) == [e.index for e in edges]
    for e in edges:
        ids = m.edge_vertices[e.index]
        assert ids.dtype == np.int64 and len(ids) >= 2
        dense_t = np.linspace(e.curve.t0, e.curve.t1, 2001)
        dense = e.curve.evaluate(dense_t)
        pts = m.vertices[ids]
        d = np.linalg.norm(pts[:, None, :] - dense[None, :, :], axis=2)
        order = d.argmin(axis=1)
        h = dense_t[1] - dense_t[0]
        for p, t in zip(pts, dense_t[order], strict=True):
            assert _distance_near(e.curve, p, t, h) <= tol, (e.index, e.kind)
        # in order of increasing parameter (a closed edge returns to its start at the end)
        inner = order[1:-1] if e.curve.is_closed else order
        assert np.all(np.diff(inner) > 0), (e.index, e.kind)


@pytest.mark.parametrize("make", ["box", "cylinder", "fillet", "sphere"])
def test_mesh_cadquery_parts_watertight(make):
    import cadquery as cq

    wp = cq.Workplane()
    solid = {"box": lambda: wp.box(10, 20, 30),
             "cylinder": lambda: wp.cylinder(10, 3),
             "fillet": lambda: wp.box(10, 20, 30).edges("|Z").fillet(2),
             "sphere": lambda: wp.sphere(3)}[make]().val()
    m = mesh_shape(solid.wrapped, linear_deflection=0.05)
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    assert m.faces.shape[1] == 3 and m.face_ids.shape == (len(m.faces),)
    assert set(np.unique(m.face_ids)) == set(range(len(solid.Faces())))
    assert np.all(_edge_use_counts(m.faces) == 2), "every mesh edge shared by two triangles"
    assert len(np.unique(m.faces)) == len(m.vertices), "no unused vertices"
    # consistently oriented outward: signed volume close to the solid's volume
    assert _signed_volume(m) == pytest.approx(solid.Volume(), rel=0.03)
    _assert_edge_vertices_on_curves(m, shape_edges(solid.wrapped), 1e-6)


@pytest.mark.parametrize("model", STEP_MODELS)
def test_mesh_shared_files(model, shared_edges):
    shape, edges = shared_edges[model]
    m = mesh_shape(shape, linear_deflection=0.5)
    counts = _edge_use_counts(m.faces)
    assert np.mean(counts == 2) > 0.999, "watertight except for a few mesh edges"
    assert _signed_volume(m) > 0
    scale = float(np.ptp(m.vertices, axis=0).max())
    _assert_edge_vertices_on_curves(m, edges, 1e-6 * scale)


def _face_areas(shape) -> np.ndarray:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    fmap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_FACE, fmap)
    out = []
    for i in range(1, fmap.Size() + 1):
        props = GProp_GProps()
        BRepGProp.SurfaceProperties_s(TopoDS.Face_s(fmap.FindKey(i)), props)
        out.append(props.Mass())
    return np.array(out)


def _triangle_areas(m) -> np.ndarray:
    a, b, c = (m.vertices[m.faces[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


@pytest.fixture(scope="module")
def cusp_model():
    """00013700 at build-dataset's deflection: BRepMesh leaves one B-spline face unmeshed.

    Two of that face's boundary B-splines run together into a cusp, so their polygons cross
    in the face's (u, v) plane (BRepMesh: self-intersecting wire) at most deflections.
    """
    from nerve_cad import constants

    shape = read_step(_step_path("00013700"))
    edges = shape_edges(shape)
    pts = np.vstack([e.curve.sample(max(e.curve.length(), 1e-9) / 8) for e in edges])
    diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
    return shape, edges, constants.STEP_MESH_DEFLECTION_REL * diag


def test_mesh_face_left_unmeshed_is_retried(cusp_model):
    import time

    shape, edges, deflection = cusp_model
    areas = _face_areas(shape)
    t = time.perf_counter()
    m = mesh_shape(shape, linear_deflection=deflection)
    seconds = time.perf_counter() - t
    assert seconds < 20.0, "re-meshing the whole shape finer took 22 s; the retry must not"
    assert len(m.retried_faces) >= 1 and m.skipped_faces == ()
    retried = [f for f, _ in m.retried_faces]
    assert all(d > deflection for _, d in m.retried_faces)
    # every face has triangles; the mesh's faces cover all but chord error of the area
    assert set(np.unique(m.face_ids)) == set(range(len(areas)))
    per_face = np.bincount(m.face_ids, weights=_triangle_areas(m), minlength=len(areas))
    assert per_face.sum() / areas.sum() > 0.99
    assert areas[np.unique(m.face_ids)].sum() / areas.sum() > 0.999
    for f in retried:
        assert per_face[f] == pytest.approx(areas[f], rel=0.1)
    # without the retried faces the mesh is watertight but for its border along B-rep edges
    rest = m.faces[~np.isin(m.face_ids, retried)]
    e = np.sort(np.concatenate([rest[:, [0, 1]], rest[:, [1, 2]], rest[:, [2, 0]]]), axis=1)
    pairs, counts = np.unique(e, axis=0, return_counts=True)
    chain_segments = {tuple(sorted(p)) for ids in m.edge_vertices.values()
                      for p in zip(ids[:-1], ids[1:], strict=True)}
    open_edges = [tuple(p) for p in pairs[counts != 2]]
    assert open_edges and set(open_edges) <= chain_segments
    assert np.all(counts <= 2)
    scale = float(np.ptp(m.vertices, axis=0).max())
    _assert_edge_vertices_on_curves(m, edges, 1e-6 * scale)
    # meshing the same shape again (another deflection, then this one) gives the same mesh
    mesh_shape(shape, linear_deflection=2 * deflection)
    again = mesh_shape(shape, linear_deflection=deflection)
    assert again.retried_faces == m.retried_faces
    assert np.array_equal(again.faces, m.faces) and np.array_equal(again.vertices, m.vertices)


def test_mesh_unmeshable_face_skipped_only_when_small(cusp_model):
    shape, edges, deflection = cusp_model
    areas = _face_areas(shape)
    failing = [f for f, _ in mesh_shape(shape, linear_deflection=deflection).retried_faces]
    share = areas[failing].sum() / areas.sum()
    assert 0 < share < 0.01
    with pytest.raises(ValueError, match=rf"face\(s\) \[{failing[0]}.*without a triangulation"):
        mesh_shape(shape, linear_deflection=deflection, retry_factors=())
    m = mesh_shape(shape, linear_deflection=deflection, retry_factors=(),
                   skip_area_rel=2 * share)
    assert m.skipped_faces == tuple(failing) and m.retried_faces == ()
    assert not set(failing) & set(np.unique(m.face_ids))
    assert set(np.unique(m.face_ids)) | set(failing) == set(range(len(areas)))
    scale = float(np.ptp(m.vertices, axis=0).max())
    _assert_edge_vertices_on_curves(m, edges, 1e-6 * scale)


def test_mesh_unmeshable_face_alone(cusp_model):
    """The failing face as a shape of its own: retried; or skipped, its edges still listed."""
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    shape, _, deflection = cusp_model
    failing = [f for f, _ in mesh_shape(shape, linear_deflection=deflection).retried_faces]
    fmap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_FACE, fmap)
    face = TopoDS.Face_s(fmap.FindKey(failing[0] + 1))
    edges = shape_edges(face)
    assert edges and all(e.n_faces == 1 for e in edges)
    m = mesh_shape(face, linear_deflection=deflection)
    assert [f for f, _ in m.retried_faces] == [0] and len(m.faces) > 0
    assert np.all(_edge_use_counts(m.faces) <= 2)
    _assert_edge_vertices_on_curves(m, edges, 1e-6 * float(np.ptp(m.vertices, axis=0).max()))
    m = mesh_shape(face, linear_deflection=deflection, retry_factors=(), skip_area_rel=1.5)
    assert m.skipped_faces == (0,) and len(m.faces) == 0
    _assert_edge_vertices_on_curves(m, edges, 1e-6 * float(np.ptp(m.vertices, axis=0).max()))


def test_mesh_wire_only(tmp_path):
    import cadquery as cq

    comp = cq.Compound.makeCompound([
        cq.Edge.makeLine(cq.Vector(0, 0, 0), cq.Vector(1, 0, 0)),
        cq.Edge.makeCircle(2.0),
    ])
    m = mesh_shape(comp.wrapped, linear_deflection=0.01)
    assert len(m.faces) == 0 and len(m.edge_vertices) == 2
    _assert_edge_vertices_on_curves(m, shape_edges(comp.wrapped), 1e-7)


def test_mesh_bad_deflection():
    import cadquery as cq

    with pytest.raises(ValueError, match="deflection"):
        mesh_shape(cq.Workplane().box(1, 1, 1).val().wrapped, linear_deflection=0)


# ---------------------------------------------------------------- summarize_step


@pytest.mark.parametrize("model", ["00000050", "00013700"])
def test_summarize_step(model, shared_edges):
    import json

    summary = summarize_step(_step_path(model))
    assert set(summary) == {"kind", "edges", "sharp"} and summary["kind"] == "step"
    _, edges = shared_edges[model]
    assert sum(summary["edges"].values()) == len(edges)
    assert sum(summary["sharp"].values()) == sum(e.sharp for e in edges)
    assert set(summary["sharp"]) == set(summary["edges"])
    for kind, n in summary["edges"].items():
        assert n == sum(e.kind == kind for e in edges) > 0
        assert 0 <= summary["sharp"][kind] <= n
    assert json.loads(json.dumps(summary)) == summary


def test_summarize_step_bad_input(tmp_path):
    with pytest.raises(NerveInputError):
        summarize_step(tmp_path / "missing.step")


# ---------------------------------------------------------------- agreement with ABC labels


def _features_path(model: str) -> Path:
    hits = sorted((ABC_DIR / model).glob(f"{model}_*_features_*.yml"))
    assert len(hits) == 1, hits
    return hits[0]


@pytest.fixture(scope="module")
def features():
    from converters.abc.load import load_features

    return {m: load_features(_features_path(m)) for m in ("00000050", "00009999")}


@pytest.fixture(scope="module")
def agreements(features, shared_edges):
    from converters.abc.agreement import edge_agreement

    out = {}
    for m in ("00000050", "00009999"):
        shape, edges = shared_edges[m]
        out[m] = edge_agreement(edges, seam_edges(shape), features[m].curves)
    return out


def test_feature_agreement_from_files(agreements):
    from converters.abc.agreement import feature_agreement

    a = feature_agreement(_step_path("00009999"), _features_path("00009999"))
    assert a == agreements["00009999"]


@pytest.mark.parametrize("model", ["00000050", "00009999"])
def test_agreement_structure(model, agreements, shared_edges):
    a = agreements[model]
    _, edges = shared_edges[model]
    assert a.n_edges == len(edges)
    # every STEP curve edge is matched; the YAML (written from OCC's reading of the STEP, as
    # ABC's tools did) lists each piece of a circle that the reader split, and shape_edges
    # joins them: those extra YAML curves land on the joined edge
    assert a.n_edges_matched == a.n_edges
    n_extra = sum(len(e.pieces) - 1 for e in edges)
    assert n_extra >= 1 and a.n_matched == a.n_edges + n_extra
    on_edge = np.bincount([m.edge_index for m in a.matches if m.edge_index is not None],
                          minlength=len(edges))
    assert np.array_equal(on_edge, [len(e.pieces) for e in edges])
    assert a.type_agree == a.n_matched
    # the YAML curves on no STEP curve edge are the seams, which the YAML lists as not sharp
    unmatched = [m for m in a.matches if m.edge_index is None]
    assert a.n_on_seams == len(unmatched) == a.n_curves - a.n_matched
    assert not any(m.feature_sharp for m in unmatched)
    assert [m.feature_index for m in a.matches] == list(range(a.n_curves))


def test_agreement_00000050(agreements, shared_edges):
    a = agreements["00000050"]
    _, edges = shared_edges["00000050"]
    assert (a.n_curves, a.n_yaml_sharp) == (106, 77)
    assert a.sharp_agree >= 102  # measured: 102 of 106 (docs/sharpness.md)
    # the disagreements are G1 (tangent) joins of two cylinders that ABC calls sharp
    for m in a.disagreements():
        e = edges[m.edge_index]
        assert m.feature_sharp and not e.sharp and e.kind == "Line"
        assert e.dihedral_deg < 1e-6


def test_agreement_00009999(agreements):
    a = agreements["00009999"]
    assert (a.n_curves, a.n_yaml_sharp) == (22, 8)
    assert a.sharp_agree == 22 and a.n_step_sharp == 8


def test_matching_uses_geometry_not_order(shared_edges, features):
    import dataclasses

    from converters.abc.agreement import default_tolerance, match_edges_to_features
    from nerve_cad.values.curves import transform_curve

    _, edges = shared_edges["00009999"]
    curves = features["00009999"].curves
    tol = default_tolerance(edges)
    ref = {m.feature_index: m.edge_index for m in match_edges_to_features(edges, curves)}
    shuffled = [edges[i] for i in np.random.default_rng(1).permutation(len(edges))]
    shuffled = [dataclasses.replace(e, index=i) for i, e in enumerate(shuffled)]
    got = match_edges_to_features(shuffled, curves[::-1], tolerance=tol)
    for m in got:
        expect = ref[m.feature_index]
        if expect is None:
            assert m.edge_index is None
        else:
            assert shuffled[m.edge_index].curve is edges[expect].curve
    moved = [dataclasses.replace(e, curve=transform_curve(e.curve, 1.0, [0.0, 0.0, 50 * tol]))
             for e in edges]
    assert all(m.edge_index is None for m in match_edges_to_features(moved, curves,
                                                                     tolerance=tol))


# ---------------------------------------------------------------- other OCC curve kinds


def _other_kind_edges():
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.Geom import Geom_BezierCurve, Geom_Hyperbola, Geom_OffsetCurve, Geom_Parabola
    from OCP.GeomAPI import GeomAPI_PointsToBSpline
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt
    from OCP.TColgp import TColgp_Array1OfPnt

    def arr(pts):
        a = TColgp_Array1OfPnt(1, len(pts))
        for i, p in enumerate(pts):
            a.SetValue(i + 1, gp_Pnt(*p))
        return a

    ax = gp_Ax2(gp_Pnt(1, 2, 3), gp_Dir(0, 0.6, 0.8), gp_Dir(1, 0, 0))
    spline = GeomAPI_PointsToBSpline(arr([(0, 0, 0), (1, 1, 0), (2, 0, 0), (3, 1, 0)])).Curve()
    made = {
        "bezier": (Geom_BezierCurve(arr([(0, 0, 0), (1, 2, 0), (3, 2, 1), (4, 0, 0)])), 0, 1),
        "parabola": (Geom_Parabola(ax, 2.0), -1.0, 2.0),
        "hyperbola": (Geom_Hyperbola(ax, 3.0, 1.0), -0.5, 1.0),
        "offset": (Geom_OffsetCurve(spline, 0.3, gp_Dir(0, 0, 1)), 0.0, 1.0),
    }
    out = {}
    for name, (geom, a, b) in made.items():
        builder = BRepBuilderAPI_MakeEdge(geom, a, b)
        assert builder.IsDone(), name
        out[name] = builder.Edge()
    return out


@pytest.mark.parametrize("name,exact", [("bezier", True), ("parabola", True),
                                        ("hyperbola", False), ("offset", False)])
def test_other_kinds_become_bsplines(name, exact):
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    from nerve_cad import constants

    edge = _other_kind_edges()[name]
    (e,) = shape_edges(edge)
    assert e.kind == "Other" and curve_type_name(e.curve) == "BSpline"
    assert e.n_faces == 0 and e.sharp
    if exact:
        assert e.approx_error == 0.0
    else:
        assert 0.0 < e.approx_error <= constants.STEP_APPROX_TOLERANCE
    ad = BRepAdaptor_Curve(edge)
    t = np.linspace(*e.t_range, 301)
    ref = np.array([[p.X(), p.Y(), p.Z()] for p in (ad.Value(float(x)) for x in t)])
    assert np.linalg.norm(e.evaluate_occ(t) - ref, axis=1).max() <= e.approx_error + 1e-9 * 10


def test_periodic_bspline_edge_across_period_start():
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.GeomAPI import GeomAPI_Interpolate
    from OCP.gp import gp_Pnt
    from OCP.TColgp import TColgp_HArray1OfPnt

    angles = np.linspace(0, 2 * np.pi, 7)[:-1]
    pts = TColgp_HArray1OfPnt(1, len(angles))
    for i, a in enumerate(angles):
        pts.SetValue(i + 1, gp_Pnt(2 * np.cos(a), np.sin(a), 0.3 * np.sin(2 * a)))
    interp = GeomAPI_Interpolate(pts, True, 1e-9)
    interp.Perform()
    assert interp.IsDone()
    curve = interp.Curve()
    lo, hi = curve.FirstParameter(), curve.LastParameter()
    builder = BRepBuilderAPI_MakeEdge(curve, hi - 0.3 * (hi - lo), hi + 0.2 * (hi - lo))
    assert builder.IsDone()
    (e,) = shape_edges(builder.Edge())
    assert e.kind == "BSpline" and e.approx_error == 0.0
    assert (e.curve.t0, e.curve.t1) == pytest.approx(e.t_range)
    ad = BRepAdaptor_Curve(builder.Edge())
    t = np.linspace(*e.t_range, 101)
    ref = np.array([[p.X(), p.Y(), p.Z()] for p in (ad.Value(float(x)) for x in t)])
    assert np.abs(e.evaluate_occ(t) - ref).max() <= 1e-9
