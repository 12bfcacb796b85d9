"""Parametric fitting of a refined PWL graph (seed 000, Sec. A.2, "Parametric Curve Fitting").

``fit_curves`` splits the graph at vertices of degree != 2 into open paths and closed loops
and fits each:

- open path: a ``Line`` when it has 2-3 vertices or no vertex is farther than
  ``line_tolerance_cubes * l`` from its chord; else a circular arc (``Circle`` with
  ``t1 - t0 < 2 pi``) through both end points when no vertex is farther than
  ``arc_tolerance_cubes * l`` from it (beyond the paper); else a cubic least-squares
  B-spline (``scipy.interpolate.make_lsq_spline``) on a chord-length parameter in [0, 1]
  with ``round(knot_ratio * K)`` uniform interior knots for K vertices (the paper: half),
  fewer where the Schoenberg-Whitney condition needs it (every knot span holds a vertex)
  or where the fit overshoots (a point of the spline farther from every vertex than the
  longest edge; then the polyline itself, each edge sampled 4 times, is fitted), end points
  fixed exactly (heavy end weights, then the end control points set to the end points).
  Paths that are not one line or arc are first split at sharp turns (``find_corners``),
  unless their points lie within ``ELLIPSE_PATH_TOLERANCE_CUBES * l`` of one elliptic arc
  (``fit_elliptic_arc``; exact points on an ellipse, whose tight end reads as a turn).
- closed loop: PCA plane + 2D circle fit (algebraic, refined geometrically). The *circle
  error* is the mean squared 3D distance of the loop's vertices to the fitted circle, in
  squared frame units (the frame is [-1, 1]^3); the loop is a ``Circle`` when the error is
  under ``circle_tolerance`` (the paper's 0.001, i.e. an RMS distance under ~0.032 frame
  units) and no vertex is farther than ``circle_max_deviation_cubes * l`` (0.4 l for exact
  points, growing with the points' scatter up to 1 l: ``adapt_to_noise``); else a periodic
  cubic least-squares B-spline. A path that starts and ends at the same junction is fitted
  as a full circle through the junction or a clamped closed spline.

- isolated pair (two joined vertices, both of degree 1, kept by ``refine`` on exact points):
  the ``tiny_circle`` with them as a diameter (a hole under a cube across; beyond the paper).

Junctions (vertices of degree >= 3, beyond the paper) are moved to the least-squares meeting
point of the incident paths' end tangent lines (each a line fitted to the
``junction_tangent_vertices`` path vertices next to the junction), kept at the cube point if
that moves more than ``junction_max_shift_cubes * l``. Corners (sharp turns inside a path)
move the same way unless their cube point is off every incident tangent line (farther than
``JUNCTION_ON_LINE_CUBES * l`` or 3x the line fits' RMS residual): then the turn is a
fillet under a few cubes, the cube point lies on it, and moving it to where the lines meet
would cut the fillet's corner off by about 0.4 of its radius. Curves ending at a junction use that
exact point: Line end points and B-spline end control points are bitwise equal to the
junction; circular arcs pass through it up to rounding (~1e-15).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..constants import (
    ARC_FIT_TOLERANCE_CUBES,
    ARC_FIT_TOLERANCE_NOISY_CUBES,
    CIRCLE_FIT_TOLERANCE,
    CIRCLE_MAX_DEVIATION_CUBES,
    CIRCLE_MAX_DEVIATION_NOISY_CUBES,
    CORNER_ANGLE_DEGREES,
    CORNER_WINDOW_VERTICES,
    ELLIPSE_MIN_AXIS_RATIO,
    ELLIPSE_MIN_VERTICES,
    ELLIPSE_PATH_TOLERANCE_CUBES,
    EXACT_COLLINEAR_CUBES,
    EXACT_COLLINEAR_SHARE,
    EXACT_MAX_NOISE_CUBES,
    FIT_NOISE_REFERENCE_CUBES,
    JUNCTION_MAX_SHIFT_CUBES,
    JUNCTION_ON_LINE_CUBES,
    JUNCTION_TANGENT_VERTICES,
    LINE_FIT_TOLERANCE_CUBES,
    SMOOTH_SPLIT_G1_DEGREES,
    SMOOTH_SPLIT_MAX_PIECES,
    SMOOTH_SPLIT_MIN_VERTICES,
)
from ..curves import BSpline, Circle, Curve, Ellipse, Line
from ..grid import CurveSet, PWLGraph, cube_size
from ..pwl import trace_paths

__all__ = [
    "fit_curves",
    "CircleFit",
    "fit_circle",
    "fit_elliptic_arc",
    "fit_line_or_curve",
    "fit_open_spline",
    "fit_closed_spline",
    "place_junctions",
    "pwl_noise",
    "exact_points",
    "tiny_circle",
    "find_corners",
    "split_lines_arcs",
    "Segment",
]

TWO_PI = 2.0 * np.pi
#: How far (vertices) split_lines_arcs moves a greedy cut to find the tangent meeting.
_CUT_SHIFT = 3
#: place_junctions: the on-line test's distance grows to this many times the tangent line
#: fits' RMS residual (noisy predicted points are off their lines anyway).
ON_LINE_NOISE_FACTOR = 3.0
#: Relative weight of the end points in the least-squares spline fit (they are then snapped).
_END_WEIGHT = 1e4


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
        n = np.cross(vt[0], vt[1]) if vt.shape[0] == 2 else _any_perpendicular(vt[0])
        return c, np.stack([vt[0], np.cross(n, vt[0])]), n / np.linalg.norm(n)
    return c, vt[:2], vt[2]


def _any_perpendicular(d: np.ndarray) -> np.ndarray:
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    p = np.cross(d, a)
    return p / np.linalg.norm(p)


def _circle_distances(points, center, normal, radius) -> np.ndarray:
    d = points - center
    z = d @ normal
    inplane = d - z[:, None] * normal
    rho = np.linalg.norm(inplane, axis=1)
    return np.hypot(rho - radius, z)


def _gauss_newton(res_jac, x0, *, iterations: int = 30) -> np.ndarray:
    """Minimise |r(x)|^2 by Gauss-Newton with step halving; ``res_jac(x) -> (r, J)``."""
    x = np.asarray(x0, dtype=np.float64)
    r, J = res_jac(x)
    cost = float(r @ r)
    for _ in range(iterations):
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        for _ in range(20):
            xn = x + step
            rn, Jn = res_jac(xn)
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn <= cost:
                break
            step = step / 2.0
        else:
            break
        done = cost - cn <= 1e-15 * max(cost, 1e-300)
        x, r, J, cost = xn, rn, Jn, cn
        if done:
            break
    return x


def fit_circle(points: np.ndarray, *, through: np.ndarray | None = None) -> CircleFit:
    """Least-squares 3D circle: PCA plane, algebraic (Kasa) 2D fit, geometric refinement.

    The geometric step minimises the in-plane radial residuals by Gauss-Newton.

    Args:
        points: (K, 3) float64, K >= 3.
        through: optional (P, 3) points (1 or 2) the circle must pass through; the plane
            then contains them and the radius is their distance to the centre.

    Returns:
        CircleFit (``distances`` and ``error`` are 3D, out-of-plane offsets included).
    """
    pts = np.asarray(points, dtype=np.float64)
    c0, basis, normal = _pca_normal(pts)
    if through is not None and len(through) == 2:
        a, b = through
        chord = b - a
        h = np.linalg.norm(chord) / 2.0
        cu = chord / (2 * h)
        n = normal - (normal @ cu) * cu
        n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else _any_perpendicular(cu)
        u = np.cross(n, cu)
        m = (a + b) / 2.0
        rel = pts - m
        qx, qy = rel @ cu, rel @ u  # in-plane coordinates; the centre is (0, s)
        k = int(np.argmax(np.abs(qy)))
        s0 = (qx[k] ** 2 + qy[k] ** 2 - h**2) / (2 * qy[k]) if abs(qy[k]) > 1e-12 else 1e3

        def rj(x):
            s = x[0]
            rho = np.hypot(qx, qy - s)
            rad = np.hypot(h, s)
            rr = rho - rad
            jac = (-(qy - s) / np.where(rho > 0, rho, 1.0) - s / rad)[:, None]
            return rr, jac

        s = _gauss_newton(rj, [s0])[0]
        center = m + s * u
        radius = float(np.hypot(h, s))
        normal = n
    else:
        if through is not None:
            c0 = np.asarray(through, dtype=np.float64).reshape(3)
        q = (pts - c0) @ basis.T
        # Kasa fit: x^2 + y^2 + D x + E y + F = 0
        A = np.column_stack([q, np.ones(len(q))])
        rhs = -(q**2).sum(axis=1)
        (D, E, F), *_ = np.linalg.lstsq(A, rhs, rcond=None)
        cx, cy = -D / 2.0, -E / 2.0
        if through is not None:

            def rj(x):
                d = q - x[:2]
                rho = np.linalg.norm(d, axis=1)
                rad = max(float(np.linalg.norm(x[:2])), 1e-300)
                jac = -d / np.where(rho > 0, rho, 1.0)[:, None] - x[:2] / rad
                return rho - rad, jac

            x = _gauss_newton(rj, [cx, cy])
            radius = float(np.linalg.norm(x))
        else:

            def rj(x):
                d = q - x[:2]
                rho = np.linalg.norm(d, axis=1)
                jac = np.column_stack([-d / np.where(rho > 0, rho, 1.0)[:, None], -np.ones(len(q))])
                return rho - x[2], jac

            r0 = float(np.sqrt(max(cx**2 + cy**2 - F, 1e-24)))
            x = _gauss_newton(rj, [cx, cy, r0])
            radius = float(abs(x[2]))
        center = c0 + x[0] * basis[0] + x[1] * basis[1]
    dist = _circle_distances(pts, center, normal, radius)
    return CircleFit(center, normal, radius, dist, float(np.mean(dist**2)))


def _chord_parameters(points: np.ndarray, *, closed: bool = False) -> np.ndarray:
    """Chord-length parameters in [0, 1] (closed: in [0, 1), the closing chord counted)."""
    pts = np.vstack([points, points[:1]]) if closed else points
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.linspace(0.0, 1.0, len(points), endpoint=not closed)
    u = s / s[-1]
    return u[:-1] if closed else u


def fit_open_spline(points: np.ndarray, *, knot_ratio: float = 0.5) -> BSpline:
    """Cubic least-squares B-spline through the ends of an open polyline.

    Args:
        points: (K, 3) float64, K >= 4; ``points[0]`` and ``points[-1]`` are kept exactly
            as the first and last control points (the spline passes through them).
        knot_ratio: interior knots per vertex (the paper: 0.5).

    Returns:
        BSpline of degree 3 on [0, 1], clamped.

    Raises:
        ValueError: fewer than 4 points.
    """

    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)
    if k < 4:
        raise ValueError(f"a cubic spline needs at least 4 points, got {k}")
    n_start = min(int(round(knot_ratio * k)), k - 4)
    spline, ok = _lsq_cubic(pts, n_start)
    if not ok:
        # ill-posed on the vertices alone: fit the polyline itself (each edge sampled)
        f = np.linspace(0.0, 1.0, 5)[:-1]
        dense = np.vstack(
            [
                (pts[:-1, None] + f[None, :, None] * np.diff(pts, axis=0)[:, None]).reshape(-1, 3),
                pts[-1:],
            ]
        )
        dense_spline, _ = _lsq_cubic(dense, n_start, check=pts)
        spline = dense_spline if dense_spline is not None else spline
    if spline is None:  # pragma: no cover - n_int = 0 with K >= 4 always works
        raise ValueError("spline fit failed")
    c = np.array(spline.c, dtype=np.float64)
    c[0] = pts[0]
    c[-1] = pts[-1]
    return BSpline(np.asarray(spline.t, dtype=np.float64), c, 3)


def _lsq_cubic(pts: np.ndarray, n_start: int, *, check: np.ndarray | None = None):
    """(clamped cubic LSQ spline or None, ok) with the most interior knots <= n_start that
    keeps every knot span non-empty and does not overshoot ``check`` (default: pts)."""
    from scipy.interpolate import make_lsq_spline

    check = pts if check is None else check
    k = len(pts)
    u = _chord_parameters(pts)
    # strictly increasing parameters (duplicate points would break the fit)
    u = np.maximum.accumulate(u + np.arange(k) * 1e-12)
    u = (u - u[0]) / (u[-1] - u[0])
    w = np.ones(k)
    w[0] = w[-1] = _END_WEIGHT
    spline = None
    for n_int in range(max(n_start, 0), -1, -1):
        inner = np.linspace(0, 1, n_int + 2)
        # every knot span must hold a data site (a sufficient, stricter Schoenberg-Whitney)
        if n_int > 0 and np.any(np.histogram(u, bins=inner)[0] == 0):
            continue
        t = np.concatenate([[0.0] * 3, inner, [1.0] * 3])
        try:
            cand = make_lsq_spline(u, pts, t, k=3, w=w)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if not np.all(np.isfinite(cand.c)):
            continue
        spline = cand
        if not _overshoots(cand(np.linspace(0, 1, 8 * len(check))), check):
            return spline, True
    return spline, False


def fit_closed_spline(points: np.ndarray, *, knot_ratio: float = 0.5) -> BSpline:
    """Periodic cubic least-squares B-spline of a closed loop.

    Args:
        points: (K, 3) float64 loop vertices in order (first not repeated), K >= 3.
        knot_ratio: control points per vertex (the paper: half the vertex count).

    Returns:
        BSpline with ``periodic=True`` on [0, 1]: uniform knots, the last 3 control points
        repeating the first 3, so the curve closes with C2 continuity. Where no periodic
        fit stays near the points (very short loops), a clamped spline that starts and
        ends at ``points[0]`` (``periodic=False``).
    """
    from scipy.interpolate import BSpline as _SciBSpline

    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)
    m0 = max(4, min(int(round(knot_ratio * k)), k))
    u = _chord_parameters(pts, closed=True)
    out = None
    for m in range(m0, 3, -1):
        t = np.arange(-3, m + 4, dtype=np.float64) / m
        dm = _SciBSpline.design_matrix(u, t, 3).toarray()  # (K, m + 3)
        folded = dm[:, :m].copy()
        folded[:, :3] += dm[:, m:]
        c, *_ = np.linalg.lstsq(folded, pts, rcond=None)
        out = BSpline(t, np.vstack([c, c[:3]]), 3, periodic=True)
        if not _overshoots(out.evaluate(np.linspace(0, 1, 8 * k)), pts, closed=True):
            return out
    # too few vertices for a well-posed periodic fit: a clamped spline closed at pts[0]
    return fit_open_spline(np.vstack([pts, pts[:1]]), knot_ratio=knot_ratio)


def _overshoots(samples: np.ndarray, pts: np.ndarray, *, closed: bool = False) -> bool:
    """True when a fitted curve strays from its data: a sample farther from every data
    point than the longest gap between consecutive data points (an ill-posed fit)."""
    from scipy.spatial import cKDTree

    seq = np.vstack([pts, pts[:1]]) if closed else pts
    gap = float(np.linalg.norm(np.diff(seq, axis=0), axis=1).max())
    d, _ = cKDTree(pts).query(samples)
    return bool(d.max() > gap)


def _arc_from_fit(fit: CircleFit, pts: np.ndarray, *, closed: bool) -> Circle | None:
    """A Circle starting at pts[0] running along pts; None when the angles do not run."""
    x = pts[0] - fit.center
    x = x - (x @ fit.normal) * fit.normal
    if np.linalg.norm(x) < 1e-12:
        return None
    x = x / np.linalg.norm(x)
    normal = fit.normal
    for _ in range(2):
        y = np.cross(normal, x)
        d = pts - fit.center
        theta = np.unwrap(np.arctan2(d @ y, d @ x))
        theta -= theta[0]
        if theta[len(theta) // 2] < 0:
            normal = -normal
            continue
        break
    else:  # pragma: no cover
        return None
    if closed:
        return Circle(fit.center, normal, x, fit.radius, 0.0, TWO_PI)
    t1 = float(theta[-1])
    if not (0 < t1 < TWO_PI) or np.any(np.diff(theta) < -0.5):
        return None
    # the end angle from the end point itself, on the same turn as the unwrapped one
    d_end = pts[-1] - fit.center
    a = float(np.arctan2(d_end @ y, d_end @ x)) % TWO_PI
    if a <= 0:
        a = t1
    return Circle(fit.center, normal, x, fit.radius, 0.0, a)


def fit_elliptic_arc(points: np.ndarray) -> Ellipse | None:
    """Least-squares elliptic arc from ``points[0]`` to ``points[-1]`` through both exactly.

    The plane holds the chord and is otherwise the PCA plane; in it, the conic
    ``A x^2 + B xy + C y^2 + D x + E y + F = 0`` through both ends (two linear constraints)
    minimising the algebraic residual of the other points (the smallest right singular
    vector of the design matrix on the constraints' null space).

    Args:
        points: (K, 3) float64 open path, K >= 6, ends distinct.

    Returns:
        Ellipse with ``t0 < t1 < t0 + 2 pi`` running along the points, or None where the
        conic is no ellipse or the points do not run monotonically along it.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 6:
        return None
    a, b = pts[0], pts[-1]
    chord = b - a
    h = float(np.linalg.norm(chord))
    if h < 1e-12:
        return None
    u = chord / h
    _, _, normal = _pca_normal(pts)
    n = normal - (normal @ u) * u
    if np.linalg.norm(n) < 1e-9:
        return None
    n = n / np.linalg.norm(n)
    w = np.cross(n, u)
    m = (a + b) / 2.0
    scale = float(np.abs(pts - m).max())
    q = np.column_stack([(pts - m) @ u, (pts - m) @ w]) / scale
    x, y = q[:, 0], q[:, 1]
    design = np.column_stack([x * x, x * y, y * y, x, y, np.ones(len(q))])
    _, _, vt = np.linalg.svd(design[[0, -1]])
    null = vt[2:].T  # (6, 4): the conics through both ends
    _, _, vt2 = np.linalg.svd(design[1:-1] @ null, full_matrices=False)
    A, B, C, D, E, F = null @ vt2[-1]
    if B * B - 4.0 * A * C >= 0:
        return None
    x0, y0 = np.linalg.solve([[2 * A, B], [B, 2 * C]], [-D, -E])
    f0 = F + (D * x0 + E * y0) / 2.0
    lam, vec = np.linalg.eigh([[A, B / 2.0], [B / 2.0, C]])
    radii2 = -f0 / lam
    if not np.all(np.isfinite(radii2)) or np.any(radii2 <= 0):
        return None
    k = int(np.argmax(radii2))  # the major axis
    major, minor = float(np.sqrt(radii2[k])) * scale, float(np.sqrt(radii2[1 - k])) * scale
    center = m + scale * (x0 * u + y0 * w)
    xa = vec[0, k] * u + vec[1, k] * w
    xa = xa / np.linalg.norm(xa)
    for nn in (n, -n):
        ya = np.cross(nn, xa)
        d = pts - center
        theta = np.unwrap(np.arctan2((d @ ya) / minor, (d @ xa) / major))
        if theta[-1] > theta[0]:
            break
    if np.any(np.diff(theta) < -0.5) or not (0 < theta[-1] - theta[0] < TWO_PI):
        return None
    try:
        return Ellipse(center, nn, xa, major, minor, float(theta[0]), float(theta[-1]))
    except ValueError:
        return None


def _is_elliptic_arc(pts: np.ndarray, tolerance: float) -> bool:
    """True when an elliptic arc (``fit_elliptic_arc``, axes' ratio at least
    ``ELLIPSE_MIN_AXIS_RATIO``) passes within ``tolerance`` of every point."""
    from scipy.spatial import cKDTree

    ell = fit_elliptic_arc(pts)
    if ell is None or ell.minor_radius < ELLIPSE_MIN_AXIS_RATIO * ell.major_radius:
        return False
    t = np.linspace(ell.t0, ell.t1, max(64, 32 * len(pts)))
    return bool(cKDTree(ell.evaluate(t)).query(pts)[0].max() <= tolerance)


def fit_line_or_curve(
    points: np.ndarray,
    *,
    resolution: int,
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES,
    arc_tolerance_cubes: float = ARC_FIT_TOLERANCE_CUBES,
    fit_arcs: bool = True,
    knot_ratio: float = 0.5,
    allow_spline: bool = True,
) -> Curve | None:
    """Fit one open path (``points[0]``, ``points[-1]`` kept exactly as its ends).

    Args:
        points: (K, 3) float64 path vertices, K >= 2. When ``points[0] == points[-1]`` the
            path is a loop hanging off a junction: a full circle through it or a clamped
            closed spline.
        resolution: grid resolution r (tolerances are in cube edges l = 2 / r).
        allow_spline: False returns None where the path is neither a line nor an arc.

    Returns:
        Line, Circle (arc or full) or BSpline; None for a degenerate path (zero length).
    """
    pts = np.asarray(points, dtype=np.float64)
    l = cube_size(resolution)
    a, b = pts[0], pts[-1]
    closed = bool(np.array_equal(a, b))
    chord = b - a
    clen = float(np.linalg.norm(chord))
    if closed:
        if len(pts) < 4:
            return None
    else:
        if clen < 1e-12:
            return None
        if len(pts) <= 3:
            return Line(a, b)
        rel = pts - a
        tproj = np.clip(rel @ chord / clen**2, 0.0, 1.0)
        dev = np.linalg.norm(rel - tproj[:, None] * chord, axis=1)
        if dev.max() <= line_tolerance_cubes * l:
            return Line(a, b)
    if fit_arcs and len(pts) >= 4:
        through = a[None] if closed else np.stack([a, b])
        try:
            cf = fit_circle(pts[:-1] if closed else pts, through=through)
        except (np.linalg.LinAlgError, ValueError):
            cf = None
        if cf is not None and np.isfinite(cf.radius) and cf.radius < 1e3:
            if cf.distances.max() <= arc_tolerance_cubes * l:
                arc = _arc_from_fit(cf, pts, closed=closed)
                if arc is not None and _length_agrees(arc, pts, l):
                    return arc
    return fit_open_spline(pts, knot_ratio=knot_ratio) if allow_spline else None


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
        n = np.cross(x, np.cross(axis, x))
        n = n / np.linalg.norm(n)
    return Circle((a + b) / 2.0, n, x, float(np.linalg.norm(d)) / 2.0, 0.0, TWO_PI)


def _length_agrees(curve: Circle, pts: np.ndarray, l: float) -> bool:
    """True when a fitted circle or arc is about as long as the polyline it replaces
    (within 15 % plus two cube edges): rejects circles that merely pass near the points."""
    poly = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    return abs(curve.length() - poly) <= 0.15 * poly + 2.0 * l


def _line_fit(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[0]


class Segment(NamedTuple):
    """A piece of the PWL graph fitted as one curve.

    Attributes:
        vertices: (K,) int64 graph vertex indices in order; for an open segment the ends
            may be the same vertex (a loop hanging off a junction or a corner).
        closed: True for a closed loop without junctions or corners (first not repeated).
    """

    vertices: np.ndarray
    closed: bool


def find_corners(
    points: np.ndarray,
    *,
    closed: bool = False,
    angle_degrees: float = CORNER_ANGLE_DEGREES,
    window: int = CORNER_WINDOW_VERTICES,
) -> np.ndarray:
    """Indices of sharp turns along a polyline (where one curve meets another at G0).

    The turn at vertex i is the angle between ``p[i] - p[i - w]`` and ``p[i + w] - p[i]``
    (w = ``window``); a corner is the vertex of largest turn in each run of turns above
    ``angle_degrees``. Corners keep at least w vertices from each other and, for an open
    polyline, from its ends. A smooth bend turns by about ``2 w l / R`` over the window,
    so at the defaults (45 degrees, w = 2) bends of radius under ~2.5 l read as corners
    (only paths that are not one line or arc are searched).

    Args:
        points: (K, 3) float64 polyline vertices (a closed loop: first not repeated).

    Returns:
        (C,) int64 sorted vertex indices.
    """
    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)
    w = max(int(window), 1)
    if (closed and k < 2 * w + 2) or (not closed and k < 2 * w + 1):
        return np.zeros(0, dtype=np.int64)
    idx = np.arange(k) if closed else np.arange(w, k - w)
    a = pts[idx] - pts[(idx - w) % k]
    b = pts[(idx + w) % k] - pts[idx]
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    ok = (na > 0) & (nb > 0)
    cos = np.einsum("ij,ij->i", a, b) / np.where(ok, na * nb, 1.0)
    ang = np.where(ok, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), 0.0)
    cand = ang > angle_degrees
    if not cand.any():
        return np.zeros(0, dtype=np.int64)
    chosen: list[int] = []
    for i in np.argsort(-ang, kind="stable"):
        if not cand[i]:
            break
        vi = int(idx[i])
        sep = [min(abs(vi - c), k - abs(vi - c)) if closed else abs(vi - c) for c in chosen]
        if all(d >= w for d in sep):
            chosen.append(vi)
    return np.array(sorted(chosen), dtype=np.int64)


