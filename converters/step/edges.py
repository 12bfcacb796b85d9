"""STEP files through OpenCascade: reading, unique edges as curve values, sharpness, meshing.

- :func:`read_step` reads a STEP file into one ``TopoDS_Shape`` (every reader status checked).
- :func:`shape_edges` / :func:`step_edges` list the shape's unique edges (an edge shared by two
  faces counts once; degenerate and seam edges are left out; a circle the reader cut in
  pieces at a seam it added is one edge again) as :class:`StepEdge` values holding a
  :mod:`nerve_cad.values.curves` value whose parameterisation matches OCC's, and a sharp flag
  from the dihedral angle between the two faces' normals along the edge.
- ``converters.step.mesh.mesh_shape`` triangulates a shape (its own module).
- :func:`summarize_step` counts edges and sharp edges by type (``nerve-cad inspect --json``).

The sharpness rule is documented in ``docs/sharpness.md``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from converters.occ import quiet
from nerve_cad import constants
from nerve_cad.errors import NerveInputError
from nerve_cad.graph.pwl import component_roots
from nerve_cad.values.curves import BSpline, Circle, Curve, Ellipse, Line

__all__ = [
    "read_step",
    "StepEdge",
    "shape_edges",
    "read_step_edges",
    "step_edges",
    "seam_edges",
    "sharp_curves",
    "summarize_step",
]

_STEP_MAGIC = b"ISO-10303-21"
_STEP_END = b"END-ISO-10303-21"


def read_step(path: str | os.PathLike):
    """Read a STEP file into one OCC shape (a compound when the file holds several roots).

    Args:
        path: a STEP (ISO 10303-21) file.

    Returns:
        ``OCP.TopoDS.TopoDS_Shape``, not null.

    Raises:
        NerveInputError: the file is missing, a directory, empty, not STEP, truncated,
            unreadable by OpenCascade, or holds no shape.
    """
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPControl import STEPControl_Reader

    p = Path(path)
    if not p.exists():
        raise NerveInputError(p, "no such file; check the path")
    if p.is_dir():
        raise NerveInputError(p, "is a directory, not a STEP file; give a .step file")
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            head = fh.read(256)
            fh.seek(max(0, size - 4096))
            tail = fh.read()
    except OSError as err:
        raise NerveInputError(p, f"cannot be read ({err.strerror}); check its permissions") from err
    if size == 0:
        raise NerveInputError(p, "is empty; give a STEP file with a shape in it")
    if _STEP_MAGIC not in head.lstrip()[: len(_STEP_MAGIC) + 16]:
        raise NerveInputError(
            p, "is not a STEP file (no ISO-10303-21 header); give a STEP (.step/.stp) file"
        )
    if _STEP_END not in tail:
        raise NerveInputError(
            p, "STEP file is truncated (no END-ISO-10303-21 line); re-export or re-download it"
        )
    reader = STEPControl_Reader()
    with quiet():
        status = reader.ReadFile(os.fspath(p))
    if status != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise NerveInputError(
            p, f"OpenCascade could not parse this STEP file ({status.name}); "
            "check that it is a complete, valid STEP file"
        )
    n_fail, first_fail = _load_failures(reader)
    if n_fail:
        raise NerveInputError(
            p, f"STEP file is corrupt or truncated: {n_fail} load failures, first: "
            f"{first_fail}; re-export or re-download it"
        )
    with quiet():
        n_roots = reader.NbRootsForTransfer()
        n_transferred = reader.TransferRoots() if n_roots > 0 else 0
    if n_roots == 0 or n_transferred == 0 or reader.NbShapes() == 0:
        raise NerveInputError(
            p, f"STEP file holds no shape ({n_roots} roots, {n_transferred} transferred); "
            "give a STEP file with geometry in it"
        )
    shape = reader.OneShape()
    if shape is None or shape.IsNull():
        raise NerveInputError(p, "STEP file gave a null shape; give a STEP file with geometry")
    return shape


def _load_failures(reader) -> tuple[int, str]:
    """(number of entities that failed to load, first failure message) of a read STEP model."""
    checks = reader.WS().ModelCheckList()
    checks.Start()
    n, first = 0, ""
    while checks.More():
        check = checks.Value()
        if check.HasFailed():
            n += 1
            if not first and check.NbFails() > 0:
                first = str(check.CFail(1, True)).strip()
        checks.Next()
    return n, first


# ---------------------------------------------------------------- edges as curve values

#: ABC names of the OCC curve kinds; everything else is "Other".
_KIND_NAMES = {
    "GeomAbs_Line": "Line",
    "GeomAbs_Circle": "Circle",
    "GeomAbs_Ellipse": "Ellipse",
    "GeomAbs_BSplineCurve": "BSpline",
}


@dataclass(frozen=True, eq=False)
class StepEdge:
    """One unique edge of a B-rep shape.

    Attributes:
        index: position in :func:`shape_edges`' list (0-based, contiguous); the same numbering
            keys ``converters.step.mesh.ShapeMesh.edge_vertices``.
        kind: the OCC curve kind as an ABC name: Line, Circle, Ellipse, BSpline or Other
            (offset, Bezier, hyperbola, parabola... curves, whose ``curve`` is a B-spline).
        curve: the edge as a curve value over exactly the edge's range. Its parameter equals
            OCC's edge parameter, except for a Line, whose parameter is
            ``(t - t_range[0]) / (t_range[1] - t_range[0])`` (see :meth:`curve_parameter`).
        t_range: (first, last) OCC parameter range of the edge.
        sharp: True for a sharp feature edge (see ``docs/sharpness.md``).
        dihedral_deg: largest angle between the two faces' outward normals over the samples
            (degrees, 0 = tangent faces); None with fewer than two faces or no normal defined.
        n_faces: number of distinct faces around the edge (0 for a free edge or wire).
        approx_error: 0.0 where ``curve`` is exact; else the bound reported by OCC's
            approximation (model units).

    A circle or ellipse that OCC's STEP reader split into consecutive pieces (see
    :func:`shape_edges`) is one StepEdge: ``t_range`` then runs over the whole curve (its
    pieces' OCC ranges shifted by multiples of 2 pi) and :attr:`pieces` lists the OCC edges.
    """

    index: int
    kind: str
    curve: Curve
    t_range: tuple[float, float]
    sharp: bool
    dihedral_deg: float | None
    n_faces: int
    approx_error: float = 0.0
    _edge: Any = field(default=None, repr=False, compare=False)
    _pieces: tuple = field(default=(), repr=False, compare=False)

    @property
    def pieces(self) -> tuple:
        """The OCC edges (``TopoDS_Edge``) making this edge, in order of parameter."""
        return self._pieces or ((self._edge,) if self._edge is not None else ())

    def curve_parameter(self, t) -> np.ndarray:
        """Map OCC edge parameters ``t`` (K,) to ``curve`` parameters (K,) float64."""
        t = np.asarray(t, dtype=np.float64)
        if isinstance(self.curve, Line):
            a, b = self.t_range
            return (t - a) / (b - a)
        return t

    def occ_parameter(self, u) -> np.ndarray:
        """Inverse of :meth:`curve_parameter`: curve parameters (K,) to OCC parameters (K,)."""
        u = np.asarray(u, dtype=np.float64)
        if isinstance(self.curve, Line):
            a, b = self.t_range
            return a + u * (b - a)
        return u

    def evaluate_occ(self, t) -> np.ndarray:
        """Points (K, 3) of ``curve`` at OCC edge parameters ``t`` (K,)."""
        return self.curve.evaluate(self.curve_parameter(t))


def _xyz(p) -> np.ndarray:
    return np.array([p.X(), p.Y(), p.Z()], dtype=np.float64)


def _bspline_value(geom_bspline, first: float, last: float) -> BSpline:
    """A nerve_cad BSpline from an OCC Geom_BSplineCurve restricted to [first, last]."""
    from OCP.Geom import Geom_BSplineCurve

    c = geom_bspline.Copy()
    if not isinstance(c, Geom_BSplineCurve):
        raise ValueError(f"expected a B-spline curve, got {type(c).__name__}")
    if c.IsPeriodic():
        c.SetNotPeriodic()
    lo, hi = c.FirstParameter(), c.LastParameter()
    tol = 1e-12 * max(1.0, abs(lo), abs(hi))
    if (first > lo + tol or last < hi - tol) and lo - tol <= first < last <= hi + tol:
        c.Segment(max(first, lo), min(last, hi))
    n = c.NbPoles()
    poles = np.array([_xyz(c.Pole(i)) for i in range(1, n + 1)])
    seq = c.KnotSequence()
    knots = np.array([seq.Value(i) for i in range(seq.Lower(), seq.Upper() + 1)])
    weights = None
    if c.IsRational():
        weights = np.array([c.Weight(i) for i in range(1, n + 1)])
    return BSpline(knots, poles, c.Degree(), weights, periodic=geom_bspline.IsPeriodic())


def _edge_curve(edge) -> tuple[str, Curve, tuple[float, float], float]:
    """(kind, curve value, (first, last), approximation error) of an OCC edge."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GeomAbs import GeomAbs_Shape
    from OCP.GeomConvert import GeomConvert_ApproxCurve

    ad = BRepAdaptor_Curve(edge)
    first, last = ad.FirstParameter(), ad.LastParameter()
    if not (math.isfinite(first) and math.isfinite(last) and last > first):
        raise ValueError(f"edge has an unusable parameter range [{first}, {last}]")
    kind = _KIND_NAMES.get(ad.GetType().name, "Other")
    if kind == "Line":
        return kind, Line(_xyz(ad.Value(first)), _xyz(ad.Value(last))), (first, last), 0.0
    if kind == "Circle":
        g = ad.Circle()
        ax = g.Position()
        curve = Circle(_xyz(ax.Location()), _xyz(ax.Direction()), _xyz(ax.XDirection()),
                       g.Radius(), first, last)
        return kind, curve, (first, last), 0.0
    if kind == "Ellipse":
        g = ad.Ellipse()
        ax = g.Position()
        curve = Ellipse(_xyz(ax.Location()), _xyz(ax.Direction()), _xyz(ax.XDirection()),
                        g.MajorRadius(), g.MinorRadius(), first, last)
        return kind, curve, (first, last), 0.0
    if kind == "BSpline":
        value = _bspline_value(ad.BSpline(), first, last)
        eps = 1e-9 * max(1.0, abs(first), abs(last))
        if abs(value.t0 - first) <= eps and abs(value.t1 - last) <= eps:
            return kind, value, (first, last), 0.0
        # a periodic B-spline edge across the curve's period start: convert it as below
    # Bezier, parabola, hyperbola, offset, other: GeomConvert's B-spline where it keeps
    # OCC's parameter (checked by sampling), else an approximation in OCC's own parameter.
    exact_tol = constants.STEP_EXACT_TOLERANCE_REL * _adaptor_scale(ad, first, last)
    converted = _converted_bspline(edge, first, last)
    if converted is not None and _parameter_error(converted, ad, first, last) <= exact_tol:
        return kind, converted, (first, last), 0.0
    tol = constants.STEP_APPROX_TOLERANCE
    with quiet():
        approx = GeomConvert_ApproxCurve(ad, tol, GeomAbs_Shape.GeomAbs_C2, 200, 9)
    if not approx.HasResult():
        raise ValueError(f"OpenCascade could not approximate a {ad.GetType().name} edge")
    value = _bspline_value(approx.Curve(), first, last)
    err = max(float(approx.MaxError()), _parameter_error(value, ad, first, last))
    return kind, value, (first, last), err


def _adaptor_points(ad, t: np.ndarray) -> np.ndarray:
    return np.array([_xyz(ad.Value(float(x))) for x in t]).reshape(-1, 3)


def _adaptor_scale(ad, first: float, last: float) -> float:
    p = _adaptor_points(ad, np.linspace(first, last, 9))
    return max(1.0, float(np.abs(p).max()))


def _parameter_error(value: BSpline, ad, first: float, last: float) -> float:
    """Largest distance between ``value`` and the OCC curve at the same parameters."""
    t = np.linspace(first, last, constants.STEP_CHECK_SAMPLES)
    return float(np.linalg.norm(value.evaluate(t) - _adaptor_points(ad, t), axis=1).max())


def _converted_bspline(edge, first: float, last: float) -> BSpline | None:
    """GeomConvert's B-spline of the edge's 3D curve trimmed to [first, last], or None."""
    from OCP.BRep import BRep_Tool
    from OCP.Geom import Geom_TrimmedCurve
    from OCP.GeomConvert import GeomConvert
    from OCP.Standard import Standard_Failure

    geom = BRep_Tool.Curve_s(edge, first, last)
    if geom is None:
        return None
    try:
        with quiet():
            bs = GeomConvert.CurveToBSplineCurve_s(Geom_TrimmedCurve(geom, first, last))
        return _bspline_value(bs, first, last)
    except (Standard_Failure, ValueError):
        return None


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


def _edge_uv(edge, face, params: np.ndarray) -> list:
    """The face's (u, v) at ``params`` of ``edge``: from the edge's pcurve on the face, or, in
    files whose edge has none there (some ABC models; OpenCascade's ``BRepAdaptor_Curve2d``
    segfaults on them), by projecting the edge's 3D points onto the face's surface."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve, BRepAdaptor_Curve2d
    from OCP.ShapeAnalysis import ShapeAnalysis_Surface

    if BRep_Tool.CurveOnSurface_s(edge, face, 0.0, 1.0) is not None:
        pc = BRepAdaptor_Curve2d(edge, face)
        return [pc.Value(float(t)) for t in params]
    curve = BRepAdaptor_Curve(edge)
    projector = ShapeAnalysis_Surface(BRep_Tool.Surface_s(face))
    tol = BRep_Tool.Tolerance_s(edge)
    return [projector.ValueOfUV(curve.Value(float(t)), tol) for t in params]


def _face_normals(edge, face, params: np.ndarray) -> np.ndarray:
    """Outward unit normals (K, 3) of ``face`` along ``edge`` at ``params``; NaN where undefined."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.BRepLProp import BRepLProp_SLProps
    from OCP.TopAbs import TopAbs_Orientation

    out = np.full((len(params), 3), np.nan)
    surf = BRepAdaptor_Surface(face)
    flip = face.Orientation() == TopAbs_Orientation.TopAbs_REVERSED
    props = BRepLProp_SLProps(surf, 1, constants.STEP_NORMAL_RESOLUTION)
    for k, uv in enumerate(_edge_uv(edge, face, params)):
        props.SetParameters(uv.X(), uv.Y())
        if props.IsNormalDefined():
            n = _xyz(props.Normal())
            out[k] = -n if flip else n
    return out


def _dihedral_deg(edge, faces: list, first: float, last: float) -> float | None:
    """Largest angle (degrees) between two faces' normals at interior samples of the edge."""
    m = constants.STEP_SHARP_SAMPLES
    params = first + (last - first) * (np.arange(m) + 0.5) / m
    normals = [_face_normals(edge, f, params) for f in faces]
    best = None
    for a in range(len(normals)):
        for b in range(a + 1, len(normals)):
            cos = np.einsum("ij,ij->i", normals[a], normals[b])
            cos = cos[np.isfinite(cos)]
            if cos.size:
                ang = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())
                best = ang if best is None else max(best, ang)
    return best


