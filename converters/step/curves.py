"""An OCC edge's curve as a :mod:`nerve_cad.values.curves` value whose parameter is OCC's.

:func:`_edge_curve` converts lines, circles and ellipses exactly and B-splines by their
poles and knots; other kinds (Bezier, parabola, hyperbola, offset) become GeomConvert's
B-spline where it keeps OCC's parameter (checked by sampling), else an approximation in OCC's
own parameter with its error bound.
"""

from __future__ import annotations

import math

import numpy as np

from converters.occ import quiet
from nerve_cad import constants
from nerve_cad.values.curves import BSpline, Circle, Curve, Ellipse, Line

#: ABC names of the OCC curve kinds; everything else is "Other".
_KIND_NAMES = {
    "GeomAbs_Line": "Line",
    "GeomAbs_Circle": "Circle",
    "GeomAbs_Ellipse": "Ellipse",
    "GeomAbs_BSplineCurve": "BSpline",
}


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