def split_lines_arcs(
    points: np.ndarray,
    *,
    max_pieces: int = SMOOTH_SPLIT_MAX_PIECES,
    min_vertices: int = SMOOTH_SPLIT_MIN_VERTICES,
    tolerance_scale: float = 0.5,
    g1_degrees: float = SMOOTH_SPLIT_G1_DEGREES,
    **fit_options,
) -> list[int] | None:
    """Cut indices splitting a polyline into lines and arcs, or None where it is not such
    a chain.

    Greedy: from the start, the longest run of vertices that ``fit_line_or_curve`` (without
    splines, its line and arc tolerances times ``tolerance_scale``) accepts, found by
    bisection, then the next. Every piece must have at least ``min_vertices`` vertices,
    there may be at most ``max_pieces`` of them, and consecutive pieces must meet with
    tangents within ``g1_degrees`` (a G1 chain such as line-fillet-line; a free-form curve
    cut into arcs has kinks and stays one spline).

    Args:
        points: (K, 3) float64 open polyline.
        fit_options: passed to ``fit_line_or_curve`` (``resolution`` is required).

    Returns:
        Sorted interior vertex indices where pieces meet, or None.
    """
    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)

    def fits(a: int, b: int, arcs: bool = True) -> bool:
        opts = {**fit_options, "fit_arcs": arcs and fit_options.get("fit_arcs", True)}
        return fit_line_or_curve(pts[a : b + 1], allow_spline=False, **opts) is not None

    fit_options = dict(fit_options)
    for key, default in (
        ("line_tolerance_cubes", LINE_FIT_TOLERANCE_CUBES),
        ("arc_tolerance_cubes", ARC_FIT_TOLERANCE_CUBES),
    ):
        fit_options[key] = fit_options.get(key, default) * tolerance_scale
    cuts: list[int] = []
    start = 0
    while start < k - 1:
        if len(cuts) >= max_pieces:
            return None
        lo = start + min_vertices - 1  # shortest piece allowed
        if lo > k - 1 or not fits(start, lo):
            return None
        # a piece that starts straight grows as a line only (else it would swallow the
        # start of the next arc as a flat arc)
        arcs = not fits(start, lo, arcs=False)
        hi = k - 1
        if fits(start, hi, arcs):
            break
        while hi - lo > 1:  # fits(start, lo) and not fits(start, hi)
            mid = (lo + hi) // 2
            if fits(start, mid, arcs):
                lo = mid
            else:
                hi = mid
        if k - 1 - lo < min_vertices - 1:
            return None
        cuts.append(lo)
        start = lo
    if not cuts or len(cuts) + 1 > max_pieces:
        return None
    # greedy cuts overshoot transitions (a line takes in a little of the next arc): move
    # each cut a few vertices to where the two pieces meet most tangentially
    bounds = [0, *cuts, k - 1]

    def piece(a: int, b: int):
        return fit_line_or_curve(pts[a : b + 1], allow_spline=False, **fit_options)

    for i in range(1, len(bounds) - 1):
        best, best_cos = None, -2.0
        lo_c = max(bounds[i - 1] + min_vertices - 1, bounds[i] - _CUT_SHIFT)
        hi_c = min(bounds[i + 1] - min_vertices + 1, bounds[i] + _CUT_SHIFT)
        for c in range(lo_c, hi_c + 1):
            left, right = piece(bounds[i - 1], c), piece(c, bounds[i + 1])
            if left is None or right is None:
                continue
            cos = float(_end_tangent(left, end=True) @ _end_tangent(right, end=False))
            if cos > best_cos:
                best, best_cos = c, cos
        if best is None or best_cos < np.cos(np.radians(g1_degrees)):
            return None  # not a G1 chain: a curve of its own kind
        bounds[i] = best
    return bounds[1:-1]