def shape_edges(shape, *, sharp_angle: float = constants.SHARP_ANGLE_DEGREES) -> list[StepEdge]:
    """The unique curve edges of an OCC shape as :class:`StepEdge` values.

    An edge shared by several faces is listed once; degenerate edges and seam edges are not
    curves and are left out. Consecutive pieces of one circle or ellipse that OCC's STEP
    reader cut where it added a seam (see :func:`_edge_groups`) are one StepEdge, so the list
    has one edge per ``EDGE_CURVE`` of the STEP text; ``StepEdge.pieces`` has the OCC edges.
    The dihedral of a joined edge is the largest over its pieces.

    An edge is sharp when the angle between its two faces' outward normals exceeds
    ``sharp_angle`` (degrees) at any of ``constants.STEP_SHARP_SAMPLES`` interior samples;
    free edges (one face: open shells; no face: wires) are sharp.

    Args:
        shape: ``TopoDS_Shape`` (e.g. from :func:`read_step`).
        sharp_angle: dihedral threshold in degrees.

    Returns:
        list of StepEdge, ``edges[i].index == i``.

    Raises:
        ValueError: an edge's curve cannot be converted (unusable range, failed approximation).
    """
    result = []
    for pieces, faces in _edge_groups(shape):
        edges = [edge for _, edge in pieces]
        kind, curve, (first, last), err = _edge_curve(edges[0])
        if len(edges) > 1:
            curve, (first, last) = _joined_conic(curve, edges)
        dihedral = None
        if len(faces) >= 2:
            angles = [_dihedral_deg(e, faces, *_occ_range(e)) for e in edges]
            angles = [a for a in angles if a is not None]
            dihedral = max(angles) if angles else None
            sharp = dihedral is None or dihedral > sharp_angle
        else:
            sharp = True
        result.append(StepEdge(len(result), kind, curve, (first, last), bool(sharp), dihedral,
                               len(faces), err, edges[0], tuple(edges) if len(edges) > 1 else ()))
    return result


