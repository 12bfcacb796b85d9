"""Triangulating a B-rep shape into one indexed mesh, watertight along its edges.

:func:`mesh_shape` runs BRepMesh on the shape, then merges the faces' triangulations: nodes
shared along B-rep edges (and at B-rep vertices) become one mesh vertex, using each edge's
polygon on each face's triangulation. Faces BRepMesh leaves without a triangulation are
meshed again alone, coarser, or left out when tiny. Each edge's mesh vertex indices are
kept (``ShapeMesh.edge_vertices``, keyed like ``converters.step.edges.shape_edges``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from converters.occ import quiet
from nerve_cad import constants

from .curves import _adaptor_points, _xyz
from .topology import _edge_groups

__all__ = ["ShapeMesh", "mesh_shape"]


def mesh_shape(
    shape,
    *,
    linear_deflection: float,
    angular_deflection: float = 0.5,
    retry_factors: tuple[float, ...] = constants.STEP_MESH_RETRY_FACTORS,
    skip_area_rel: float = constants.STEP_MESH_SKIP_AREA_REL,
) -> ShapeMesh:
    """Triangulate a shape (BRepMesh) and merge its faces into one indexed mesh.

    Nodes shared along B-rep edges (and at B-rep vertices) become one mesh vertex, using
    each edge's polygon on each face's triangulation, so the mesh is watertight along edges
    wherever the B-rep is (seams and degenerate edges included). Edges with no face (wires)
    contribute their 3D polygon's vertices to ``vertices`` and ``edge_vertices``.

    Any earlier triangulation of the shape is removed first, so meshing the same shape again
    (with any deflection) gives the same result as meshing it once. A face BRepMesh leaves
    without a triangulation (seen on ABC 00013700: two boundary B-splines that run together
    into a cusp, whose polygons then cross) is meshed again alone with coarser deflections
    (``retry_factors``) and recorded in ``retried_faces``; a face that still fails is left
    out (``skipped_faces``) when the faces left out make less than ``skip_area_rel`` of the
    shape's area.

    Args:
        shape: ``TopoDS_Shape``; its triangulation is (re)computed in place.
        linear_deflection: largest chord distance from the surface (model units, > 0).
        angular_deflection: largest angle between neighbouring facets (radians, > 0).
        retry_factors: linear deflection multipliers tried, in order, on a face left without
            a triangulation (empty: no retry).
        skip_area_rel: faces still without a triangulation are left out while their total
            area is below this fraction of the shape's area.

    Returns:
        ShapeMesh.

    Raises:
        ValueError: bad deflections, OCC could not mesh the shape, or faces that make
            ``skip_area_rel`` or more of the area have no triangulation.
    """
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    if not (linear_deflection > 0 and angular_deflection > 0):
        raise ValueError(
            f"deflections must be > 0, got {linear_deflection}, {angular_deflection}"
        )
    BRepTools.Clean_s(shape)
    _run_mesher(shape, linear_deflection, angular_deflection)

    vmap, emap, fmap = (TopTools_IndexedMapOfShape() for _ in range(3))
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_VERTEX, vmap)
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_EDGE, emap)
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_FACE, fmap)
    retried, failed = _retry_faces(fmap, linear_deflection, angular_deflection, retry_factors,
                                   skip_area_rel)

    ids = _MeshIds(vmap, emap, linear_deflection, angular_deflection)
    blocks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    # faces meshed with the shape first (their edge polygons agree), then the retried ones
    order = [fi for fi in range(1, fmap.Size() + 1) if fi not in retried and fi not in failed]
    for fi in [*order, *sorted(retried)]:
        face = TopoDS.Face_s(fmap.FindKey(fi))
        copy = retried[fi][0] if fi in retried else None
        tris = ids.face_triangles(face, fi, copy)
        blocks[fi] = (tris, np.full(len(tris), fi - 1, dtype=np.int64))

    edge_vertices: dict[int, np.ndarray] = {}
    for index, (pieces, _faces) in enumerate(_edge_groups(shape)):
        chains = [ids.edge_ids_3d(ei, edge) for ei, edge in pieces]
        for c0, c1 in zip(chains[:-1], chains[1:], strict=True):
            if c0[-1] != c1[0]:
                raise ValueError(f"the pieces of edge {index} do not meet in the mesh")
        edge_vertices[index] = np.concatenate([chains[0], *(c[1:] for c in chains[1:])])

    vertices = np.array(ids.points, dtype=np.float64).reshape(-1, 3)
    kept = [blocks[fi] for fi in sorted(blocks)]
    faces = (np.concatenate([b[0] for b in kept]) if kept
             else np.zeros((0, 3), dtype=np.int64))
    face_ids = (np.concatenate([b[1] for b in kept]) if kept
                else np.zeros(0, dtype=np.int64))
    return ShapeMesh(
        vertices, faces, face_ids, edge_vertices,
        tuple((fi - 1, retried[fi][1]) for fi in sorted(retried)),
        tuple(fi - 1 for fi in failed),
    )


def _retry_faces(fmap, linear: float, angular: float, retry_factors, skip_area_rel: float):
    """Mesh each face the shape's mesh left without a triangulation alone, coarser; returns
    ({face index: (meshed copy, deflection)}, [face indices still failing]).

    Raises:
        ValueError: the failing faces make ``skip_area_rel`` or more of the area.
    """
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS

    retried: dict[int, tuple[Any, float]] = {}
    failed: list[int] = []
    for fi in range(1, fmap.Size() + 1):
        face = TopoDS.Face_s(fmap.FindKey(fi))
        if _triangulation(face)[0] is not None:
            continue
        got = _mesh_face_alone(face, linear, angular, retry_factors)
        if got is None or not got[0].Location().IsEqual(face.Location()):
            failed.append(fi)
            continue
        copy, deflection = got
        # the face keeps the triangulation (nodes in the face's own frame, as the copy's)
        BRep_Builder().UpdateFace(face, _triangulation(copy)[0])
        retried[fi] = (copy, deflection)
    if failed:
        areas = [_face_area(TopoDS.Face_s(fmap.FindKey(i))) for i in range(1, fmap.Size() + 1)]
        total = float(sum(areas))
        lost = float(sum(areas[fi - 1] for fi in failed))
        if not (total > 0 and lost < skip_area_rel * total):
            share = f"{100.0 * lost / total:.3g}% of the area" if total > 0 else "zero area"
            raise ValueError(
                f"OpenCascade left face(s) {[fi - 1 for fi in failed]} without a "
                f"triangulation ({share}), even meshed alone with up to "
                f"{max(retry_factors, default=1.0):g} times the deflection"
            )
    return retried, failed


def _face_edges(face):
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    ex = TopExp_Explorer(face, TopAbs_ShapeEnum.TopAbs_EDGE)
    while ex.More():
        yield TopoDS.Edge_s(ex.Current())
        ex.Next()


class _MeshIds:
    """The merged mesh's vertices as they are numbered: one per B-rep vertex, and each
    B-rep edge's polygon numbered once (by the first face, or its 3D polygon)."""

    def __init__(self, vmap, emap, linear: float, angular: float):
        self.vmap, self.emap = vmap, emap
        self.linear, self.angular = linear, angular
        self.points: list[np.ndarray] = []
        self.vertex_ids: dict[int, int] = {}
        self.edge_ids: dict[int, np.ndarray] = {}

    def new_point(self, p: np.ndarray) -> int:
        self.points.append(p)
        return len(self.points) - 1

    def vertex_id(self, v) -> int:
        from OCP.BRep import BRep_Tool

        i = self.vmap.FindIndex(v)
        if i not in self.vertex_ids:
            self.vertex_ids[i] = self.new_point(_xyz(BRep_Tool.Pnt_s(v)))
        return self.vertex_ids[i]

    def edge_chain(self, edge, coords: np.ndarray) -> np.ndarray:
        """Ids for an edge's polygon points (K, 3), ordered by edge parameter."""
        from OCP.BRep import BRep_Tool
        from OCP.TopExp import TopExp

        v0 = self.vertex_id(TopExp.FirstVertex_s(edge))
        v1 = self.vertex_id(TopExp.LastVertex_s(edge))
        if BRep_Tool.Degenerated_s(edge):
            return np.full(len(coords), v0, dtype=np.int64)
        inner = [self.new_point(c) for c in coords[1:-1]]
        return np.array([v0, *inner, v1], dtype=np.int64)

    def face_triangles(self, face, fi: int, copy=None) -> np.ndarray:
        """(T, 3) merged-mesh triangles of face ``fi`` (its degenerate ones dropped).
        ``copy``: the face's copy meshed alone, whose edges hold the polygons."""
        from OCP.BRep import BRep_Tool
        from OCP.TopAbs import TopAbs_Orientation

        tri, loc = _triangulation(face)
        nodes = _nodes(tri, loc)
        local = np.full(len(nodes), -1, dtype=np.int64)
        # polygons of a retried face belong to the copy's edges (same order as its own)
        pairs = (zip(_face_edges(face), _face_edges(copy), strict=True) if copy is not None
                 else ((edge, edge) for edge in _face_edges(face)))
        for edge, poly_edge in pairs:
            poly = BRep_Tool.PolygonOnTriangulation_s(poly_edge, tri, loc)
            if poly is None:
                continue
            idx = _int_array(poly.Nodes()) - 1
            ei = self.emap.FindIndex(edge)
            if ei not in self.edge_ids:
                self.edge_ids[ei] = self.edge_chain(edge, nodes[idx])
            gids = self.edge_ids[ei]
            if len(gids) == len(idx):
                local[idx] = gids
            elif copy is not None:  # another face's discretisation: share the B-rep vertices
                local[idx[0]], local[idx[-1]] = gids[0], gids[-1]
            else:
                raise ValueError(
                    f"edge {ei - 1} has {len(gids)} mesh nodes on one face and {len(idx)} "
                    f"on face {fi - 1}; try another deflection"
                )
        free = local < 0
        local[free] = np.arange(len(self.points), len(self.points) + int(free.sum()))
        self.points.extend(nodes[free])
        tris = np.array([tri.Triangle(i).Get() for i in range(1, tri.NbTriangles() + 1)],
                        dtype=np.int64).reshape(-1, 3) - 1
        if face.Orientation() == TopAbs_Orientation.TopAbs_REVERSED:
            tris = tris[:, [0, 2, 1]]
        tris = local[tris]
        keep = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
        return tris[keep]

    def edge_ids_3d(self, ei: int, edge) -> np.ndarray:
        """The ids of edge ``ei``: its face polygon's, else its 3D polygon's (a wire), else
        a fresh polygon (an edge of skipped faces only)."""
        from OCP.BRep import BRep_Tool
        from OCP.TopLoc import TopLoc_Location

        if ei not in self.edge_ids:
            loc = TopLoc_Location()
            poly = BRep_Tool.Polygon3D_s(edge, loc)
            if poly is not None:
                trsf = loc.Transformation()
                arr = poly.Nodes()
                coords = np.array([_xyz(arr.Value(i).Transformed(trsf))
                                   for i in range(arr.Lower(), arr.Upper() + 1)])
            else:
                coords = _edge_polygon(edge, self.linear, self.angular)
            self.edge_ids[ei] = self.edge_chain(edge, coords)
        return self.edge_ids[ei]