def _end_tangent(curve: Curve, *, end: bool) -> np.ndarray:
    """Unit tangent (direction of increasing parameter) at a Line's or Circle's end."""
    if isinstance(curve, Line):
        d = curve.end_point - curve.start_point
    else:
        t = curve.t1 if end else curve.t0
        d = -np.sin(t) * curve.x_axis + np.cos(t) * curve.y_axis
    return d / np.linalg.norm(d)


def _meeting_point(
    p0: np.ndarray, lines: list, max_shift: float, on_line: float = np.inf
) -> np.ndarray:
    """Least-squares point nearest to lines [(point, unit direction)], pulled lightly to p0;
    p0 itself when that is farther than ``max_shift`` or when p0 is farther than
    ``on_line`` from every line (a rounded corner: the cube point lies on the fillet)."""
    if len(lines) >= 2 and np.isfinite(on_line):
        off = [np.linalg.norm((p0 - c) - ((p0 - c) @ d) * d) for c, d in lines]
        if min(off) > on_line:
            return p0.copy()
    lam = 1e-3
    A = lam * np.eye(3)
    rhs = lam * p0
    for c, d in lines:
        P = np.eye(3) - np.outer(d, d)
        A += P
        rhs += P @ c
    x = np.linalg.solve(A, rhs)
    return x if np.linalg.norm(x - p0) <= max_shift else p0.copy()