def _occ_range(edge) -> tuple[float, float]:
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    ad = BRepAdaptor_Curve(edge)
    return ad.FirstParameter(), ad.LastParameter()


def _joined_conic(curve: Circle | Ellipse, edges: list) -> tuple[Curve, tuple[float, float]]:
    """The curve value over consecutive pieces ``edges`` (the first one's value ``curve``)."""
    first = curve.t0
    last = first + sum(b - a for a, b in map(_occ_range, edges))
    if isinstance(curve, Circle):
        joined = Circle(curve.center, curve.normal, curve.x_axis, curve.radius, first, last)
    else:
        joined = Ellipse(curve.center, curve.normal, curve.x_axis, curve.major_radius,
                         curve.minor_radius, first, last)
    return joined, (first, last)


def seam_edges(shape) -> list[StepEdge]:
    """The seam edges :func:`shape_edges` leaves out, as StepEdge values (for diagnostics).

    A seam is an edge closed on one of its faces (it bounds the face twice, e.g. a cylinder's
    generator line). Each is returned once, not sharp, with ``dihedral_deg`` None and
    ``n_faces`` the distinct faces around it; ``index`` numbers the seams (0-based).
    """
    out = []
    for _, edge, faces in _edges_with_faces(shape):
        if _is_seam(edge, faces):
            kind, curve, t_range, err = _edge_curve(edge)
            out.append(StepEdge(len(out), kind, curve, t_range, False, None, len(faces), err,
                                edge))
    return out


