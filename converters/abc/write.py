"""Write a B-rep part the way the ABC dataset stores a model: STEP, features YAML, triangle OBJ.

:func:`write_abc_model` writes ``DIR/{id:08d}/`` with

- ``{id:08d}_{hash}_step_000.step`` (STEPControl_Writer, transfer and write status checked),
- ``{id:08d}_{hash}_trimesh_000.obj`` (``v x y z`` lines, ``f a b c`` 1-based; the mesh of
  :func:`converters.step.mesh.mesh_shape`, shared along edges),
- ``{id:08d}_{hash}_features_000.yml``: ``curves`` (one per unique edge of
  :func:`converters.step.read.shape_edges`, with its ``sharp`` flag, so the YAML agrees with the
  STEP's sharp edges by construction) and ``surfaces`` (one per B-rep face) in the field names
  of the ABC files (seed 001; e.g. Ellipse ``maj_radius``/``min_radius``), with 0-based
  ``vert_indices`` into the OBJ, ``vert_parameters`` and ``face_indices``.

Every file is written to a temp file in the same folder and moved into place (nerve_cad.io).
"""

from __future__ import annotations

import errno
import hashlib
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from converters.occ import quiet
from converters.step.mesh import mesh_shape
from converters.step.read import shape_edges
from nerve_cad.constants import ABC_MESH_ANGULAR_DEFLECTION, ABC_MESH_DEFLECTION_FRACTION
from nerve_cad.io import atomic_open, atomic_path

__all__ = [
    "AbcModel",
    "AbcMesh",
    "model_hash",
    "model_paths",
    "is_complete",
    "write_abc_model",
    "write_step_file",
    "mesh_for_abc",
    "curve_record",
    "surface_record",
    "SharpAgreement",
    "check_sharp_agreement",
]

_KINDS = ("step", "features", "trimesh")
_EXT = {"step": "step", "features": "yml", "trimesh": "obj"}


@dataclass(frozen=True)
class AbcModel:
    """What :func:`write_abc_model` wrote.

    Attributes:
        model_id: the 8-digit id (int).
        paths: {"step", "features", "trimesh"} -> Path.
        curve_types: Counter of all curve types (Line, Circle, Ellipse, BSpline, Other).
        sharp_types: Counter of the sharp curves' types.
        n_vertices, n_faces: OBJ sizes.
    """

    model_id: int
    paths: dict
    curve_types: Counter
    sharp_types: Counter
    n_vertices: int
    n_faces: int

    @property
    def n_sharp(self) -> int:
        return sum(self.sharp_types.values())