def place_junctions(
    vertices: np.ndarray,
    segments,
    junction_ids,
    *,
    resolution: int,
    tangent_vertices: int = JUNCTION_TANGENT_VERTICES,
    max_shift_cubes: float = JUNCTION_MAX_SHIFT_CUBES,
    on_line_cubes: float = JUNCTION_ON_LINE_CUBES,
    corner_ids=(),
    point_noise: float | None = None,
) -> dict[int, np.ndarray]:
    """Positions of junction vertices: vertex index -> (3,) point.

    Each open segment ending at a junction contributes a line fitted to its
    ``tangent_vertices`` vertices next to the junction (the junction's own cube point
    excluded); the junction goes to the point nearest to all these lines in the
    least-squares sense (lightly pulled towards the cube point, which also settles
    parallel lines), or stays at the cube point when that is more than
    ``max_shift_cubes * l`` away.

    Args:
        vertices: (V, 3) graph vertex positions.
        segments: iterable of ``Segment``.
        junction_ids: vertex indices that are junctions (degree >= 3, corners).
        resolution: grid resolution r (l = 2 / r).
        on_line_cubes: a vertex of ``corner_ids`` stays at its cube point when that is
            farther than ``max(on_line_cubes * l, 3 * s)`` from every incident tangent
            line (a rounded corner); s is the RMS residual of its tangent line fits, or
            the smaller of that and ``point_noise`` when given.
        corner_ids: the junctions that are corners inside a path (degree 2).
        point_noise: the graph's point scatter (``pwl_noise``, frame units) or None: on
            exact points the residual at a fillet is its curvature, not noise.
    """
    v = vertices
    jset = {int(j) for j in junction_ids}
    lines: dict[int, list] = {}
    noise: dict[int, float] = {}  # largest RMS residual of a junction's tangent line fits
    for seg in segments:
        if seg.closed:
            continue
        vs = seg.vertices
        for end, seq in ((vs[0], vs[1:]), (vs[-1], vs[-2::-1])):
            if int(end) not in jset:
                continue
            seq = seq[seq != end][:tangent_vertices]
            if len(seq) == 0:
                continue
            pts = v[seq]
            if len(pts) >= 2:
                c, d = _line_fit(pts)
                lines.setdefault(int(end), []).append((c, d))
                rel = pts - c
                res = float(np.sqrt(np.mean(np.sum((rel - np.outer(rel @ d, d)) ** 2, axis=1))))
                noise[int(end)] = max(noise.get(int(end), 0.0), res)
            else:
                d = pts[0] - v[end]
                n = np.linalg.norm(d)
                if n > 0:
                    lines.setdefault(int(end), []).append((pts[0], d / n))
    l = cube_size(resolution)
    shift = max_shift_cubes * l
    on_line = on_line_cubes * l
    corners = {int(c) for c in corner_ids}

    def test(j):
        if j not in corners:
            return np.inf
        local = noise.get(j, 0.0)
        if point_noise is not None:
            local = min(local, point_noise)
        return max(on_line, ON_LINE_NOISE_FACTOR * local)

    return {j: _meeting_point(v[j], lines.get(j, []), shift, test(j)) for j in sorted(jset)}


