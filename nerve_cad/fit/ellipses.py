"""Elliptic arcs: the test that keeps an open path on one ellipse from being split.

``find_corners`` reads the tight end of an ellipse as a sharp turn; where the points of a
path lie within ``ELLIPSE_PATH_TOLERANCE_CUBES * l`` of one elliptic arc
(``_is_elliptic_arc``, exact points only) the driver fits the path whole (beyond the paper).
"""

from __future__ import annotations

import numpy as np

from ..constants import ELLIPSE_MIN_AXIS_RATIO
from ..values.curves import Ellipse, cross3
from .circles import TWO_PI, _pca_normal

__all__ = ["fit_elliptic_arc"]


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
    w = cross3(n, u)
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
        ya = cross3(nn, xa)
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

