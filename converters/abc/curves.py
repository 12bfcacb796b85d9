"""ABC feature curves as :mod:`nerve_cad.values.curves` values.

:func:`feature_curve_to_value` builds the value of a record (B-splines cut to the curve's
range by knot insertion, :func:`_trim_bspline`); :func:`curve_value_parameters` maps the
file's vertex parameters into the value's own parametrisation.
"""

from __future__ import annotations

import numpy as np

from nerve_cad.constants import ABC_FULL_CIRCLE_TOLERANCE, ABC_PARAMETER_RANGE_TOLERANCE
from nerve_cad.errors import NerveInputError
from nerve_cad.values.curves import BSpline, Circle, Curve, Ellipse, Line

from .records import AbcBSplineCurve, AbcCircle, AbcEllipse, AbcLine, FeatureCurve

__all__ = ["feature_curve_to_value", "curve_value_parameters"]

TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------- curves


def _need(c: FeatureCurve, **fields) -> None:
    missing = [k for k, v in fields.items() if v is None]
    if missing:
        raise NerveInputError(
            None,
            f"curve {c.index} ({c.type}) lacks {', '.join(missing)}; cannot build its geometry",
        )


def _plane_normal(c: FeatureCurve, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    n = np.cross(x, y)
    ln = np.linalg.norm(n)
    if ln < 1e-12:
        raise NerveInputError(
            None,
            f"curve {c.index} ({c.type}): x_axis and y_axis are "
            "parallel; cannot build its geometry",
        )
    return n / ln


def _angle_range(c: FeatureCurve) -> tuple[float, float]:
    """[t0, t1] of a circle or ellipse: the file's end parameters; full when closed."""
    if c.t_range is None:
        return 0.0, TWO_PI
    t0, t1 = c.t_range
    if c.closed_loop or abs(abs(t1 - t0) - TWO_PI) <= ABC_FULL_CIRCLE_TOLERANCE:
        return t0, t0 + TWO_PI
    if t1 < t0:
        t1 += TWO_PI
    if not t1 > t0:
        raise NerveInputError(
            None, f"curve {c.index} ({c.type}): empty parameter range [{t0}, {t1}]"
        )
    return t0, t1


def feature_curve_to_value(c: FeatureCurve, *, trim: bool = True) -> Curve | None:
    """A feature curve as a :mod:`nerve_cad.values.curves` value (None for ``Other``).

    * Line: ``Line(l + t0 d, l + t1 d)`` with ``(t0, t1) = t_range`` (the file's end
      parameters), so the segment runs in the file's vertex order.
    * Circle / Ellipse: center, ``normal = x_axis x y_axis`` (so ``y_axis`` of the value
      equals the file's), range ``t_range``; a closed loop or a range of 2 pi is a full
      circle ``[t0, t0 + 2 pi]``; ``t1 < t0`` wraps by 2 pi.
    * BSpline: the file's knots (multiplicities written out), poles, weights when
      rational, ``periodic = closed``. With ``trim`` (default), when ``t_range`` lies
      inside the knots' range by more than ``ABC_PARAMETER_RANGE_TOLERANCE`` of its width
      (00000002 splits one closed spline into two curves over halves of its knots), the
      spline is cut to ``t_range`` by knot insertion (same parametrisation, same points);
      ``trim=False`` keeps the knots' whole range.

    Raises:
        NerveInputError: a needed field is missing or the geometry is degenerate.
    """
    if isinstance(c, AbcLine):
        _need(c, location=c.location, direction=c.direction, vert_parameters=c.t_range)
        t0, t1 = c.t_range
        return Line(c.location + t0 * c.direction, c.location + t1 * c.direction)
    if isinstance(c, AbcCircle):
        _need(c, location=c.location, radius=c.radius, x_axis=c.x_axis, y_axis=c.y_axis)
        t0, t1 = _angle_range(c)
        return _checked(
            c, Circle, c.location, _plane_normal(c, c.x_axis, c.y_axis), c.x_axis, c.radius, t0, t1
        )
    if isinstance(c, AbcEllipse):
        _need(
            c,
            center=c.center,
            x_radius=c.x_radius,
            y_radius=c.y_radius,
            x_axis=c.x_axis,
            y_axis=c.y_axis,
        )
        t0, t1 = _angle_range(c)
        return _checked(
            c,
            Ellipse,
            c.center,
            _plane_normal(c, c.x_axis, c.y_axis),
            c.x_axis,
            c.x_radius,
            c.y_radius,
            t0,
            t1,
        )
    if isinstance(c, AbcBSplineCurve):
        _need(c, poles=c.poles, knots=c.knots, degree=c.degree)
        w = c.weights if c.rational else None
        value = _checked(c, BSpline, c.knots, c.poles, c.degree, w, bool(c.closed))
        if trim and c.t_range is not None:
            lo, hi = max(min(c.t_range), value.t0), min(max(c.t_range), value.t1)
            tol = ABC_PARAMETER_RANGE_TOLERANCE * (value.t1 - value.t0)
            if hi > lo and (lo > value.t0 + tol or hi < value.t1 - tol):
                value = _checked(c, _trim_bspline, value, lo, hi)
        return value
    return None


def _insert_knot(knots: np.ndarray, ctrl: np.ndarray, p: int, u: float):
    """Boehm knot insertion of ``u`` (knots[p] < u < knots[-p-1]) into a spline with
    control points ``ctrl`` (n, d) (homogeneous for rational curves)."""
    k = int(np.searchsorted(knots, u, side="right")) - 1  # knots[k] <= u < knots[k+1]
    n = ctrl.shape[0]
    new = np.empty((n + 1, ctrl.shape[1]))
    new[: k - p + 1] = ctrl[: k - p + 1]
    new[k + 1 :] = ctrl[k:]
    for i in range(k - p + 1, k + 1):
        a = (u - knots[i]) / (knots[i + p] - knots[i])
        new[i] = (1.0 - a) * ctrl[i - 1] + a * ctrl[i]
    return np.insert(knots, k + 1, u), new


def _trim_bspline(b: BSpline, lo: float, hi: float) -> BSpline:
    """``b`` restricted to [lo, hi] (inside its range): knots lo and hi raised to
    multiplicity degree + 1, then the control points between them kept."""
    p = b.degree
    knots = b.knots.copy()
    if b.weights is None:
        ctrl = b.control_points.copy()
    else:
        ctrl = np.hstack([b.control_points * b.weights[:, None], b.weights[:, None]])
    cut = [b.t0 < u < b.t1 for u in (lo, hi)]
    for u, c in zip((lo, hi), cut, strict=True):
        if c:
            have = int(np.sum(knots == u))
            for _ in range(max(p + 1 - have, 0)):
                knots, ctrl = _insert_knot(knots, ctrl, p, u)
    # an uncut end keeps its knots as they are (periodic splines are not clamped there)
    a = int(np.searchsorted(knots, lo, side="left")) if cut[0] else 0
    z = int(np.searchsorted(knots, hi, side="right")) if cut[1] else knots.shape[0]
    sub = knots[a:z]
    m = sub.shape[0] - p - 1
    part = ctrl[a : a + m]
    if b.weights is None:
        return BSpline(sub, part, p)
    return BSpline(sub, part[:, :3] / part[:, 3:4], p, part[:, 3])


def curve_value_parameters(c: FeatureCurve, value: Curve | None = None) -> np.ndarray:
    """(K,) float64 parameters, in ``value``'s own parametrisation, of the vertices
    ``c.vert_indices`` (``value`` defaults to ``c.to_curve()``).

    Line values run over [0, 1], so the file's ``t`` maps to ``(t - t0) / (t1 - t0)``;
    circle and ellipse parameters below the value's ``t0`` are shifted by 2 pi; B-spline
    parameters are the file's (corrected) ones.

    Raises:
        NerveInputError: as :func:`feature_curve_to_value`; ``ValueError`` for ``Other``.
    """
    value = feature_curve_to_value(c) if value is None else value
    if value is None:
        raise ValueError(f"curve {c.index} ({c.type}) has no geometry")
    t = c.parameters
    if isinstance(value, Line):
        t0, t1 = c.t_range
        return (t - t0) / (t1 - t0) if t1 != t0 else np.zeros_like(t)
    if isinstance(value, (Circle, Ellipse)):
        tol = ABC_FULL_CIRCLE_TOLERANCE
        return np.where(t < value.t0 - tol, t + TWO_PI, t)
    return t.copy()


def _checked(c: FeatureCurve, cls, *args):
    try:
        return cls(*args)
    except ValueError as err:
        raise NerveInputError(None, f"curve {c.index} ({c.type}): {err}") from err