def read_step_edges(path: str | os.PathLike, **kw) -> tuple[Any, list[StepEdge]]:
    """``(shape, shape_edges(shape, **kw))`` of the STEP file.

    Raises:
        NerveInputError: the file cannot be read (see :func:`read_step`) or an edge of it
            cannot be converted to a curve value.
    """
    shape = read_step(path)
    try:
        return shape, shape_edges(shape, **kw)
    except ValueError as err:
        raise NerveInputError(path, f"{err}; the STEP geometry is not supported") from err


def step_edges(path: str | os.PathLike, **kw) -> list[StepEdge]:
    """``shape_edges(read_step(path), **kw)``; raises as :func:`read_step_edges`."""
    return read_step_edges(path, **kw)[1]


def sharp_curves(path_or_shape, **kw) -> list[Curve]:
    """The curve values of the sharp edges of a STEP file (path) or an OCC shape."""
    if isinstance(path_or_shape, (str, os.PathLike)):
        edges = step_edges(path_or_shape, **kw)
    else:
        edges = shape_edges(path_or_shape, **kw)
    return [e.curve for e in edges if e.sharp]


# ---------------------------------------------------------------- summary


def summarize_step(path: str | os.PathLike) -> dict:
    """Edge counts of a STEP file by kind, for ``nerve-cad inspect --json``.

    Returns:
        ``{"kind": "step", "edges": {KIND: n}, "sharp": {KIND: n}}`` with KIND one of Line,
        Circle, Ellipse, BSpline, Other (only kinds present; ``sharp`` has the same keys,
        possibly with 0).

    Raises:
        NerveInputError: the file cannot be read or converted (see :func:`step_edges`).
    """
    edges = step_edges(path)
    order = ["Line", "Circle", "Ellipse", "BSpline", "Other"]
    kinds = [k for k in order if any(e.kind == k for e in edges)]
    return {
        "kind": "step",
        "edges": {k: sum(e.kind == k for e in edges) for k in kinds},
        "sharp": {k: sum(e.kind == k and e.sharp for e in edges) for k in kinds},
    }
