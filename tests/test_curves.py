"""Curve values: evaluation, length and uniform arc-length sampling."""

import numpy as np
import pytest

from nerve_cad.values.curves import BSpline, Circle, Ellipse, Line, transform_curve


def _spacing(p):
    return np.linalg.norm(np.diff(p, axis=0), axis=1)


def test_line_eval_length_sample():
    ln = Line([0, 0, 0], [3, 4, 0])
    assert ln.length() == pytest.approx(5.0)
    p = ln.sample(0.3)
    assert np.allclose(p[0], [0, 0, 0]) and np.allclose(p[-1], [3, 4, 0])
    d = _spacing(p)
    assert d.max() <= 0.3 + 1e-12 and np.allclose(d, d[0])


def test_circle_full_and_arc():
    c = Circle([1, 2, 3], [0, 0, 2], [1, 1, 0], 2.0)
    assert c.is_full and c.is_closed
    assert c.length() == pytest.approx(4 * np.pi)
    p = c.sample(0.1)
    assert np.allclose(np.linalg.norm(p - [1, 2, 3], axis=1), 2.0)
    assert np.allclose(p[:, 2], 3.0)
    arc = Circle([0, 0, 0], [0, 0, 1], [1, 0, 0], 1.0, 0.0, np.pi / 2)
    assert not arc.is_full and not arc.is_closed
    assert np.allclose(arc.end, [0, 1, 0])
    assert arc.length() == pytest.approx(np.pi / 2)


def test_ellipse_length_matches_ramanujan():
    a, b = 3.0, 1.0
    e = Ellipse([0, 0, 0], [0, 0, 1], [1, 0, 0], a, b)
    h = ((a - b) / (a + b)) ** 2
    ramanujan = np.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))
    assert e.length() == pytest.approx(ramanujan, rel=1e-5)
    p = e.sample(0.05)
    d = _spacing(p)
    assert d.max() <= 0.05 and d.min() > 0.045  # uniform by arc length, not by parameter
    assert np.allclose((p[:, 0] / a) ** 2 + (p[:, 1] / b) ** 2, 1.0)


def test_bspline_matches_de_boor_and_rational_circle():
    # Quadratic clamped spline with 4 control points.
    ctrl = np.array([[0, 0, 0], [1, 2, 0], [3, 2, 0], [4, 0, 1.0]])
    knots = [0, 0, 0, 0.5, 1, 1, 1]
    s = BSpline(knots, ctrl, 2)
    assert np.allclose(s.start, ctrl[0]) and np.allclose(s.end, ctrl[-1])
    # At t = 0.5 the point is the average of ctrl[1] and ctrl[2] (knot of multiplicity 1).
    assert np.allclose(s.evaluate([0.5])[0], (ctrl[1] + ctrl[2]) / 2)
    # A rational quadratic quarter circle.
    w = np.array([1.0, np.sqrt(0.5), 1.0])
    q = BSpline([0, 0, 0, 1, 1, 1], [[1, 0, 0], [1, 1, 0], [0, 1, 0]], 2, weights=w)
    pts = q.evaluate(np.linspace(0, 1, 50))
    assert np.allclose(np.linalg.norm(pts, axis=1), 1.0)
    assert q.length() == pytest.approx(np.pi / 2, rel=1e-5)


def test_bspline_validation():
    with pytest.raises(ValueError, match="knot vector"):
        BSpline([0, 0, 1, 1], np.zeros((4, 3)), 3)
    with pytest.raises(ValueError, match="control_points"):
        BSpline([0, 0, 1, 1], np.zeros((2, 2)), 1)


def test_transform_curve():
    c = Circle([1, 0, 0], [0, 0, 1], [1, 0, 0], 1.0, 0, 1.0)
    t = transform_curve(c, 2.0, [0, 0, 5])
    assert np.allclose(t.evaluate([0.3, 0.7]), c.evaluate([0.3, 0.7]) * 2 + [0, 0, 5])
