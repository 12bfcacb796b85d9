"""Which B-rep edges of a shape are curves, and which OCC edges make one curve.

:func:`_unique_edges` lists each edge once with its distinct faces, leaving out degenerate
and seam edges (:func:`_is_seam`); :func:`_edge_groups` joins the consecutive pieces of one
circle or ellipse that OCC's STEP reader cut where it added a seam. ``edges.shape_edges``
and ``mesh.mesh_shape`` number the curves in this order. :func:`sew_unsewn` gives faces
that touch along separate copies of their edges shared edges (``read.read_step`` calls it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nerve_cad import constants
from nerve_cad.graph.pwl import component_roots

from .curves import _KIND_NAMES, _xyz


def _edges_with_faces(shape):
    """Yield (TopExp map index, edge, distinct faces) for the shape's non-degenerate edges."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import (
        TopTools_IndexedDataMapOfShapeListOfShape,
        TopTools_IndexedMapOfShape,
    )

    edges = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_EDGE, edges)
    ancestors = TopTools_IndexedDataMapOfShapeListOfShape()
    TopExp.MapShapesAndAncestors_s(
        shape, TopAbs_ShapeEnum.TopAbs_EDGE, TopAbs_ShapeEnum.TopAbs_FACE, ancestors
    )
    for i in range(1, edges.Size() + 1):
        edge = TopoDS.Edge_s(edges.FindKey(i))
        if BRep_Tool.Degenerated_s(edge):
            continue
        faces: list = []
        if ancestors.Contains(edge):
            for f in ancestors.FindFromKey(edge):
                if not any(f.IsSame(g) for g in faces):
                    faces.append(f)
        yield i, edge, [TopoDS.Face_s(f) for f in faces]


def _is_seam(edge, faces) -> bool:
    from OCP.BRep import BRep_Tool

    return any(BRep_Tool.IsClosed_s(edge, f) for f in faces)


def _unique_edges(shape) -> list[tuple[int, Any, list]]:
    """[(TopExp map index, edge, distinct faces)] of the shape's curve edges, in map order.

    Degenerate edges and seam edges (closed on one of their faces) are left out.
    """
    return [(i, e, faces) for i, e, faces in _edges_with_faces(shape) if not _is_seam(e, faces)]


def _one_face_edges(shape) -> int:
    """How many non-degenerate edges of the shape one face uses once (free boundary edges).

    ``MapShapesAndAncestors`` lists a face once per use of the edge, so a seam (used twice by
    its face) and an edge between two faces have two entries: the same edges as those of
    :func:`_unique_edges` with one face, without its per-edge face and seam tests.
    """
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedDataMapOfShapeListOfShape

    ancestors = TopTools_IndexedDataMapOfShapeListOfShape()
    TopExp.MapShapesAndAncestors_s(
        shape, TopAbs_ShapeEnum.TopAbs_EDGE, TopAbs_ShapeEnum.TopAbs_FACE, ancestors
    )
    return sum(1 for i in range(1, ancestors.Size() + 1)
               if ancestors.FindFromIndex(i).Size() == 1
               and not BRep_Tool.Degenerated_s(TopoDS.Edge_s(ancestors.FindKey(i))))


def sew_unsewn(shape):
    """The shape, or its faces sewn where they meet along separate, coincident edges.

    A STEP file may hold faces that touch without sharing their edges (each face with its
    own copy of the boundary). Every such edge has one face, so no dihedral can be measured
    and all of them would count as sharp, tangent joins included. Such a shape is sewn
    (``BRepBuilderAPI_Sewing`` at ``constants.STEP_SEW_TOLERANCE_REL`` of its diagonal), and
    the sewn shape is returned when it has fewer one-face edges; otherwise (no one-face edge,
    or true open boundaries only) the shape itself.
    """
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Sewing

    from .write import shape_bounds

    before = _one_face_edges(shape)
    if before == 0:
        return shape
    try:
        lo, hi = shape_bounds(shape)
    except ValueError:  # no extent: nothing to sew
        return shape
    diagonal = float(np.linalg.norm(hi - lo))
    sewing = BRepBuilderAPI_Sewing(constants.STEP_SEW_TOLERANCE_REL * diagonal)
    sewing.Add(shape)
    sewing.Perform()
    sewn = sewing.SewedShape()
    if sewn is None or sewn.IsNull() or _one_face_edges(sewn) >= before:
        return shape
    return sewn


