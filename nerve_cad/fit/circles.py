"""Circles and circular arcs: 3D circle fits and the ``Circle`` values made from them.

``fit_circle`` finds the plane by PCA, fits a circle in it algebraically (Kasa) and refines
it geometrically (Gauss-Newton), optionally through one given point (a junction); through
two (an arc's ends) it is ``arcs.fit_arcs`` on one path. ``_arc_from_fit`` turns a fit
into a ``Circle`` running along the points (full, or an arc with ``t1 - t0 < 2 pi``),
``_length_agrees`` rejects circles that merely pass near them, and ``tiny_circle`` is the
circle on an isolated pair of cube points as a diameter (a hole under a cube across;
beyond the paper).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..values.curves import Circle, cross3

__all__ = ["CircleFit", "fit_circle", "tiny_circle"]

TWO_PI = 2.0 * np.pi


class CircleFit(NamedTuple):
    """A 3D circle fitted to points.

    Attributes:
        center: (3,) float64.
        normal: (3,) unit normal of the circle's plane.
        radius: float.
        distances: (K,) 3D distance of each point to the circle.
        error: mean squared distance (squared frame units).
    """

    center: np.ndarray
    normal: np.ndarray
    radius: float
    distances: np.ndarray
    error: float


def _pca_normal(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid, in-plane basis (2, 3), normal (3,)) of the best plane through points."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    if vt.shape[0] < 3:
        n = cross3(vt[0], vt[1]) if vt.shape[0] == 2 else _any_perpendicular(vt[0])
        return c, np.stack([vt[0], cross3(n, vt[0])]), n / np.linalg.norm(n)
    return c, vt[:2], vt[2]


def _any_perpendicular(d: np.ndarray) -> np.ndarray:
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    p = cross3(d, a)
    return p / np.linalg.norm(p)


def _circle_distances(points, center, normal, radius) -> np.ndarray:
    d = points - center
    z = d @ normal
    inplane = d - z[:, None] * normal
    rho = np.linalg.norm(inplane, axis=1)
    return np.hypot(rho - radius, z)


def _lsq_step(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The least-squares solution of ``J step = -r`` for a tall J of 1-3 columns.

    One column: its closed form; more: the normal equations. Both are what ``lstsq``
    returns up to rounding, at a fraction of its cost (this runs once per Gauss-Newton
    iteration of every arc and circle fit); ``lstsq`` itself where they fail (a singular
    or non-finite system).
    """
    if J.shape[1] == 1:
        j = J[:, 0]
        jj = float(j @ j)
        step = np.array([-float(j @ r) / jj]) if jj > 0 else np.full(1, np.nan)
    else:
        try:
            step = np.linalg.solve(J.T @ J, -(J.T @ r))
        except np.linalg.LinAlgError:
            step = np.full(J.shape[1], np.nan)
    if not np.all(np.isfinite(step)):
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
    return step


def _gauss_newton(res_jac, x0, *, iterations: int = 30) -> np.ndarray:
    """Minimise |r(x)|^2 by Gauss-Newton with step halving; ``res_jac(x) -> (r, J)``.

    Stops where the cost stalls, or where even a step under 1e-12 of the scale does not
    lower it (the minimum up to rounding: no more halvings)."""
    x = np.asarray(x0, dtype=np.float64)
    r, J = res_jac(x)
    cost = float(r @ r)
    for _ in range(iterations):
        step = _lsq_step(J, r)
        for _ in range(20):
            xn = x + step
            rn, Jn = res_jac(xn)
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn <= cost:
                break
            if float(np.abs(step).max()) <= 1e-12 * (1.0 + float(np.abs(x).max())):
                return x
            step = step / 2.0
        else:
            break
        done = cost - cn <= 1e-15 * max(cost, 1e-300)
        x, r, J, cost = xn, rn, Jn, cn
        if done:
            break
    return x