class AbcMesh(NamedTuple):
    """converters.step.mesh.mesh_shape's mesh plus the parameters the features YAML records.

    Attributes:
        vertices: (V, 3) float64.
        faces: (F, 3) int64, 0-based, outward-oriented.
        face_ids: (F,) int64, the B-rep face (TopExp map order, 0-based) of each triangle.
        edge_vertices: {StepEdge.index: (K,) int64 mesh vertex indices along the edge, in order}.
        edge_parameters: {StepEdge.index: (K,) float64 OCC edge parameters of those vertices}.
        face_vertices: [(K,) int64 mesh vertex indices of B-rep face i].
        face_uv: [(K, 2) float64 surface parameters of those vertices].
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_ids: np.ndarray
    edge_vertices: dict
    edge_parameters: dict
    face_vertices: list
    face_uv: list


def model_hash(seed: int, index: int) -> str:
    """24 lowercase hex digits, deterministic in (seed, index) (ABC's Onshape-id slot)."""
    return hashlib.sha1(f"nerve-cad-synth:{seed}:{index}".encode()).hexdigest()[:24]


def model_paths(out_dir: str | os.PathLike, model_id: int, hash24: str) -> dict:
    """{"step", "features", "trimesh"} -> Path of the files of one model under ``out_dir``."""
    folder = Path(out_dir) / f"{model_id:08d}"
    return {k: folder / f"{model_id:08d}_{hash24}_{k}_000.{_EXT[k]}" for k in _KINDS}


def is_complete(out_dir: str | os.PathLike, model_id: int, hash24: str) -> bool:
    """True when all three files of the model exist and are non-empty."""
    return all(
        p.is_file() and p.stat().st_size > 0
        for p in model_paths(out_dir, model_id, hash24).values()
    )


def _atomic_text(path: Path, text: str) -> None:
    with atomic_open(path, newline="\n") as fh:
        fh.write(text)


def write_step_file(shape, path: str | os.PathLike) -> Path:
    """Write an OCC shape to a STEP file atomically.

    Raises:
        ValueError: the transfer did not report success.
        OSError: the write did not (the file could not be written).
    """
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_StepModelType, STEPControl_Writer

    path = Path(path)
    with atomic_path(path) as tmp:
        with quiet():
            writer = STEPControl_Writer()
            Interface_Static.SetCVal_s("write.step.schema", "AP214")
            Interface_Static.SetCVal_s("write.step.unit", "MM")
            status = writer.Transfer(shape, STEPControl_StepModelType.STEPControl_AsIs)
            if status != IFSelect_ReturnStatus.IFSelect_RetDone:
                raise ValueError(f"STEP transfer failed for {path.name} (status {status})")
            status = writer.Write(str(tmp))
        if status != IFSelect_ReturnStatus.IFSelect_RetDone or tmp.stat().st_size == 0:
            # the shape transferred, so the write failed on the file itself (a full disk,
            # a folder gone): an I/O error, not a bad shape
            raise OSError(errno.EIO, f"OpenCascade could not write the STEP file (status "
                          f"{status.name}); is the disk full?", str(path))
    return path


# ----------------------------------------------------------------------------- mesh


def _xyz(p) -> list:
    return [float(p.X()), float(p.Y()), float(p.Z())]


def _dir(d) -> list:
    return [float(d.X()), float(d.Y()), float(d.Z())]


def _edge_parameters_by_index(shape, emap) -> dict:
    """{edge map index: sorted (K,) OCC parameters of its polygon on a face triangulation}."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    out: dict = {}
    fx = TopExp_Explorer(shape, TopAbs_ShapeEnum.TopAbs_FACE)
    while fx.More():
        face = TopoDS.Face_s(fx.Current())
        fx.Next()
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None:
            continue
        ex = TopExp_Explorer(face, TopAbs_ShapeEnum.TopAbs_EDGE)
        while ex.More():
            edge = TopoDS.Edge_s(ex.Current())
            ex.Next()
            ei = emap.FindIndex(edge)
            if ei in out:
                continue
            poly = BRep_Tool.PolygonOnTriangulation_s(edge, tri, loc)
            if poly is None or not poly.HasParameters():
                continue
            out[ei] = np.sort([poly.Parameter(k) for k in range(1, poly.NbNodes() + 1)])
    return out


def _nearest_parameters(step_edge, points: np.ndarray, *, rounds: int = 7) -> np.ndarray:
    """OCC parameters (K,) of the points of ``step_edge`` nearest to ``points`` (K, 3).

    Dense search over the edge's range, then ``rounds`` local refinements (each 10x finer).
    """
    a, b = step_edge.t_range
    t = np.linspace(a, b, 4001)
    d = ((points[:, None, :] - step_edge.evaluate_occ(t)[None, :, :]) ** 2).sum(-1)
    best = t[np.argmin(d, axis=1)]
    step = (b - a) / 4000
    offsets = np.linspace(-1.0, 1.0, 21)
    for _ in range(rounds):
        cand = np.clip(best[:, None] + step * offsets[None, :], a, b)  # (K, 21)
        q = step_edge.evaluate_occ(cand.ravel()).reshape(len(points), len(offsets), 3)
        k = np.argmin(((q - points[:, None, :]) ** 2).sum(-1), axis=1)
        best = cand[np.arange(len(points)), k]
        step /= 10.0
    return best


def _vertex_parameters(step_edge, points: np.ndarray, polygon_par, tol: float) -> np.ndarray:
    """Edge parameters of the edge's mesh vertices: the polygon's when they reproduce the
    vertices within ``tol``, else found by projection."""
    if polygon_par is not None and len(polygon_par) == len(points):
        err = np.linalg.norm(step_edge.evaluate_occ(polygon_par) - points, axis=1).max()
        if err <= tol:
            return np.asarray(polygon_par, dtype=np.float64)
    return _nearest_parameters(step_edge, points)


def mesh_for_abc(shape, edges, *, deflection: float | None = None) -> AbcMesh:
    """Mesh ``shape`` (:func:`converters.step.mesh.mesh_shape`) and add the YAML's parameters.

    Args:
        shape: TopoDS_Shape.
        edges: ``shape_edges(shape)``; ``edge_vertices`` is keyed by their ``index``.
        deflection: linear deflection (model units); default ABC_MESH_DEFLECTION_FRACTION of the
            bounding-box diagonal.

    Returns:
        AbcMesh: mesh_shape's mesh plus each edge's vertex parameters (from the edge's
        polygon on a face triangulation) and each face's vertices with their (u, v).

    Raises:
        ValueError: meshing failed, a face has no triangulation, or a face node is not a
            mesh vertex.
    """
    from OCP.Bnd import Bnd_Box
    from OCP.BRep import BRep_Tool
    from OCP.BRepBndLib import BRepBndLib
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape
    from scipy.spatial import cKDTree

    box = Bnd_Box()
    BRepBndLib.Add_s(shape, box)
    diag = float(np.linalg.norm(np.subtract(box.CornerMax().Coord(), box.CornerMin().Coord())))
    if deflection is None:
        deflection = ABC_MESH_DEFLECTION_FRACTION * diag
    mesh = mesh_shape(
        shape, linear_deflection=deflection, angular_deflection=ABC_MESH_ANGULAR_DEFLECTION
    )
    verts = mesh.vertices
    emap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_EDGE, emap)
    by_index = _edge_parameters_by_index(shape, emap)
    edge_parameters = {}
    for se in edges:
        vi = mesh.edge_vertices.get(se.index)
        if vi is None:
            raise ValueError(f"mesh_shape gave no vertices for edge {se.index} ({se.kind})")
        par = by_index.get(emap.FindIndex(se._edge))
        edge_parameters[se.index] = _vertex_parameters(se, verts[vi], par, 1e-9 * diag)
    tree = cKDTree(verts)
    tol = max(1e-9 * diag, 1e-12)
    fmap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_FACE, fmap)
    face_vertices, face_uv = [], []
    for i in range(1, fmap.Size() + 1):
        face = TopoDS.Face_s(fmap.FindKey(i))
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None and (i - 1) in getattr(mesh, "skipped_faces", ()):
            face_vertices.append(np.zeros(0, dtype=np.int64))  # tiny face mesh_shape left out
            face_uv.append(np.zeros((0, 2)))
            continue
        if tri is None:
            raise ValueError(f"face {i - 1} has no triangulation")
        trsf = loc.Transformation()
        nn = tri.NbNodes()
        nodes = np.array([tri.Node(k).Transformed(trsf).Coord() for k in range(1, nn + 1)])
        uv = (
            np.array([tri.UVNode(k).Coord() for k in range(1, nn + 1)])
            if tri.HasUVNodes()
            else np.full((nn, 2), np.nan)
        )
        dist, ids = tree.query(nodes)
        if dist.max() > tol:
            raise ValueError(
                f"face {i - 1}: a triangulation node is not a mesh vertex (off by {dist.max():.3g})"
            )
        ids, first = np.unique(ids, return_index=True)
        face_vertices.append(ids.astype(np.int64))
        face_uv.append(uv[first])
    return AbcMesh(
        verts,
        mesh.faces,
        mesh.face_ids,
        dict(mesh.edge_vertices),
        edge_parameters,
        face_vertices,
        face_uv,
    )


# ----------------------------------------------------------------------------- records


def _adaptor_curve_fields(ad) -> dict:
    """Type and geometric fields of a curve adaptor (Adaptor3d_Curve), ABC field names."""
    name = ad.GetType().name
    if name == "GeomAbs_Line":
        g = ad.Line()
        return {"type": "Line", "location": _xyz(g.Location()), "direction": _dir(g.Direction())}
    if name == "GeomAbs_Circle":
        g = ad.Circle()
        ax = g.Position()
        return {
            "type": "Circle",
            "location": _xyz(ax.Location()),
            "radius": float(g.Radius()),
            "x_axis": _dir(ax.XDirection()),
            "y_axis": _dir(ax.YDirection()),
            "z_axis": _dir(ax.Direction()),
        }
    if name == "GeomAbs_Ellipse":
        g = ad.Ellipse()
        ax = g.Position()
        return {
            "type": "Ellipse",
            "location": _xyz(ax.Location()),
            "focus1": _xyz(g.Focus1()),
            "focus2": _xyz(g.Focus2()),
            "maj_radius": float(g.MajorRadius()),
            "min_radius": float(g.MinorRadius()),
            "x_radius": float(g.MajorRadius()),
            "y_radius": float(g.MinorRadius()),
            "x_axis": _dir(ax.XDirection()),
            "y_axis": _dir(ax.YDirection()),
            "z_axis": _dir(ax.Direction()),
        }
    if name == "GeomAbs_BSplineCurve":
        g = ad.BSpline()
        if g.IsPeriodic():  # ABC writes the clamped (non-periodic) form, closed: true
            g = g.Copy()
            g.SetNotPeriodic()
        seq = g.KnotSequence()
        n = g.NbPoles()
        return {
            "type": "BSpline",
            "closed": bool(g.IsClosed()),
            "continuity": int(g.Continuity().value) if hasattr(g.Continuity(), "value") else 0,
            "degree": int(g.Degree()),
            "rational": bool(g.IsRational()),
            "knots": [float(seq.Value(i)) for i in range(seq.Lower(), seq.Upper() + 1)],
            "poles": [_xyz(g.Pole(i)) for i in range(1, n + 1)],
            "weights": [float(g.Weight(i)) for i in range(1, n + 1)],
        }
    return {"type": "Other"}


def curve_record(step_edge, vert_indices, vert_parameters) -> dict:
    """One ``curves`` entry for a StepEdge: its fields, sharp flag, vertex indices and params."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    rec = _adaptor_curve_fields(BRepAdaptor_Curve(step_edge._edge))
    if rec["type"] != step_edge.kind:  # converters.step.read's kind is the reference
        rec = {"type": step_edge.kind} if step_edge.kind == "Other" else rec
    rec["sharp"] = bool(step_edge.sharp)
    rec["vert_indices"] = [int(v) for v in vert_indices]
    rec["vert_parameters"] = [float(p) for p in vert_parameters]
    return rec


def surface_record(face, vert_indices, uv, face_indices) -> dict:
    """One ``surfaces`` entry of a B-rep face, ABC field names (seed 001).

    Long on purpose: one branch per OCC surface type, each mapping its fields onto the
    seed's schema for that type, read side by side with the schema's table."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface

    ad = BRepAdaptor_Surface(face, True)
    name = ad.GetType().name
    rec: dict = {}

    def axes(ax):
        return {
            "location": _xyz(ax.Location()),
            "x_axis": _dir(ax.XDirection()),
            "y_axis": _dir(ax.YDirection()),
            "z_axis": _dir(ax.Direction()),
        }

    if name == "GeomAbs_Plane":
        g = ad.Plane()
        rec = {"type": "Plane", **axes(g.Position()), "coefficients": list(g.Coefficients())}
    elif name == "GeomAbs_Cylinder":
        g = ad.Cylinder()
        rec = {
            "type": "Cylinder",
            **axes(g.Position()),
            "radius": float(g.Radius()),
            "coefficients": [float(c) for c in g.Coefficients()],
        }
    elif name == "GeomAbs_Cone":
        g = ad.Cone()
        rec = {
            "type": "Cone",
            **axes(g.Position()),
            "radius": float(g.RefRadius()),
            "angle": float(g.SemiAngle()),
            "apex": _xyz(g.Apex()),
            "coefficients": [float(c) for c in g.Coefficients()],
        }
    elif name == "GeomAbs_Sphere":
        g = ad.Sphere()
        rec = {
            "type": "Sphere",
            **axes(g.Position()),
            "radius": float(g.Radius()),
            "coefficients": [float(c) for c in g.Coefficients()],
        }
    elif name == "GeomAbs_Torus":
        g = ad.Torus()
        rec = {
            "type": "Torus",
            **axes(g.Position()),
            "max_radius": float(g.MajorRadius()),
            "min_radius": float(g.MinorRadius()),
        }
    elif name == "GeomAbs_SurfaceOfRevolution":
        ax = ad.AxeOfRevolution()
        rec = {
            "type": "Revolution",
            "location": _xyz(ax.Location()),
            "z_axis": _dir(ax.Direction()),
            "curve": _adaptor_curve_fields(ad.BasisCurve()),
        }
    elif name == "GeomAbs_SurfaceOfExtrusion":
        rec = {
            "type": "Extrusion",
            "direction": _dir(ad.Direction()),
            "curve": _adaptor_curve_fields(ad.BasisCurve()),
        }
    elif name == "GeomAbs_BSplineSurface":
        g = ad.BSpline()
        nu, nv = g.NbUPoles(), g.NbVPoles()

        def knots(seq):
            return [float(seq.Value(i)) for i in range(seq.Lower(), seq.Upper() + 1)]

        rec = {
            "type": "BSpline",
            "u_closed": bool(g.IsUClosed()),
            "v_closed": bool(g.IsVClosed()),
            "u_degree": int(g.UDegree()),
            "v_degree": int(g.VDegree()),
            "u_rational": bool(g.IsURational()),
            "v_rational": bool(g.IsVRational()),
            "continuity": 0,
            "u_knots": knots(g.UKnotSequence()),
            "v_knots": knots(g.VKnotSequence()),
            "poles": [[_xyz(g.Pole(i, j)) for j in range(1, nv + 1)] for i in range(1, nu + 1)],
            "weights": [
                [float(g.Weight(i, j)) for j in range(1, nv + 1)] for i in range(1, nu + 1)
            ],
        }
    else:
        rec = {"type": "Other"}
    for key in ("coefficients",):
        if key in rec:
            rec[key] = [float(c) for c in rec[key]]
    rec["vert_indices"] = [int(v) for v in vert_indices]
    rec["vert_parameters"] = [[float(a), float(b)] for a, b in np.asarray(uv).reshape(-1, 2)]
    rec["face_indices"] = [int(f) for f in face_indices]
    return rec


def _obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    lines = ["# nerve-cad synth"]
    lines += [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in vertices.tolist()]
    lines += [f"f {a} {b} {c}" for a, b, c in (faces + 1).tolist()]
    return "\n".join(lines) + "\n"


def write_abc_model(
    shape,
    out_dir: str | os.PathLike,
    model_id: int,
    hash24: str,
    *,
    deflection: float | None = None,
) -> AbcModel:
    """Write one model in ABC's layout under ``out_dir/{model_id:08d}/``.

    Args:
        shape: TopoDS_Shape (e.g. ``cadquery.Solid.wrapped``).
        out_dir: corpus folder (created).
        model_id: the 8-digit id.
        hash24: 24 hex digits (see :func:`model_hash`).
        deflection: mesh linear deflection (model units); default relative to the size.

    Returns:
        AbcModel with the paths and counts.

    Raises:
        ValueError: STEP transfer/write, meshing or an edge conversion failed.
    """
    import yaml

    paths = model_paths(out_dir, model_id, hash24)
    paths["step"].parent.mkdir(parents=True, exist_ok=True)
    edges = shape_edges(shape)
    mesh = mesh_for_abc(shape, edges, deflection=deflection)
    curves = []
    for se in edges:
        vi = mesh.edge_vertices.get(se.index, np.zeros(0, dtype=np.int64))
        vp = mesh.edge_parameters.get(se.index, np.zeros(0))
        curves.append(curve_record(se, vi, vp))
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    fmap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_FACE, fmap)
    order = np.argsort(mesh.face_ids, kind="stable")
    bounds = np.searchsorted(mesh.face_ids[order], np.arange(fmap.Size() + 1))
    surfaces = []
    for i in range(fmap.Size()):
        face = TopoDS.Face_s(fmap.FindKey(i + 1))
        surfaces.append(
            surface_record(
                face, mesh.face_vertices[i], mesh.face_uv[i], order[bounds[i] : bounds[i + 1]]
            )
        )
    text = yaml.dump(
        {"curves": curves, "surfaces": surfaces},
        Dumper=yaml.CSafeDumper,
        default_flow_style=None,
        width=100,
    )
    write_step_file(shape, paths["step"])
    _atomic_text(paths["trimesh"], _obj_text(mesh.vertices, mesh.faces))
    _atomic_text(paths["features"], text)
    types = Counter(c["type"] for c in curves)
    sharp = Counter(c["type"] for c in curves if c["sharp"])
    return AbcModel(model_id, paths, types, sharp, len(mesh.vertices), len(mesh.faces))


class SharpAgreement(NamedTuple):
    """Result of :func:`check_sharp_agreement` on one written model.

    Attributes:
        n_curves: curves in the YAML.
        n_step_edges: unique edges of the STEP file read back.
        n_sharp: sharp curves in the YAML.
        unmatched: YAML curves with no STEP edge through their mesh vertices.
        disagree: matched curves whose sharp flag differs from the STEP edge's.
    """

    n_curves: int
    n_step_edges: int
    n_sharp: int
    unmatched: int
    disagree: int

    @property
    def ok(self) -> bool:
        return self.unmatched == 0 and self.disagree == 0 and self.n_curves == self.n_step_edges


def check_sharp_agreement(paths: dict, *, tolerance: float = 2e-3) -> SharpAgreement:
    """Compare a written model's YAML sharp flags with the sharp edges of its STEP file.

    The STEP is read back (:func:`converters.step.read.step_edges`) and each YAML curve is matched
    by geometry, not list order: the STEP edge of the same type whose end points and dense
    samples pass within ``tolerance`` x the mesh's bounding-box diagonal of the curve's OBJ
    vertices.

    Args:
        paths: {"step", "features", "trimesh"} -> Path (e.g. ``AbcModel.paths``).
        tolerance: match distance as a fraction of the model's size.
    """
    import yaml
    from scipy.spatial import cKDTree

    from converters.step.read import step_edges

    with open(paths["features"], encoding="utf-8") as fh:
        curves = yaml.load(fh, Loader=yaml.CSafeLoader).get("curves") or []
    with open(paths["trimesh"], encoding="utf-8") as fh:
        verts = np.array([ln.split()[1:4] for ln in fh if ln.startswith("v ")], dtype=float)
    size = float(np.linalg.norm(verts.max(0) - verts.min(0)))
    tol = tolerance * size
    edges = step_edges(paths["step"])
    samples = []
    for e in edges:
        n = int(min(20000, max(50, e.curve.length() / (0.25 * tol))))
        p = e.curve.evaluate(np.linspace(e.curve.t0, e.curve.t1, n))
        samples.append((cKDTree(p), p[[0, -1]]))
    used: set[int] = set()
    unmatched = disagree = 0
    for c in curves:
        pts = verts[np.asarray(c["vert_indices"], dtype=np.int64)]
        hit = None
        for k, (tree, ends) in enumerate(samples):
            if k in used or edges[k].kind != c["type"]:
                continue
            d_ends = min(
                np.linalg.norm(ends - pts[[0, -1]], axis=1).max(),
                np.linalg.norm(ends - pts[[-1, 0]], axis=1).max(),
            )
            if d_ends <= tol and tree.query(pts)[0].max() <= tol:
                hit = k
                break
        if hit is None:
            unmatched += 1
            continue
        used.add(hit)
        disagree += int(bool(edges[hit].sharp) != bool(c["sharp"]))
    return SharpAgreement(
        len(curves), len(edges), sum(bool(c["sharp"]) for c in curves), unmatched, disagree
    )