def _conic_key(edge) -> tuple | None:
    """(kind, geometry (N,) float64, first, last) of a circle / ellipse edge, else None."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    ad = BRepAdaptor_Curve(edge)
    kind = _KIND_NAMES.get(ad.GetType().name)
    if kind == "Circle":
        g = ad.Circle()
        radii = [g.Radius()]
    elif kind == "Ellipse":
        g = ad.Ellipse()
        radii = [g.MajorRadius(), g.MinorRadius()]
    else:
        return None
    ax = g.Position()
    geom = np.concatenate([_xyz(ax.Location()), _xyz(ax.Direction()), _xyz(ax.XDirection()),
                           radii])
    return kind, geom, ad.FirstParameter(), ad.LastParameter()


def _same_angle(a: float, b: float) -> bool:
    d = (a - b) / (2.0 * math.pi)
    return abs(d - round(d)) * 2.0 * math.pi <= constants.STEP_SPLIT_PARAMETER_TOLERANCE


def _edge_groups(shape) -> list[tuple[list[tuple[int, Any]], list]]:
    """The shape's curve edges as [([(TopExp map index, edge), ...], distinct faces)].

    Each group is one curve: mostly a single edge (the order of :func:`_unique_edges`), but
    consecutive pieces of one circle or ellipse that OCC's STEP reader split where it added a
    seam to a periodic face (ShapeFix's missing-seam fix cuts a closed boundary edge at the
    seam line when the edge's vertex is elsewhere) form one group, in order of parameter.
    Two pieces are joined at a vertex that ends exactly those two curve edges and also a
    seam edge, when both pieces lie on the same circle / ellipse, between the same faces,
    one's end parameter meeting the other's start (modulo 2 pi).
    """
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import (
        TopTools_IndexedDataMapOfShapeListOfShape,
        TopTools_IndexedMapOfShape,
    )

    items = _unique_edges(shape)
    vmap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_VERTEX, vmap)
    ends: dict[int, list[int]] = {}
    for k, (_, edge, _faces) in enumerate(items):
        for v in (TopExp.FirstVertex_s(edge), TopExp.LastVertex_s(edge)):
            ends.setdefault(vmap.FindIndex(v), []).append(k)
    candidates = {v: ks for v, ks in ends.items() if len(ks) == 2 and ks[0] != ks[1]}
    if not candidates:
        return [([(i, edge)], faces) for i, edge, faces in items]

    # vertices of seam edges (an edge closed on one of its faces)
    emap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_EDGE, emap)
    ancestors = TopTools_IndexedDataMapOfShapeListOfShape()
    TopExp.MapShapesAndAncestors_s(
        shape, TopAbs_ShapeEnum.TopAbs_EDGE, TopAbs_ShapeEnum.TopAbs_FACE, ancestors
    )
    seam_vertices = set()
    for i in range(1, emap.Size() + 1):
        edge = TopoDS.Edge_s(emap.FindKey(i))
        if BRep_Tool.Degenerated_s(edge) or not ancestors.Contains(edge):
            continue
        if any(BRep_Tool.IsClosed_s(edge, TopoDS.Face_s(f)) for f in ancestors.FindFromKey(edge)):
            seam_vertices.add(vmap.FindIndex(TopExp.FirstVertex_s(edge)))
            seam_vertices.add(vmap.FindIndex(TopExp.LastVertex_s(edge)))

    keys: dict[int, tuple | None] = {}

    def key(k: int):
        if k not in keys:
            keys[k] = _conic_key(items[k][1])
        return keys[k]

    def same_faces(a: list, b: list) -> bool:
        return len(a) == len(b) and all(any(f.IsSame(g) for g in b) for f in a)

    joined = []
    for v, (a, b) in candidates.items():
        if v not in seam_vertices:
            continue
        ka, kb = key(a), key(b)
        if ka is None or kb is None or ka[0] != kb[0]:
            continue
        scale = max(1.0, float(np.abs(ka[1]).max()))
        if np.abs(ka[1] - kb[1]).max() > constants.STEP_EXACT_TOLERANCE_REL * scale:
            continue
        if not same_faces(items[a][2], items[b][2]):
            continue
        if _same_angle(ka[3], kb[2]) or _same_angle(kb[3], ka[2]):
            joined.append((a, b))
    roots = component_roots(len(items), joined)  # each piece's first piece of its curve
    members: dict[int, list[int]] = {}
    for k in range(len(items)):
        members.setdefault(int(roots[k]), []).append(k)
    groups: list[tuple[list[tuple[int, Any]], list]] = []
    for k, ks in members.items():  # in order of each curve's first piece
        chain = _piece_chain([key(j) for j in ks]) if len(ks) > 1 else [0]
        if chain is None:  # not one run of parameter: keep the pieces apart
            groups.extend(([(items[j][0], items[j][1])], items[j][2]) for j in ks)
            continue
        groups.append(([(items[ks[c]][0], items[ks[c]][1]) for c in chain], items[k][2]))
    return groups


def _piece_chain(pieces: list[tuple]) -> list[int] | None:
    """Order of conic pieces (kind, geom, first, last) that runs on in parameter, or None.

    A closed run starts at the piece beginning at parameter 0 (mod 2 pi) if one does.
    """
    n = len(pieces)
    nxt = {}
    for i in range(n):
        follow = [j for j in range(n) if j != i and _same_angle(pieces[i][3], pieces[j][2])]
        if len(follow) > 1:
            return None
        if follow:
            nxt[i] = follow[0]
    starts = [i for i in range(n) if i not in nxt.values()]
    if len(starts) > 1:
        return None
    if not starts:  # closed loop
        zero = [i for i in range(n) if _same_angle(pieces[i][2], 0.0)]
        starts = [zero[0] if zero else min(range(n), key=lambda i: pieces[i][2])]
    order = [starts[0]]
    while order[-1] in nxt and nxt[order[-1]] != order[0] and len(order) <= n:
        order.append(nxt[order[-1]])
    span = sum(p[3] - p[2] for p in pieces)
    if len(order) != n or span > 2.0 * math.pi + constants.STEP_SPLIT_PARAMETER_TOLERANCE:
        return None
    return order