class ShapeMesh(NamedTuple):
    """One indexed triangle mesh of a B-rep shape, shared along edges.

    Attributes:
        vertices: (V, 3) float64 positions.
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside the face
            (B-rep face orientation respected).
        face_ids: (F,) int64, the B-rep face of each triangle (0-based, TopExp face map order).
        edge_vertices: {StepEdge.index: (K,) int64 vertex indices along that edge, in order of
            increasing edge parameter}; keys are the indices of :func:`shape_edges`.
        retried_faces: ((face, linear deflection), ...) faces the whole-shape mesh left without
            a triangulation and that were meshed alone with that coarser deflection. Such a
            face shares only the B-rep vertices with its neighbours (and the edges no other
            face has); along its other edges the mesh has a crack narrower than the deflection.
        skipped_faces: faces left out: no triangulation even when meshed alone, and together
            under ``constants.STEP_MESH_SKIP_AREA_REL`` of the shape's area.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_ids: np.ndarray
    edge_vertices: dict[int, np.ndarray]
    retried_faces: tuple[tuple[int, float], ...] = ()
    skipped_faces: tuple[int, ...] = ()


def _nodes(tri, loc) -> np.ndarray:
    trsf = loc.Transformation()
    return np.array([_xyz(tri.Node(i).Transformed(trsf)) for i in range(1, tri.NbNodes() + 1)],
                    dtype=np.float64).reshape(-1, 3)


def _int_array(arr) -> np.ndarray:
    return np.array([arr.Value(i) for i in range(arr.Lower(), arr.Upper() + 1)], dtype=np.int64)


def _run_mesher(shape, linear: float, angular: float) -> None:
    """BRepMesh on ``shape`` (sequential, absolute deflection)."""
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.IMeshTools import IMeshTools_Parameters

    params = IMeshTools_Parameters()
    params.Deflection = float(linear)
    params.Angle = float(angular)
    params.Relative = False
    params.InParallel = False
    with quiet():
        mesher = BRepMesh_IncrementalMesh(shape, params)
    if not mesher.IsDone():
        raise ValueError("OpenCascade could not mesh the shape (BRepMesh_IncrementalMesh)")


def _triangulation(face):
    """(Poly_Triangulation, TopLoc_Location) of a face, or (None, loc) without triangles."""
    from OCP.BRep import BRep_Tool
    from OCP.TopLoc import TopLoc_Location

    loc = TopLoc_Location()
    tri = BRep_Tool.Triangulation_s(face, loc)
    if tri is None or tri.NbTriangles() == 0 or tri.NbNodes() == 0:
        return None, loc
    return tri, loc


def _mesh_face_alone(face, linear: float, angular: float, factors):
    """Mesh a copy of ``face`` with coarser deflections; (copy, deflection) or None.

    The copy has its own edges, so the shape's edge discretisations are left as they are.
    The first of ``factors`` (times ``linear``) that gives a triangulation wins.
    """
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Copy
    from OCP.TopoDS import TopoDS

    for factor in factors:
        copier = BRepBuilderAPI_Copy(face, True, False)
        if not copier.IsDone():
            return None
        copy = TopoDS.Face_s(copier.Shape())
        deflection = float(linear) * float(factor)
        try:
            _run_mesher(copy, deflection, angular)
        except ValueError:
            continue
        if _triangulation(copy)[0] is not None:
            return copy, deflection
    return None


def _edge_polygon(edge, linear: float, angular: float) -> np.ndarray:
    """Points (K, 3), K >= 2, along an edge within the deflections, ends included."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GCPnts import GCPnts_TangentialDeflection

    ad = BRepAdaptor_Curve(edge)
    first, last = ad.FirstParameter(), ad.LastParameter()
    sampler = GCPnts_TangentialDeflection(ad, first, last, float(angular), float(linear), 2)
    t = sorted({first, last, *(sampler.Parameter(i) for i in range(1, sampler.NbPoints() + 1))})
    return _adaptor_points(ad, np.array(t))


def _face_area(face) -> float:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, props)
    return abs(float(props.Mass()))
