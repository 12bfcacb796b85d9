"""CurveSet -> OCC edges with shared vertices -> an edge-only STEP file that FreeCAD imports.

- :func:`curveset_to_edges` turns each curve value of a :class:`nerve_cad.values.grid.CurveSet`
  into one checked ``TopoDS_Edge``: ``Geom_BSplineCurve`` (knots + multiplicities from the
  full knot vector, weights when rational, OCC's periodic form when the value is periodic and
  the periodic form reproduces it), ``Geom_Circle`` (full circles and arcs), ``Geom_Ellipse``,
  and ``Geom_Line`` segments. Curves meeting at a point share one ``TopoDS_Vertex``: vertices
  are made once per distinct end point (the CurveSet's junctions plus every end point, merged
  within a tolerance); a closed curve is a closed edge with the same vertex at both ends.
  Those vertices, the closedness and the samples that check each OCC curve are numpy work
  on the values, the edge plan (``converters.step.plan``), which a caller may make first.
- :func:`shape_bounds`: the tight bounding box of an OCC shape (for the roundtrip frame).
- :func:`write_step` writes those edges, in the CurveSet's own coordinates and units (no
  rescaling), to a STEP file: temp file in the same folder, then renamed (``nerve_cad.io``).

File layout, and why: FreeCAD 0.20's ``Import.insert`` (ImportOCAF2; also hit by opening the
file with ``freecadcmd FILE``) crashes with SIGSEGV on STEP files whose edges come as several
products (tried on FreeCAD 0.20 with OCC 7.9 files, December 2026). That is what
``STEPControl_Writer`` makes of a compound of free edges (it writes the compound as an
assembly, one wireframe product per edge, in both ``STEPControl_AsIs`` and
``STEPControl_GeometricCurveSet`` modes, with ``write.step.assembly`` at its default 0), and
of a compound of wires, and of an XCAF document with one label per edge or per wire. What
imports is one product holding all curves: an XCAF document with a single free shape
label, the compound of all edges, written by ``STEPCAFControl_Writer``. That file has one
``SHAPE_REPRESENTATION`` with one ``GEOMETRIC_CURVE_SET`` per edge; FreeCAD reads it
through both ``Import.insert`` and ``Part.read`` with every edge present and its type kept
(checked in ``tests/test_freecad.py``, which also keeps a regression test of the crashing
layout). ``Part.read`` reads every layout tried. A single edge or a single wire as the only
root also imports, but cannot hold a general curve network.

Shared vertices in the file: OpenCascade writes edges without faces as a wireframe
(``GEOMETRICALLY_BOUNDED_WIREFRAME_SHAPE_REPRESENTATION`` of trimmed curves), which has no
``VERTEX_POINT`` topology, whatever the grouping (edges, wires, non-manifold wires). The
edges made here do share ``TopoDS_Vertex`` objects, and curves meeting at a vertex are
trimmed at the very same point, so a reader finds coincident end points (equal to the
written precision), but it makes one vertex per edge end: merge by position after reading.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from converters.occ import check_done, quiet
from converters.step.plan import EdgePlan, check_parameters, plan_edges
from nerve_cad.errors import NerveInputError
from nerve_cad.io import atomic_path
from nerve_cad.values.curves import BSpline, Circle, Ellipse, Line, curve_type_name

__all__ = [
    "curveset_to_edges",
    "edges_compound",
    "write_step",
    "shape_bounds",
    "preload",
    "STEP_UNITS",
]

#: Length units accepted by :func:`write_step` (OpenCascade's ``write.step.unit`` names).
STEP_UNITS = ("MM", "CM", "M", "KM", "INCH", "FT", "MI", "MIL", "UM", "UIN", "NM")

# The smallest vertex tolerance OCC uses (Precision::Confusion()).
_CONFUSION = 1e-7


def _pnt(p):
    from OCP.gp import gp_Pnt

    return gp_Pnt(float(p[0]), float(p[1]), float(p[2]))


def _ax2(center, normal, x_axis):
    from OCP.gp import gp_Ax2, gp_Dir

    return gp_Ax2(_pnt(center), gp_Dir(*map(float, normal)), gp_Dir(*map(float, x_axis)))


def _array1_real(values):
    from OCP.TColStd import TColStd_Array1OfReal

    arr = TColStd_Array1OfReal(1, len(values))
    for i, v in enumerate(values, start=1):
        arr.SetValue(i, float(v))
    return arr


def _array1_int(values):
    from OCP.TColStd import TColStd_Array1OfInteger

    arr = TColStd_Array1OfInteger(1, len(values))
    for i, v in enumerate(values, start=1):
        arr.SetValue(i, int(v))
    return arr


def _array1_pnt(points):
    from OCP.TColgp import TColgp_Array1OfPnt

    arr = TColgp_Array1OfPnt(1, len(points))
    for i, p in enumerate(points, start=1):
        arr.SetValue(i, _pnt(p))
    return arr


def _occ_bspline(curve: BSpline, *, periodic: bool):
    """Geom_BSplineCurve of a BSpline value; OCC's periodic form when ``periodic``."""
    from OCP.Geom import Geom_BSplineCurve

    p = curve.degree
    n = curve.control_points.shape[0]
    poles, weights, knots = curve.control_points, curve.weights, curve.knots
    if periodic:
        # One period of the unwrapped vector: knots in [t0, t1], the first n - p poles.
        knots = knots[p : n + 1]
        poles = poles[: n - p]
        weights = None if weights is None else weights[: n - p]
    uk, mult = np.unique(knots, return_counts=True)
    if periodic and mult[0] != mult[-1]:
        raise ValueError("periodic knot vector whose end multiplicities differ")
    args = [_array1_pnt(poles)]
    if weights is not None:
        args.append(_array1_real(weights))
    args += [_array1_real(uk), _array1_int(mult), p, bool(periodic)]
    return Geom_BSplineCurve(*args)