def _collinear_distances(graph: PWLGraph) -> np.ndarray:
    """(K,) distance of each degree-2 vertex to the line through its two neighbours."""
    from ..pwl import adjacency

    adj = adjacency(graph)
    deg = np.diff(adj.indptr)
    ids = np.flatnonzero(deg == 2)
    if len(ids) == 0:
        return np.zeros(0)
    nb = adj.indices[adj.indptr[ids][:, None] + np.arange(2)[None, :]]
    v = graph.vertices
    a, b, p = v[nb[:, 0]], v[nb[:, 1]], v[ids]
    ab = b - a
    n = np.linalg.norm(ab, axis=1)
    return np.linalg.norm(np.cross(p - a, ab), axis=1) / np.where(n > 0, n, 1.0)


def exact_points(graph: PWLGraph, *, resolution: int) -> bool:
    """True for exact (ground-truth) cube points: at least ``EXACT_COLLINEAR_SHARE`` of the
    degree-2 vertices within ``EXACT_COLLINEAR_CUBES * l`` of the line through their
    neighbours (straight sharp edges), or ``pwl_noise`` under ``EXACT_MAX_NOISE_CUBES * l``
    (GT grids without lines). Predicted and jittered points are neither."""
    l = cube_size(resolution)
    d = _collinear_distances(graph)
    if len(d) == 0:
        return False
    if float(np.mean(d <= EXACT_COLLINEAR_CUBES * l)) >= EXACT_COLLINEAR_SHARE:
        return True
    return float(np.median(d)) <= EXACT_MAX_NOISE_CUBES * l


