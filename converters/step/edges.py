"""The unique curve edges of a shape as :class:`StepEdge` values, with their sharp flags.

:func:`shape_edges` lists a shape's curve edges (an edge shared by two faces counts once;
degenerate and seam edges are left out; a circle the reader cut in pieces at a seam it added
is one edge again, ``topology``) holding a :mod:`nerve_cad.values.curves` value whose
parameterisation matches OCC's (``curves``), and a sharp flag from the dihedral angle between
the two faces' normals along the edge; :func:`seam_edges` lists the seams it leaves out.

The sharpness rule is documented in ``docs/sharpness.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nerve_cad import constants
from nerve_cad.values.curves import Circle, Curve, Ellipse, Line

from .curves import _edge_curve, _xyz
from .topology import _edge_groups, _edges_with_faces, _is_seam

__all__ = ["StepEdge", "shape_edges", "seam_edges"]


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