def _sample_distance(geom, t: np.ndarray, reference: np.ndarray) -> float:
    occ = np.array([[v.X(), v.Y(), v.Z()] for v in (geom.Value(float(x)) for x in t)])
    return float(np.max(np.linalg.norm(occ - reference, axis=1)))


def _geom_of(curve, scale: float, samples: np.ndarray):
    """(Geom_Curve, first parameter, last parameter) reproducing a curve value (a B-spline
    checked against ``samples``, the value at ``check_parameters``)."""
    from OCP.Geom import Geom_Circle, Geom_Ellipse, Geom_Line
    from OCP.gp import gp_Circ, gp_Dir, gp_Elips

    if isinstance(curve, Line):
        d = curve.end_point - curve.start_point
        length = float(np.linalg.norm(d))
        if length <= _CONFUSION:
            raise ValueError(f"zero-length line at {curve.start_point.tolist()}")
        return Geom_Line(_pnt(curve.start_point), gp_Dir(*(d / length))), 0.0, length
    if isinstance(curve, Circle):
        geom = Geom_Circle(gp_Circ(_ax2(curve.center, curve.normal, curve.x_axis), curve.radius))
        return geom, curve.t0, curve.t1
    if isinstance(curve, Ellipse):
        a, b = curve.major_radius, curve.minor_radius
        x_axis, shift = curve.x_axis, 0.0
        if b > a:  # OCC wants major >= minor: turn the axes a quarter, shift the parameter
            a, b, x_axis, shift = b, a, curve.y_axis, -np.pi / 2
        geom = Geom_Ellipse(gp_Elips(_ax2(curve.center, curve.normal, x_axis), a, b))
        return geom, curve.t0 + shift, curve.t1 + shift
    if isinstance(curve, BSpline):
        tol = max(_CONFUSION, 1e-9 * scale)
        t = check_parameters(curve)
        if curve.periodic:
            try:
                geom = _occ_bspline(curve, periodic=True)
                if _sample_distance(geom, t, samples) <= tol:
                    return geom, curve.t0, curve.t1
            except Exception:  # noqa: BLE001 - fall back to the unwrapped, non-periodic form
                pass
        geom = _occ_bspline(curve, periodic=False)
        err = _sample_distance(geom, t, samples)
        if err > tol:
            raise ValueError(f"OCC B-spline differs from the value by {err:.3g}")
        return geom, curve.t0, curve.t1
    raise TypeError(f"not a curve value: {type(curve).__name__}")