def pwl_noise(graph: PWLGraph) -> float:
    """The scatter of a PWL graph's points: the median, over vertices of degree 2, of the
    distance from the vertex to the line through its two neighbours (frame units; about
    0 for exact points on lines, ~0.2 l for points jittered by 0.15 l).

    Returns:
        float; 0.0 without degree-2 vertices.
    """
    d = _collinear_distances(graph)
    return float(np.median(d)) if len(d) else 0.0


def fit_curves(
    graph: PWLGraph,
    *,
    resolution: int,
    circle_tolerance: float = CIRCLE_FIT_TOLERANCE,
    circle_max_deviation_cubes: float = CIRCLE_MAX_DEVIATION_CUBES,
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES,
    arc_tolerance_cubes: float = ARC_FIT_TOLERANCE_CUBES,
    fit_arcs: bool = True,
    knot_ratio: float = 0.5,
    move_junctions: bool = True,
    split_corners: bool = True,
    corner_angle_degrees: float = CORNER_ANGLE_DEGREES,
    split_smooth: bool = False,
    junction_on_line_cubes: float = JUNCTION_ON_LINE_CUBES,
    adapt_to_noise: bool = True,
    tiny_circles: bool = True,
    smooth_conics: bool = True,
) -> CurveSet:
    """Fit parametric curves to a (refined) PWL graph; see the module docstring.

    Args:
        graph: PWL graph in frame coordinates.
        resolution: grid resolution r the graph came from (l = 2 / r).
        circle_tolerance: closed loops with a circle error (mean squared distance, squared
            frame units) under this are circles.
        circle_max_deviation_cubes: ... and no vertex farther than this from the circle.
        line_tolerance_cubes: open paths within this of their chord are lines.
        arc_tolerance_cubes: open paths within this of an arc through their ends are arcs.
        fit_arcs: False to fit only lines and splines to open paths (the paper).
        knot_ratio: interior knots (or periodic control points) per path vertex.
        move_junctions: False keeps junctions at their cube points.
        split_corners: split paths and loops that are not one line, arc or circle at
            their sharp turns (``find_corners``; beyond the paper).
        corner_angle_degrees: the turn that makes a corner.
        junction_on_line_cubes: a corner (a sharp turn inside a path) stays at its cube
            point when that is farther than this (cube edges, or 3x the tangent line fits'
            RMS residual, at most 3x ``pwl_noise`` with ``adapt_to_noise``) from every
            incident tangent line: a rounded corner (``place_junctions``; ``np.inf``:
            always move).
        adapt_to_noise: scale the arc and circle tolerances by the graph's point scatter
            (``pwl_noise`` over ``FIT_NOISE_REFERENCE_CUBES * l``, at least 1), capped at
            ``ARC_FIT_TOLERANCE_NOISY_CUBES`` / ``CIRCLE_MAX_DEVIATION_NOISY_CUBES``:
            exact GT points get the tight defaults, noisy predictions looser ones.
        smooth_conics: an open path that is no line or arc but whose points lie within
            ``ELLIPSE_PATH_TOLERANCE_CUBES * l`` of one elliptic arc (``fit_elliptic_arc``)
            is one smooth curve: it is not split at its sharp turns (``find_corners``
            reads an ellipse's tight end as a corner) but fitted whole; on exact points
            only (``exact_points``; beyond the paper).
        tiny_circles: an isolated pair of joined vertices (both of degree 1) is the
            ``tiny_circle`` with them as a diameter, on exact points (``exact_points``;
            ``refine`` keeps such pairs then; beyond the paper); else a Line.
        split_smooth: an open piece that is no single line or arc but a chain of at most
            ``SMOOTH_SPLIT_MAX_PIECES`` lines and arcs (``split_lines_arcs``; G1 chains
            such as line-fillet-line) is fitted as those pieces (beyond the paper; only
            with ``fit_arcs``). Experimental, off by default: on the shared ABC models'
            GT grids it made HD worse (docs/benchmarks.md, Back end).

    Returns:
        CurveSet in frame coordinates; ``junctions`` (J, 3) holds the points where curves
        meet (vertices of degree >= 3 and corners).
    """
    v = graph.vertices
    deg = graph.degrees()
    l = cube_size(resolution)
    noise = pwl_noise(graph)
    if adapt_to_noise:
        # noisy (predicted) points: tolerances grow with the points' scatter, up to the
        # looser NOISY caps; exact GT points keep the tight ones
        scale = max(1.0, noise / (FIT_NOISE_REFERENCE_CUBES * l))
        arc_tolerance_cubes = max(
            arc_tolerance_cubes, min(ARC_FIT_TOLERANCE_NOISY_CUBES, arc_tolerance_cubes * scale)
        )
        circle_max_deviation_cubes = max(
            circle_max_deviation_cubes,
            min(CIRCLE_MAX_DEVIATION_NOISY_CUBES, circle_max_deviation_cubes * scale),
        )
    opts = dict(
        resolution=resolution,
        line_tolerance_cubes=line_tolerance_cubes,
        arc_tolerance_cubes=arc_tolerance_cubes,
        fit_arcs=fit_arcs,
        knot_ratio=knot_ratio,
    )

    def as_circle(pts):
        if len(pts) < 3:
            return None
        try:
            cf = fit_circle(pts)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if cf.error < circle_tolerance and cf.distances.max() <= circle_max_deviation_cubes * l:
            c = _arc_from_fit(cf, pts, closed=True)
            if c is not None and _length_agrees(c, np.vstack([pts, pts[:1]]), l):
                return c
        return None

    segments: list[Segment] = []
    junction_ids = set(int(j) for j in np.flatnonzero(deg >= 3))
    circles: dict[int, Circle] = {}  # segment index -> circle already fitted
    exact = (tiny_circles or smooth_conics) and exact_points(graph, resolution=resolution)
    tiny = tiny_circles and exact
    for p in trace_paths(graph):
        vs = p.vertices
        if tiny and not p.closed and len(vs) == 2 and deg[vs[0]] == 1 and deg[vs[1]] == 1:
            a, b = v[vs[0]], v[vs[1]]
            near = np.linalg.norm(v - (a + b) / 2.0, axis=1) < 4.0 * l
            near[vs] = False
            circles[len(segments)] = tiny_circle(a, b, v[near])
            segments.append(Segment(vs, True))
            continue
        if p.closed:
            c = as_circle(v[vs])
            if c is not None:
                circles[len(segments)] = c
                segments.append(Segment(vs, True))
                continue
            corners = (
                find_corners(v[vs], closed=True, angle_degrees=corner_angle_degrees)
                if split_corners
                else np.zeros(0, dtype=np.int64)
            )
            if len(corners) == 0:
                segments.append(Segment(vs, True))
                continue
            vs = np.append(np.roll(vs, -corners[0]), vs[corners[0]])
            cuts = list(corners[1:] - corners[0]) + [len(vs) - 1]
        else:
            cuts = [len(vs) - 1]
            if split_corners and len(vs) >= 5:
                whole = fit_line_or_curve(v[vs], allow_spline=False, **opts)
                if whole is None and not (
                    smooth_conics
                    and exact
                    and len(vs) >= ELLIPSE_MIN_VERTICES
                    and _is_elliptic_arc(v[vs], ELLIPSE_PATH_TOLERANCE_CUBES * l)
                ):
                    corners = find_corners(v[vs], angle_degrees=corner_angle_degrees)
                    cuts = list(corners) + cuts
        start = 0
        for cut in cuts:
            segments.append(Segment(vs[start : cut + 1], False))
            if cut != len(vs) - 1 or p.closed:
                junction_ids.add(int(vs[cut]))
            start = cut
        if p.closed:
            junction_ids.add(int(vs[0]))
    smooth_ids: set[int] = set()  # G1 joins: tangent lines are parallel, keep the vertex
    if split_smooth and fit_arcs:
        split: list[Segment] = []
        for seg in segments:
            cuts = None
            if not seg.closed and len(seg.vertices) >= 2 * SMOOTH_SPLIT_MIN_VERTICES - 1:
                if fit_line_or_curve(v[seg.vertices], allow_spline=False, **opts) is None:
                    cuts = split_lines_arcs(v[seg.vertices], **opts)
            if not cuts:
                split.append(seg)
                continue
            bounds = [0, *cuts, len(seg.vertices) - 1]
            for a, b in zip(bounds[:-1], bounds[1:], strict=True):
                split.append(Segment(seg.vertices[a : b + 1], False))
            smooth_ids.update(int(seg.vertices[c]) for c in cuts)
        segments = split
        junction_ids |= smooth_ids
    if move_junctions:
        junction = place_junctions(
            v,
            segments,
            junction_ids - smooth_ids,
            resolution=resolution,
            corner_ids={j for j in junction_ids if deg[j] == 2},
            point_noise=noise if adapt_to_noise else None,
            on_line_cubes=junction_on_line_cubes,
        )
        junction.update({j: v[j].copy() for j in smooth_ids})
    else:
        junction = {j: v[j].copy() for j in junction_ids}
    curves: list[Curve] = []
    used: dict[int, np.ndarray] = {}
    for i, seg in enumerate(segments):
        if seg.closed:
            c = circles.get(i)
            curves.append(
                c if c is not None else fit_closed_spline(v[seg.vertices], knot_ratio=knot_ratio)
            )
            continue
        pts = v[seg.vertices].copy()
        s, e = int(seg.vertices[0]), int(seg.vertices[-1])
        if s in junction:
            pts[0] = junction[s]
            used[s] = junction[s]
        if e in junction:
            pts[-1] = junction[e]
            used[e] = junction[e]
        c = fit_line_or_curve(pts, **opts)
        if c is not None:
            curves.append(c)
    js = np.array([used[k] for k in sorted(used)]).reshape(-1, 3)
    return CurveSet(tuple(curves), js)