def fit_circle(
    points: np.ndarray,
    *,
    through: np.ndarray | None = None,
    max_distance: float | None = None,
) -> CircleFit | None:
    """Least-squares 3D circle: PCA plane, algebraic (Kasa) 2D fit, geometric refinement.

    The geometric step minimises the in-plane radial residuals (Newton's method through
    two points, else Gauss-Newton).

    Args:
        points: (K, 3) float64, K >= 3.
        through: optional (P, 3) points (1 or 2) the circle must pass through; the plane
            then contains them and the radius is their distance to the centre.
        max_distance: the callers' tolerance, where they have one: None (no fit) when a
            point is farther than this from the circle's plane, so from the circle
            whatever its centre and radius (a cheap test before the refinement: many paths
            tried as arcs are not planar).

    Returns:
        CircleFit (``distances`` and ``error`` are 3D, out-of-plane offsets included), or
        None (only with ``max_distance``).
    """
    pts = np.asarray(points, dtype=np.float64)
    if through is not None and len(through) == 2:
        from .arcs import fit_arcs  # arcs builds on this module

        return fit_arcs([(pts, through[0], through[1])], max_distance=max_distance)[0]
    c0, basis, normal = _pca_normal(pts)
    if through is not None:
        c0 = np.asarray(through, dtype=np.float64).reshape(3)
    if max_distance is not None:
        if float(np.abs((pts - c0) @ normal).max()) > max_distance + 1e-12:  # rounding
            return None
    q = (pts - c0) @ basis.T
    # Kasa fit: x^2 + y^2 + D x + E y + F = 0; through the given point (the origin): F = 0
    cols = q if through is not None else np.column_stack([q, np.ones(len(q))])
    coef, *_ = np.linalg.lstsq(cols, -(q**2).sum(axis=1), rcond=None)
    D, E = coef[0], coef[1]
    F = coef[2] if through is None else 0.0
    cx, cy = -D / 2.0, -E / 2.0
    if through is not None:

        def rj(x):
            d = q - x[:2]
            rho = np.hypot(d[:, 0], d[:, 1])
            rad = max(math.hypot(x[0], x[1]), 1e-300)
            jac = -d / np.where(rho > 0, rho, 1.0)[:, None] - x[:2] / rad
            return rho - rad, jac

        x = _gauss_newton(rj, [cx, cy])
        radius = float(np.linalg.norm(x))
    else:
        jac = np.empty((len(q), 3))
        jac[:, 2] = -1.0

        def rj(x):
            d = q - x[:2]
            rho = np.hypot(d[:, 0], d[:, 1])
            jac[:, :2] = -d / np.where(rho > 0, rho, 1.0)[:, None]
            return rho - x[2], jac.copy()

        r0 = float(np.sqrt(max(cx**2 + cy**2 - F, 1e-24)))
        x = _gauss_newton(rj, [cx, cy, r0])
        radius = float(abs(x[2]))
    center = c0 + x[0] * basis[0] + x[1] * basis[1]
    dist = _circle_distances(pts, center, normal, radius)
    return CircleFit(center, normal, radius, dist, float(np.mean(dist**2)))


def _arc_from_fit(fit: CircleFit, pts: np.ndarray, *, closed: bool) -> Circle | None:
    """A Circle starting at pts[0] running along pts; None when the angles do not run."""
    x = pts[0] - fit.center
    x = x - (x @ fit.normal) * fit.normal
    x_len = float(np.sqrt(x @ x))
    if x_len < 1e-12:
        return None
    x = x / x_len
    normal = fit.normal
    d = pts - fit.center
    angle = np.arctan2(d @ cross3(normal, x), d @ x)
    # unwrapped from the start (np.unwrap's steps: those under pi as they are)
    step = np.diff(angle)
    step = np.where(np.abs(step) < np.pi, step, (step + np.pi) % TWO_PI - np.pi)
    theta = np.concatenate([[0.0], np.cumsum(step)])
    if theta[len(theta) // 2] < 0:  # the points run the other way round this normal
        normal, theta, angle = -normal, -theta, -angle
    if closed:
        return Circle(fit.center, normal, x, fit.radius, 0.0, TWO_PI)
    t1 = float(theta[-1])
    if not (0 < t1 < TWO_PI) or np.any(np.diff(theta) < -0.5):
        return None
    # the end angle from the end point itself, on the same turn as the unwrapped one
    a = float(angle[-1]) % TWO_PI
    if a <= 0:
        a = t1
    return Circle(fit.center, normal, x, fit.radius, 0.0, a)


def tiny_circle(a: np.ndarray, b: np.ndarray, nearby: np.ndarray) -> Circle:
    """The full circle with the segment ``a``-``b`` as a diameter (an isolated pair of cube
    points: the midpoints of the two arcs a cube face cuts a small closed curve into).

    Its plane contains the segment and is the plane nearest to that of the ``nearby``
    (N, 3) points (PCA; a small hole lies in a face with other sharp edges), else the one
    holding the grid axis most perpendicular to the segment.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    d = b - a
    x = d / np.linalg.norm(d)
    n = None
    pts = np.asarray(nearby, np.float64).reshape(-1, 3)
    if len(pts) >= 3:
        _, sv, vt = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)
        if len(sv) == 3 and sv[1] > 3.0 * sv[2]:
            n = vt[2] - (vt[2] @ x) * x
            n = n / np.linalg.norm(n) if np.linalg.norm(n) > 0.3 else None
    if n is None:
        axis = np.eye(3)[int(np.argmin(np.abs(x)))]
        n = cross3(x, cross3(axis, x))
        n = n / np.linalg.norm(n)
    return Circle((a + b) / 2.0, n, x, float(np.linalg.norm(d)) / 2.0, 0.0, TWO_PI)


def _length_agrees(curve: Circle, pts: np.ndarray, l: float) -> bool:
    """True when a fitted circle or arc is about as long as the polyline it replaces
    (within 15 % plus two cube edges): rejects circles that merely pass near the points."""
    poly = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    return abs(curve.length() - poly) <= 0.15 * poly + 2.0 * l

