"""The ABC writer's features-YAML records: one ``curves`` / ``surfaces`` entry per edge / face.

:func:`curve_record` (a StepEdge) and :func:`surface_record` (a B-rep face) map OCC's
geometry onto the field names of the ABC files (seed 001; e.g. Ellipse
``maj_radius``/``min_radius``). The reader's typed records are ``converters.abc.records``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["curve_record", "surface_record"]


def _xyz(p) -> list:
    return [float(p.X()), float(p.Y()), float(p.Z())]


def _dir(d) -> list:
    return [float(d.X()), float(d.Y()), float(d.Z())]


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
