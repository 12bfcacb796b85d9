"""The ABC writer's OBJ mesh with the parameters the features YAML records.

:func:`mesh_for_abc` meshes a shape (:func:`converters.step.mesh.mesh_shape`) and adds each
edge's vertex parameters (from the edge's polygon on a face triangulation, else by
projection) and each B-rep face's vertices with their (u, v): :class:`AbcMesh`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from converters.step.mesh import mesh_shape
from nerve_cad.constants import ABC_MESH_ANGULAR_DEFLECTION, ABC_MESH_DEFLECTION_FRACTION

__all__ = ["AbcMesh", "mesh_for_abc"]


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