def curveset_to_edges(curveset, *, merge_tolerance: float | None = None,
                      plan: EdgePlan | None = None) -> list:
    """One checked OCC edge per curve, sharing vertices where curves meet.

    Args:
        curveset: a :class:`nerve_cad.values.grid.CurveSet` (any coordinates; kept as they are).
        merge_tolerance: end points (and junctions) closer than this become one vertex;
            default ``STEP_VERTEX_MERGE_REL`` times the curves' bounding-box diagonal.
        plan: ``plan_edges(curveset, merge_tolerance=...)`` if made already (in another
            process: then nothing here evaluates a curve value); default made here.

    Returns:
        list of ``OCP.TopoDS.TopoDS_Edge``, in the order of ``curveset.curves``. A closed
        curve (full circle or ellipse, closed B-spline) has one vertex at both ends.

    Raises:
        ValueError: a curve cannot be made into a valid edge; the message names the
            curve's index and type.
    """
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeVertex
    from OCP.BRepCheck import BRepCheck_Analyzer

    curves = curveset.curves
    if not curves:
        return []
    if plan is None:
        plan = plan_edges(curveset, merge_tolerance=merge_tolerance)
    points, ids = plan.vertices, plan.ends
    vertices = []
    for p in points:
        mv = BRepBuilderAPI_MakeVertex(_pnt(p))
        check_done(mv, f"make a vertex at {p.tolist()}")
        vertices.append(mv.Vertex())
    # A vertex's tolerance must cover every curve end attached to it.
    geoms = []
    need = np.full(len(points), _CONFUSION)
    for i, c in enumerate(curves):
        try:
            geom, t0, t1 = _geom_of(c, plan.scale, plan.samples[i])
        except (ValueError, TypeError, RuntimeError) as err:
            raise ValueError(f"curve {i} ({curve_type_name(c)}): cannot make its OCC curve: "
                             f"{err}") from err
        for t, v in ((t0, ids[i, 0]), (t1, ids[i, 1])):
            q = geom.Value(float(t))
            d = np.linalg.norm(np.array([q.X(), q.Y(), q.Z()]) - points[v])
            need[v] = max(need[v], 1.01 * d)
        geoms.append((geom, t0, t1))
    builder = BRep_Builder()
    for v, tol in zip(vertices, need, strict=True):
        if tol > _CONFUSION:
            builder.UpdateVertex(v, float(tol))
    edges = []
    for i, (c, (geom, t0, t1)) in enumerate(zip(curves, geoms, strict=True)):
        what = f"curve {i} ({curve_type_name(c)})"
        mk = BRepBuilderAPI_MakeEdge(geom, vertices[ids[i, 0]], vertices[ids[i, 1]],
                                     float(t0), float(t1))
        if not mk.IsDone():
            raise ValueError(f"{what}: OpenCascade could not make its edge ({mk.Error().name})")
        edge = mk.Edge()
        if not BRepCheck_Analyzer(edge).IsValid():
            raise ValueError(f"{what}: OpenCascade made an invalid edge")
        edges.append(edge)
    return edges


def edges_compound(edges):
    """A ``TopoDS_Compound`` of the given edges (vertices stay shared)."""
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Compound

    builder = BRep_Builder()
    comp = TopoDS_Compound()
    builder.MakeCompound(comp)
    for e in edges:
        builder.Add(comp, e)
    return comp


def preload() -> None:
    """Load OpenCascade now (about 0.8 s: OCP is one large extension module), not at the
    first write; the functions here import the modules they use when called. A write given
    its ``plan`` needs nothing else (a write without one evaluates the curve values, which
    imports scipy.interpolate for a B-spline)."""
    import OCP.STEPCAFControl  # noqa: F401  (loads every OCP module)


def write_step(
    curveset,
    path: str | os.PathLike,
    *,
    units: str = "MM",
    name: str = "nerve-cad curves",
    merge_tolerance: float | None = None,
    plan: EdgePlan | None = None,
) -> Path:
    """Write a CurveSet's curves as an edge-only STEP file (layout: see the module docstring).

    Coordinates are written as they are in ``curveset`` (no rescaling); ``units`` is the
    length unit they are in, declared in the file.

    Args:
        curveset: :class:`nerve_cad.values.grid.CurveSet` in the model's own coordinates.
        path: output file; replaced atomically (temp file in the same folder, then rename).
        units: one of :data:`STEP_UNITS`.
        name: the product name written in the file.
        merge_tolerance, plan: see :func:`curveset_to_edges`.

    Returns:
        The output path.

    Raises:
        NerveInputError: the output folder is missing or not writable, or the write fails.
        ValueError: unknown ``units``, an empty CurveSet, a curve that cannot be an edge,
            or OpenCascade cannot transfer the shape.
    """
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_StepModelType
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    units = units.upper()
    if units not in STEP_UNITS:
        raise ValueError(f"unknown STEP length unit {units!r}; use one of {', '.join(STEP_UNITS)}")
    if len(curveset.curves) == 0:
        raise ValueError("the CurveSet has no curves; nothing to write")
    out = Path(path)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise NerveInputError(out, "output folder does not exist; create it or pick another path")
    if out.is_dir():
        raise NerveInputError(out, "is a directory; give a file name such as edges.step")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise NerveInputError(out, "output folder is not writable; pick another path")

    edges = curveset_to_edges(curveset, merge_tolerance=merge_tolerance, plan=plan)
    shape = edges_compound(edges)

    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    shape_tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    label = shape_tool.AddShape(shape, False)
    TDataStd_Name.Set_s(label, TCollection_ExtendedString(name))

    saved = {k: Interface_Static.CVal_s(k) for k in ("write.step.unit", "xstep.cascade.unit")}
    try:
        with atomic_path(out) as tmp:
            # Same unit for the session and the file: numbers are written unscaled.
            Interface_Static.SetCVal_s("xstep.cascade.unit", units)
            Interface_Static.SetCVal_s("write.step.unit", units)
            writer = STEPCAFControl_Writer()
            writer.SetNameMode(True)
            with quiet():
                ok = writer.Transfer(doc, STEPControl_StepModelType.STEPControl_AsIs)
            if not ok:
                raise ValueError(f"OpenCascade could not transfer {len(edges)} edges to STEP")
            with quiet():
                status = writer.Write(str(tmp))
            if status != IFSelect_ReturnStatus.IFSelect_RetDone:
                raise NerveInputError(
                    out, f"OpenCascade could not write the STEP file ({status.name})"
                )
            if tmp.stat().st_size == 0:
                raise NerveInputError(out, "OpenCascade wrote an empty STEP file")
    except OSError as err:
        raise NerveInputError(out, f"cannot write a file there ({err.strerror or err})") from err
    finally:
        for k, v in saved.items():
            Interface_Static.SetCVal_s(k, v)
    return out


def shape_bounds(shape) -> tuple[np.ndarray, np.ndarray]:
    """Tight axis-aligned bounding box of an OCC shape, from its exact geometry.

    Returns:
        (lo, hi): two (3,) float64 arrays.

    Raises:
        ValueError: the shape is null or has an empty (void) box.
    """
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    if shape is None or shape.IsNull():
        raise ValueError("null shape has no bounding box")
    box = Bnd_Box()
    BRepBndLib.AddOptimal_s(shape, box, False, False)
    if box.IsVoid():
        raise ValueError("the shape has an empty bounding box")
    lo = np.array(box.CornerMin().Coord(), dtype=np.float64)
    hi = np.array(box.CornerMax().Coord(), dtype=np.float64)
    return lo, hi
